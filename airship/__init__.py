"""Shared library of the airship flight stack.

Vehicle profiles (paper Table 1), frames, the dynamics terms of the spec (M_a, f_k, f_GB,
f_A, f_w, control forces), the state layout, steady-flight (trim) and authority analysis,
mission items and files, the one MAVLink adapter and the Zenoh session helpers. Pure apart
from ``zenoh_link``'s sessions: no sockets, no processes, no clock. Imported by ``sitl``,
``autopilot`` and ``gcs_tools``.
"""
