"""The autopilot: ``control`` (the pure flight-control core), ``flight`` (modes, arming,
failsafe, the scheduler) and ``link`` (the process's links: ground stations, the SITL, Zenoh,
the stores). ``python -m autopilot`` runs it. Never imports ``sitl``."""
