"""What a person runs: ``cli`` (the ``airship`` command), ``ground`` (the ground client and
telemetry tools), ``studies`` (compare, fly, demo, bench, plots), ``sim`` (the one in-process
loop) and ``rig`` (the two processes started together). May import ``autopilot``, ``sitl``
and ``airship``."""


def version() -> str:
    """The installed project's version (what a campaign row and ``airship --version`` say)."""
    from importlib import metadata

    try:
        return metadata.version("airship-flight-stack")
    except metadata.PackageNotFoundError:
        return "unknown (not installed)"
