"""Two campaigns of the same draws paired run by run (gcs_tools/campaign/versus.py)."""

from __future__ import annotations

import pytest

from gcs_tools.campaign import versus


def _row(c, i, steady, after, lost=None, **draws):
    return {"run_id": f"I-{c}-{i}", "controller": c, "scenario": "I",
            "disturbance_scale": 0.0127, "index": i, "error": "", "seed": 100 + i,
            "start_north": 0.1 * i, "lost_control_at_s": lost, "steady_rms_error_m": steady,
            "rms_error_after_60s_m": after, **draws}


def test_runs_pair_by_index_and_the_difference_is_other_minus_base():
    base = {r["run_id"]: r for r in [_row("bsmc2", i, 1.0 + i, 2.0) for i in range(20)]}
    other = {r["run_id"]: r for r in [_row("bsmc2", i, 0.5 + i, 2.0) for i in range(20)]}
    other["I-bsmc2-3"]["lost_control_at_s"] = 100.0   # lost: infinitely worse
    lines = versus.table(base, other)
    assert len(lines) == 3
    cells = [c.strip() for c in lines[2].split("|")[1:-1]]
    assert cells[:3] == ["I (s = 0.0127)", "bsmc2", "20"]
    assert cells[3].startswith("-0.5 [") and cells[3].endswith("95%")  # 19 of 20 better
    assert cells[4].startswith("0 [") and cells[5] == "0 / 1"


def test_runs_of_other_draws_are_refused():
    base = {"a": _row("bs", 0, 1.0, 1.0)}
    other = {"a": _row("bs", 0, 1.0, 1.0, start_north=5.0)}
    with pytest.raises(versus.NotPaired, match="start_north"):
        versus.table(base, other)


def test_a_campaign_against_itself_is_a_draw_and_bad_folders_exit_2(tmp_path, capsys):
    out = tmp_path / "t.md"
    assert versus.main(["docs/results/campaign", "docs/results/campaign", "--out",
                        str(out)]) == 0
    rows = out.read_text().splitlines()[2:]
    assert len(rows) == 24 and all("| 0 [0, 0], 50% | 0 [0, 0], 50% |" in r for r in rows)
    assert versus.main([str(tmp_path / "none"), "docs/results/campaign"]) == 2
    assert "holds no campaign rows" in capsys.readouterr().err
    assert versus.main(["--nope"]) == 2
