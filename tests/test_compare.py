"""``airship compare``: metrics, table and figures of a short comparison."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest


def test_compare_writes_metrics_table_and_figures(tmp_path):
    out = tmp_path / "cmp"
    run = subprocess.run(
        [sys.executable, "-m", "gcs_tools.cli", "compare", "--scenario", "III",
         "--disturbance-scale", "0.01", "--controllers", "do-bsmc2", "bsmc2",
         "--duration", "65", "--out", str(out), "--json"],
        capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    data = json.loads((out / "metrics.json").read_text())
    assert json.loads(run.stdout) == data
    names = [m["controller"] for m in data["controllers"]]
    assert names == ["do-bsmc2", "bsmc2"]
    for m in data["controllers"]:
        assert m["duration_s"] == 65.0 and m["lost_control_at_s"] is None
        assert len(m["observer_rms_error"]) == 6 and m["realtime_factor"] > 1.0
    table = (out / "table.md").read_text()
    assert "| do-bsmc2 |" in table and "position_error.png" in table
    for png in ("position_error", "attitude", "rates", "disturbance_estimates", "speeds",
                "controls", "wind"):
        head = (out / f"{png}.png").read_bytes()[:8]
        assert head == b"\x89PNG\r\n\x1a\n"


def test_compare_applies_parameter_overrides(tmp_path):
    out = tmp_path / "cmp"
    run = subprocess.run(
        [sys.executable, "-m", "gcs_tools.cli", "compare", "--controllers", "do-bsmc2",
         "--duration", "5", "--param", "VEL_K3=2", "--no-figures", "--out", str(out)],
        capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    data = json.loads((out / "metrics.json").read_text())
    assert data["params"] == {"VEL_K3": 2.0}
    assert not list(out.glob("*.png"))


@pytest.mark.parametrize("args, words", [
    (("--controllers", "pid"), "unknown controller 'pid'"),
    (("--param", "VEL_K3"), "expected NAME=VALUE"),
    (("--param", "VEL_K9=1"), "unknown parameter 'VEL_K9'"),
    (("--param", "VEL_K3=1e9"), "outside"),
    (("--duration", "-5"), "duration must be > 0"),
    (("--seed", "x"), "seed must be an integer"),
])
def test_compare_refuses_bad_arguments(tmp_path, args, words):
    run = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "compare", *args, "--out",
                          str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert run.returncode == 2 and words in run.stderr
