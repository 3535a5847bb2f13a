"""Ground I/O: the MAVLink ground client and the Zenoh telemetry tools."""
