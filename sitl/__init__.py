"""Software in the loop: the 6-DOF plant, its actuators and environment, the paper's scenarios.

May import ``airship`` only (never ``autopilot``).
"""
