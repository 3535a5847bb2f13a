"""What a person runs: the ``airship`` command, analysis tools and the in-process harness.

May import ``autopilot``, ``sitl`` and ``airship``.
"""
