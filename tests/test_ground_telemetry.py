"""The ground tools on Zenoh telemetry: ``airship record`` and ``airship monitor`` as processes,
and their command lines."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from telemetry_rig import ENV, ROOT, STATUS, pace, tick, wait_until

from airship import topics
from airship.io import zenoh_link as Z
from airship.physics import vehicle as V
from autopilot.link.telemetry import Telemetry
from gcs_tools import cli
from gcs_tools.ground import record as T
from sitl.plant import Plant
from sitl.scenarios import get_scenario
from sitl.truth import SitlTruth


# ---------------------------------------------------------------------------------------------
# a subscriber process gets every documented topic at its rate; record -> load_record

def test_record_process_gets_every_topic_at_its_rate_and_loads_back(tmp_path):
    inst, sysid, duration, speed = 37, 5, 8.0, 4.0
    ep = Z.endpoints(inst)
    s_ap, s_sitl = Z.open_session(listen=[ep["autopilot"]]), Z.open_session(listen=[ep["sitl"]])
    tel, truth = Telemetry(sysid, s_ap), SitlTruth(sysid, s_sitl)
    sc = get_scenario("II", disturbance_scale=0.0127)
    plant = Plant(V.get_profile("paper-dt"), sc.env, sc.x0)
    out = tmp_path / "flight.jsonl"
    rec = subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "record",
                            str(out), "--instance", str(inst), "--sysid", str(sysid)],
                           cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True)
    try:
        wait_until(lambda: all(tel.matching().values()) and all(truth.matching().values()),
                   what="the recorder's subscription")
        status = dict(STATUS)
        n = int(round(duration / plant.dt))
        t0 = time.perf_counter()
        for k in range(n + 1):
            t = plant.t
            if k == 453:
                status["mode"] = "LOITER"
            m, log = tick(t, nan_airspeed=500 <= k < 550)
            tel.publish(t, m, log, status, {"ticks": k, "overruns": 0})
            truth.publish(t, plant)
            pace(t, t0, speed)
            if k < n:
                plant.step(np.zeros(7))
        # The last burst waits for the next publish (or FLUSH_S at an idle call, as the
        # autopilot's loop makes): send it before the recorder is stopped, as a process's
        # close does. On a busy machine up to three samples of the 8 s were still waiting.
        tel.flush()
        truth.flush()
        time.sleep(0.5)
    finally:
        rec.send_signal(signal.SIGTERM)
        stdout, stderr = rec.communicate(timeout=15)
        tel.close()
        truth.close()
        s_ap.close()
        s_sitl.close()
    assert rec.returncode == 0, stderr
    summary = json.loads(stdout.splitlines()[-1])
    assert summary["bad"] == 0
    with open(out, "a") as f:
        f.write('{"key": "airship/5/v1/state", "payl')  # a record cut short
    data = T.load_record(out)
    specs = {**topics.AUTOPILOT, **{"sitl/" + k: v for k, v in topics.SITL.items()}}
    assert set(data) == set(specs)
    for topic, spec in specs.items():
        cols = data[topic]
        expected = math.floor(duration * spec.rate_hz + 1e-9) + 1 + (topic == "status")
        assert len(cols["t"]) == expected, topic
        assert np.array_equal(cols["seq"], np.arange(expected)), f"{topic}: lost samples"
        gaps = np.diff(cols["t"])
        if topic != "status":
            assert np.allclose(gaps, 1.0 / spec.rate_hz, atol=0.011), topic
        for fld in spec.fields:
            if fld.name != "...":
                assert fld.name in cols, f"{topic}.{fld.name}"
                if fld.size > 1:
                    assert cols[fld.name].shape == (expected, fld.size), f"{topic}.{fld.name}"
    st = data["state"]
    nan = np.isnan(st["airspeed"])
    assert np.all((st["t"][nan] >= 5.0) & (st["t"][nan] < 5.5)) and nan.sum() == 5
    assert np.allclose(st["p_n"][:, 1], -56.7)
    status_rows = data["status"]
    i = int(np.argmin(np.abs(status_rows["t"] - 4.53)))
    assert abs(status_rows["t"][i] - 4.53) < 1e-9 and status_rows["mode"][i] == "LOITER"
    assert status_rows["armed"].dtype == bool and data["timing"]["ticks"][-1] == 800
    assert np.allclose(data["sitl/disturbance"]["f"], sc.env.scaled_disturbance)
    assert np.all(np.abs(data["sitl/disturbance"]["uncertainty"][:, 0]) > 0)  # scenario II
    assert data["sitl/state"]["p_n"][0, 2] == -20000.0
    # The layout plots and metrics read.
    from gcs_tools.studies.metrics import metrics

    flight = T.RecordedFlight(out, controller="telemetry")
    a = flight.arrays()
    assert a["p"].shape == (81, 3) and a["cmd"].shape == (81, 7) and a["saturated"].dtype == bool
    assert np.allclose(a["f_true"], sc.env.scaled_disturbance)
    assert np.allclose(a["p"] - a["p_r"], [[-1.0, 2.0, -2.0]])
    assert metrics(flight, after=1.0)["rms_error_after_60s_m"] == pytest.approx(3.0)


# ---------------------------------------------------------------------------------------------
# monitor, truth values, command line, docs

def test_monitor_once_shows_mode_and_position():
    inst, sysid = 40, 2
    session = Z.open_session(listen=[Z.endpoints(inst)["autopilot"]])
    tel = Telemetry(sysid, session)
    mon = subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "monitor",
                            "--instance", str(inst), "--sysid", str(sysid), "--once",
                            "--timeout", "20"], cwd=ROOT, env=ENV, stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    out = {}

    def read():
        out["out"], out["err"] = mon.communicate()

    reader = threading.Thread(target=read)
    reader.start()
    try:
        t0, k = time.perf_counter(), 0
        while mon.poll() is None and time.perf_counter() - t0 < 25.0:
            t = k * 0.01
            m, log = tick(0.0)
            tel.publish(t, m, log, STATUS, {"ticks": k, "overruns": 0})
            pace(t, t0, 4.0)
            k += 1
        reader.join(10)
    finally:
        if mon.poll() is None:
            mon.kill()
        tel.close()
        session.close()
    assert mon.returncode == 0, out.get("err")
    text = out["out"]
    print("\n" + text)
    assert "mode AUTO" in text and "armed yes" in text
    assert "123.4" in text and "-56.7" in text and "-20000.0" in text
    assert "\x1b[" not in text


@pytest.mark.parametrize("args, words", [
    (["record", "out.jsonl", "--duration", "-1"], "duration must be > 0"),
    (["record", "out.jsonl", "--instance", "x"], "instance must be an integer"),
    (["monitor", "--sysid", "0"], "sysid must be in 1..255"),
    (["monitor", "--connect", "localhost"], "endpoint must look like tcp/127.0.0.1:7447"),
    (["monitor", "--config", "/nonexistent.json5"], "zenoh config file not found"),
    (["record"], "OUT"),
])
def test_bad_arguments_exit_2_naming_the_problem(args, words, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(args)
    assert exc.value.code == 2
    assert words in capsys.readouterr().err
