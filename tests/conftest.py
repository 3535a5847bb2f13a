"""Fixtures: a SITL and an autopilot on free ports with a ground client (gcs_tools.rig).

The logs of both processes are copied to ``out/test-logs/<test>/`` when a test fails.
"""

from __future__ import annotations

import pathlib
import shutil

import pytest

from gcs_tools.rig import SitlRig

KEEP = pathlib.Path(__file__).resolve().parent.parent / "out" / "test-logs"


@pytest.hookimpl(hookwrapper=True, tryfirst=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    setattr(item, f"rep_{rep.when}", rep)


@pytest.fixture
def rig(request, tmp_path):
    """``rig(**SitlRig options)`` -> a started rig (``.ground`` is its client); stopped after."""
    rigs = []

    def start(start=True, **kw):
        r = SitlRig(tmp_path / f"rig{len(rigs)}", **kw)
        rigs.append(r)
        if start:
            r.start()
        return r

    yield start
    for r in rigs:
        r.stop()
    failed = any(getattr(request.node, f"rep_{w}", None) is not None
                 and getattr(request.node, f"rep_{w}").failed for w in ("setup", "call"))
    if failed:
        for r in rigs:
            dest = KEEP / request.node.name.replace("/", "_") / r.dir.name
            dest.mkdir(parents=True, exist_ok=True)
            for log in r.dir.glob("*.log"):
                shutil.copy(log, dest / log.name)
