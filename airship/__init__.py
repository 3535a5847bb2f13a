"""The shared library of the airship flight stack, imported by ``sitl``, ``autopilot`` and
``gcs_tools`` (never the other way round).

- ``physics``: constants, vehicle profiles, frames, the state layout, the dynamics terms;
- ``analysis``: steady flight (trim) and actuator authority;
- ``mission``: mission items, files, reference trajectories, geodesy;
- ``topics``: every telemetry schema;
- ``io``: the only modules that import pymavlink or zenoh.

Everything outside ``io`` is pure: no sockets, processes, clock or randomness.
"""
