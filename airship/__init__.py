"""Shared library of the airship flight stack.

Vehicle profiles (paper Table 1), frames, the dynamics terms of the spec (M_a, f_k, f_GB,
f_A, f_w, control forces), the state layout and steady-flight (trim) analysis. Pure: no
sockets, no processes, no clock. Imported by ``sitl``, ``autopilot`` and ``gcs_tools``.
"""
