"""Parameter sets through the tools people use: MAVProxy's `param load` and `airship param`."""

from __future__ import annotations

import pathlib
import subprocess
import sys

from mavproxy_driver import MavProxy

from params import table

PARAMS = pathlib.Path(table.__file__).resolve().parent


def airship(*args, port):
    return subprocess.run([sys.executable, "-m", "gcs_tools.cli", *args, "--port", str(port)],
                          capture_output=True, text=True, timeout=120)


def test_mavproxy_param_load_takes_a_ready_set(rig, tmp_path):
    r = rig()
    mp = MavProxy(r.gcs_port, tmp_path / "mavproxy")
    try:
        mp.expect("Detected vehicle 1:1", 30)
        mp.expect("parameters", 30)
        mp.send(f"param load {PARAMS / 'bsmc1.parm'}")
        mp.expect("Loaded", 30)
    finally:
        mp.close()
    want = table.parse_parm((PARAMS / "bsmc1.parm").read_text())
    for name in ("CTRL_LAW", "CTRL_DO", "GUID_C_PHI", "NDO_L1", "NDO_L6"):
        assert abs(r.ground.param_get(name) - want[name]) < 1e-6, name


def test_airship_param_list_get_set_load_save(rig, tmp_path):
    r = rig()
    port = r.listen_port
    listed = airship("param", "list", port=port)
    assert listed.returncode == 0, listed.stderr
    rows = [line.split() for line in listed.stdout.splitlines()]
    assert [row[0] for row in rows] == [p.name for p in table.TABLE]

    assert airship("param", "set", "VEL_K3", "3.5", port=port).stdout.strip() == "VEL_K3 3.5"
    assert airship("param", "get", "VEL_K3", port=port).stdout.strip() == "VEL_K3 3.5"
    refused = airship("param", "set", "VEL_K3", "1e9", port=port)
    assert refused.returncode == 1 and "outside" in refused.stderr
    assert airship("param", "set", "NO_SUCH", "1", port=port).returncode == 2

    loaded = airship("param", "load", str(PARAMS / "do-bsmc1.parm"), port=port)
    assert loaded.returncode == 0, loaded.stderr
    assert r.ground.param_get("CTRL_LAW") == 2 and r.ground.param_get("CTRL_DO") == 1

    saved = tmp_path / "saved.parm"
    assert airship("param", "save", str(saved), port=port).returncode == 0
    values = table.parse_parm(saved.read_text())  # MAVProxy's format, read back by the table
    assert values["CTRL_LAW"] == 2 and abs(values["VEL_K3"] - 3.5) < 1e-6
    assert len(values) == len(table.TABLE)

    bad = tmp_path / "bad.parm"
    bad.write_text("VEL_K3 2\nNOT_A_PARAM 1\n")
    failed = airship("param", "load", str(bad), port=port)
    assert failed.returncode == 2 and "NOT_A_PARAM" in failed.stderr
    assert r.ground.param_get("VEL_K3") == 3.5  # a bad file changes nothing


def test_the_tools_name_a_silent_vehicle():
    run = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "arm", "--port", "9",
                          "--timeout", "1"], capture_output=True, text=True, timeout=60)
    assert run.returncode == 1 and "HEARTBEAT" in run.stderr
