"""An autopilot killed mid-flight (SIGKILL) and started again while the SITL flies on joins
the SITL's HIL session, resumes armed in its mode at the mission item it was flying, says so,
and tracks again."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time

import pytest

from airship.mission import geodesy as geo
from airship.mission import wpl
from autopilot.link import store
from gcs_tools.rig import free_udp_ports


def _autopilot(state, sitl_port, hil_port, *extra):
    return subprocess.Popen(
        [sys.executable, "-m", "autopilot", "--state-dir", str(state), "--sitl-port",
         str(sitl_port), "--hil-port", str(hil_port), "--gcs-listen-port", "0",
         "--telemetry", "off", "--idle-timeout", "5", *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.slow
def test_an_autopilot_killed_mid_flight_resumes_on_restart(tmp_path):
    state = tmp_path / "state"
    items = wpl.helix_mission(geo.Home(), form="loiter", turns=3)
    store.save(state / "mission.json", store.MISSION_FORMAT, store.mission_data(items, 0))
    sitl_port, hil_port = free_udp_ports(2)
    first = _autopilot(state, sitl_port, hil_port, "--mode", "AUTO", "--arm")
    sitl = subprocess.Popen(
        [sys.executable, "-m", "sitl", "--scenario", "I", "--disturbance-scale", "0.0127",
         "--duration", "420", "--speedup", "25", "--sitl-port", str(sitl_port),
         "--autopilot-port", str(hil_port), "--telemetry", "off"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    second = None
    try:
        deadline = time.monotonic() + 120
        while True:  # flying the loiter (item 1) well into the flight
            assert time.monotonic() < deadline and sitl.poll() is None
            first_state = None
            try:
                first_state = store.load(state / "flight.json", store.FLIGHT_FORMAT)
            except store.StoreError:
                pass
            if first_state and first_state["armed"] and first_state["mission_current"] >= 1:
                break
            time.sleep(0.05)
        time.sleep(4.0)  # about 100 s of flight more
        first.kill()  # SIGKILL: no chance to say or save anything
        first.wait(10)
        stored = store.load(state / "flight.json", store.FLIGHT_FORMAT)  # as it was killed
        started = time.monotonic()
        second = _autopilot(state, sitl_port, hil_port)
        lines: list = []

        def read():
            for line in second.stderr:
                lines.append((time.monotonic(), line))

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        sitl_out, sitl_err = sitl.communicate(timeout=300)
        out = second.stdout.read()
        second.wait(30)
        reader.join(5)
    finally:
        for p in (first, sitl, second):
            if p is not None and p.poll() is None:
                p.kill()
    assert sitl.returncode == 0, sitl_err
    resumed = [(t, text) for t, text in lines if "Resumed in flight" in text]
    assert resumed, "".join(text for _, text in lines)
    # Armed in AUTO again at once: 1.2-1.5 s from the restart on a quiet 2-core machine (the
    # process's start and the compiled kernels' load); a resume that waits for a timeout of
    # the link or of the stored state would take longer than this bound.
    assert resumed[0][0] - started < 10.0
    assert stored["armed"] and stored["mission_current"] >= 1
    assert f"armed in AUTO, mission item {stored['mission_current']}" in resumed[0][1]
    stats = json.loads(out)
    # The restarted autopilot joined the session of the SITL that flew on, and no other.
    assert stats["session"] == json.loads(sitl_out)["link"]["session"] != "none"
    assert stats["sessions"] == 1 and stats["other_session"] == 0
    assert stats["armed"] and stats["mode"] == "AUTO"
    assert stats["mission_current"] == stored["mission_current"]
    print(f"resumed {resumed[0][0] - started:.2f} s after the restart; final tracking error "
          f"{stats['tracking_error_m']:.3f} m")
    assert stats["tracking_error_m"] < 2.0, stats["tracking_error_m"]


def test_the_writer_saves_off_the_caller_and_keeps_a_failed_write_for_it(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    state = {"armed": True, "mode": 5, "mission_current": 2, "t": 12.5}
    w = store.Writer()
    try:
        w.save(blocker / "flight.json", store.FLIGHT_FORMAT, state)  # cannot be written
        w.save(tmp_path / "flight.json", store.FLIGHT_FORMAT, state)
        assert w.flush()
        errors = w.take_errors()
        assert len(errors) == 1 and errors[0][0] == str(blocker / "flight.json")
        assert w.take_errors() == []
        assert store.load(tmp_path / "flight.json", store.FLIGHT_FORMAT) == state
    finally:
        w.close()
