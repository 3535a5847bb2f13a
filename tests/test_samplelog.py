"""The onboard telemetry log (airship.io.samplelog): every sample a publisher puts, byte for
byte what a real Zenoh subscriber on loopback gets, in the `airship record` format; a full disk
never stops the flight; the command lines refuse a log they cannot keep."""

from __future__ import annotations

import json

from airship.io import zenoh_link as Z
from airship.io.samplelog import SampleLog, open_log
from airship.physics import vehicle as V
from gcs_tools.ground.record import load_record
from gcs_tools.rig import free_instance
from sitl.plant import Plant
from sitl.scenarios import get_scenario
from sitl.truth import SitlTruth

from test_input_hygiene import run
from telemetry_rig import wait_until


def _plant():
    sc = get_scenario("I", disturbance_scale=0.0127)
    return Plant(V.get_profile("paper-dt"), sc.env, sc.x0)


def test_the_log_holds_every_sample_the_subscriber_gets_byte_for_byte(tmp_path):
    ep = Z.endpoints(free_instance())["sitl"]
    pub_s, sub_s = Z.open_session(listen=[ep]), Z.open_session(connect=[ep])
    got = []
    sub = sub_s.declare_subscriber("airship/6/sitl/**",
                                   lambda s: got.append((str(s.key_expr),
                                                         s.payload.to_bytes())))
    plant = _plant()
    path = tmp_path / "sitl.telemetry.jsonl"
    truth = SitlTruth(6, pub_s, log=SampleLog(path))
    try:
        wait_until(lambda: all(truth.matching().values()), what="the subscriber")
        for k in range(300):  # 3 s of simulated time at 100 Hz: 30 samples a topic
            truth.publish(k * 0.01, plant)
        assert truth.log.lines < 4 * 30  # the last burst still waits
    finally:
        truth.close()  # sends, logs and closes the file
    wait_until(lambda: len(got) == 4 * 30, 10.0, "every sample")
    sub.undeclare()
    sub_s.close()
    pub_s.close()
    lines = path.read_bytes().splitlines()
    logged = [json.loads(ln) for ln in lines]
    assert [(r["key"], json.dumps(r["payload"], separators=(",", ":")).encode())
            for r in logged] == [(k, json.dumps(json.loads(p), separators=(",", ":")).encode())
                                 for k, p in got]
    # The payload bytes themselves, not a re-encoding of them.
    assert all(p in ln for (_, p), ln in zip(got, lines, strict=True))
    rec = load_record(path)
    for topic in ("state", "wind", "disturbance", "actuators"):
        assert list(rec["sitl/" + topic]["seq"]) == list(range(30)), topic


def test_a_full_disk_is_said_and_the_publisher_flies_on(tmp_path):
    ep = Z.endpoints(free_instance())["sitl"]
    session = Z.open_session(listen=[ep])
    log = SampleLog("/dev/full")  # opens; every write to the device fails with ENOSPC
    truth = SitlTruth(7, session, log=log)
    plant = _plant()
    try:
        for k in range(2000):
            truth.publish(k * 0.01, plant)
        truth.flush()
        log.flush()
    finally:
        truth.close()
        session.close()
    assert "No space left on device" in log.error, log.error
    assert log.stats()["error"] == log.error
    assert sum(truth.stats["published"].values()) == 4 * 200  # zenoh got every sample
    log.close()  # twice is fine


def test_open_log_names_the_file_it_cannot_write(tmp_path):
    assert open_log(None) is None
    missing = tmp_path / "no" / "such" / "dir" / "x.jsonl"
    try:
        open_log(missing)
    except ValueError as exc:
        assert str(missing) in str(exc) and "No such file or directory" in str(exc)
    else:
        raise AssertionError("an unwritable log was taken")


def test_the_processes_refuse_a_log_they_cannot_keep(tmp_path):
    for module in ("autopilot", "sitl"):
        r = run(module, "--telemetry", "off", "--telemetry-log", str(tmp_path / "t.jsonl"))
        assert r.returncode == 2, (module, r.stderr)
        assert "--telemetry-log needs --telemetry on" in r.stderr, r.stderr
        assert "Traceback" not in r.stderr
    bad = tmp_path / "missing" / "t.jsonl"
    r = run("sitl", "--instance", str(free_instance()), "--duration", "1",
             "--telemetry-log", str(bad))
    assert r.returncode == 2, r.stderr
    assert f"cannot write the telemetry log {bad}" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
