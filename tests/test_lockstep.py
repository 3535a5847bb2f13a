"""SITL and autopilot as two processes over MAVLink in lockstep, against the harness."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from airship.physics import vehicle as V
from gcs_tools.sim import fly
from gcs_tools.rig import free_udp_ports
from params import table
from sitl.scenarios import get_scenario


def fly_two_processes(tmp_path, scenario, scale, duration, sitl_args=(), params=None,
                      vehicle="paper-dt"):
    """SITL and autopilot (do-bsmc2, with ``params`` over its set) on ``vehicle``."""
    sitl_port, hil_port = free_udp_ports(2)
    tmp_path.mkdir(parents=True, exist_ok=True)
    log = tmp_path / "sitl.npz"
    values = {**table.load_set("do-bsmc2"), **(params or {})}
    defaults = tmp_path / "defaults.parm"
    defaults.write_text("".join(f"{k} {v!r}\n" for k, v in values.items()))
    autopilot = subprocess.Popen(
        [sys.executable, "-m", "autopilot", "--defaults", str(defaults), "--sitl-port",
         str(sitl_port), "--hil-port", str(hil_port), "--idle-timeout", "3",
         "--reference", "helix", "--mode", "AUTO", "--arm", "--telemetry", "off",
         "--vehicle", vehicle, "--state-dir", str(tmp_path / "state")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        sitl = subprocess.run(
            [sys.executable, "-m", "sitl", "--scenario", scenario, "--disturbance-scale",
             str(scale), "--duration", str(duration), "--sitl-port", str(sitl_port),
             "--autopilot-port", str(hil_port), "--log", str(log), "--telemetry", "off",
             "--vehicle", vehicle, *sitl_args],
            capture_output=True, text=True, timeout=600)
        out, err = autopilot.communicate(timeout=60)
    finally:
        autopilot.kill()
    assert sitl.returncode == 0, sitl.stderr
    return np.load(log), json.loads(sitl.stdout), json.loads(out)


EDGE = {"CTRL_AW": 1, "GUID_JOIN": 1, "GUID_JOIN_ACC": 0.1}
"""Anti-windup and the joining (docs/results.md, "At the edge of authority")."""


@pytest.mark.slow
@pytest.mark.parametrize("scenario, scale, params, vehicle", [
    ("I", 0.0127, None, "paper-dt"), ("III", 0.0127, EDGE, "paper-dt-act")],
    ids=["defaults", "anti-windup-joining-actuators"])
def test_two_processes_fly_the_harness_flight_to_the_bit(tmp_path, scenario, scale, params,
                                                         vehicle):
    log, sitl_stats, ap_stats = fly_two_processes(tmp_path, scenario, scale, 120.0,
                                                  params=params, vehicle=vehicle)
    f = fly("do-bsmc2", get_scenario(scenario, disturbance_scale=scale),
            V.get_profile(vehicle), duration=120.0, params=params, wire=True)
    a = f.arrays()
    np.testing.assert_allclose(log["times"], a["t"], rtol=0, atol=1e-9)
    # The harness records the position as the autopilot saw it (float32 on the wire); the
    # SITL logs the plant's own. Compare the plant's: re-fly the harness and keep its truth.
    err = np.abs(log["states"][:, :3] - a["p"]).max()
    assert err < 5e-3  # float32 spacing at 20 km is 2 mm
    np.testing.assert_array_equal(log["states"][-1], f.final_state)
    # 100 Hz plant steps; one exchange and one control tick per SCHED_CTRL_HZ period.
    ticks = int(120.0 * table.defaults()["SCHED_CTRL_HZ"])
    assert sitl_stats["steps"] == 12000 and ap_stats["ticks"] == ticks
    assert sitl_stats["link"]["bad"] == 0
    # It flew: from the paper's offset to the helix.
    assert np.linalg.norm(a["p"][-1] - a["p_r"][-1]) < 20.0


@pytest.mark.slow
@pytest.mark.serial
def test_lockstep_flies_the_same_at_any_pace(tmp_path):
    fast, fast_stats, _ = fly_two_processes(tmp_path / "fast", "I", 0.0127, 20.0)
    slow, slow_stats, _ = fly_two_processes(tmp_path / "slow", "I", 0.0127, 20.0,
                                            ["--speedup", "4"])
    assert slow_stats["speedup"] < 4.2 < fast_stats["speedup"]
    np.testing.assert_array_equal(slow["states"], fast["states"])


@pytest.mark.parametrize("args, words", [
    (["sitl", "--duration", "-1"], "duration must be in (0, "),
    (["sitl", "--scenario", "IV"], "invalid choice: 'IV'"),
    (["sitl", "--disturbance-scale", "-2"], "disturbance scale must be a number >= 0"),
    (["sitl", "--instance", "-1"], "instance must be in 0.."),
    (["autopilot", "--controller", "pid"], "no parameter set 'pid'"),
    (["autopilot", "--vehicle", "blimp"], "invalid choice: 'blimp'"),
    (["autopilot", "--mode", "CRUISE", "--telemetry", "off"], "unknown mode 'CRUISE'"),
    (["autopilot", "--mode", "LAND", "--telemetry", "off", "--gcs-listen-port", "0"],
     "Mode LAND is not supported"),
    (["autopilot", "--speedup", "0"], "speedup must be in (0, 10000)"),
    (["autopilot", "--defaults", "/no/such.parm"], "cannot read defaults file"),
    (["sitl", "--speedup", "-1"], "speedup must be in (0, 10000)"),
])
def test_the_processes_refuse_bad_arguments(args, words):
    run = subprocess.run([sys.executable, "-m", "gcs_tools.cli", *args], capture_output=True,
                         text=True, timeout=120)
    assert run.returncode == 2 and words in run.stderr


def test_the_sitl_gives_up_cleanly_without_an_autopilot(tmp_path):
    sitl_port, hil_port = free_udp_ports(2)
    run = subprocess.run(
        [sys.executable, "-m", "sitl", "--duration", "1", "--sitl-port", str(sitl_port),
         "--autopilot-port", str(hil_port), "--give-up-after", "1", "--telemetry", "off"],
        capture_output=True, text=True, timeout=120)
    assert run.returncode == 1 and "no answer from the autopilot" in run.stderr
