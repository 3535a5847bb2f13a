"""The autopilot process's links: the ground stations (``gcs``, ``missions``), the SITL
(``hil``), Zenoh telemetry (``telemetry``) and the stores (``store``)."""
