"""``airship edge``: the studies of control at the edge of authority fly, report and splice
their report into the results page (gcs_tools/studies/edge.py)."""

from __future__ import annotations

import json

import pytest

from gcs_tools.cli import main
from gcs_tools.studies import edge


def test_the_studies_fly_every_setting_and_write_their_report(tmp_path):
    page = tmp_path / "results.md"
    page.write_text("# R\n\nkept\n\n<!-- edge:begin -->\nstale\n<!-- edge:end -->\n\nkept too\n")
    res = edge.run_edge(str(tmp_path / "out"), workers=2, duration=30.0,
                        controllers=("bsmc2", "do-bsmc2"), settings=("paper", "joined"),
                        results_md=str(page))
    assert len(res["spread"]) == 2 * 2 * edge.STARTS
    assert {r["start"] for r in res["spread"]} == set(range(edge.STARTS))
    # A moved start changes the flight; the same job flies the same to the bit.
    rms = [r["rms_error_after_60s_m"] for r in res["spread"]]
    again = edge.fly_one({**res["spread"][1], "duration": 30.0})
    assert again == res["spread"][1]
    assert len({r["steady_rms_error_m"] for r in res["spread"]}) > 2 and rms == [None] * len(rms)
    assert len(res["scale_003"]) == 2 and all(r["controller"] == "do-bsmc2"
                                              for r in res["scale_003"])
    assert {(r["setting"], r["controller"]) for r in res["holdable"]} == {
        (s, c) for s in ("paper", "joined") for c in ("bsmc2", "do-bsmc2")}
    # 30 s flights hold nothing (600 s are asked for): every bisection ends at the low end.
    assert all(r["holds_up_to"] == edge.BISECT[0] for r in res["holdable"])
    saved = json.loads((tmp_path / "out" / "edge.json").read_text())
    assert saved["spread"] == res["spread"]
    text = page.read_text()
    assert "stale" not in text and text.startswith("# R\n\nkept\n") and "kept too" in text
    assert (tmp_path / "out" / "report.md").read_text() in text
    assert "| do-bsmc2 | joined |" in text


@pytest.mark.parametrize("args, words", [
    (["--controllers", "nope"], "unknown controller 'nope'"),
    (["--settings", "wild"], "unknown setting 'wild'"),
    (["--duration", "-3"], "duration"),
    (["--workers", "0"], "workers"),
])
def test_bad_arguments_exit_2_naming_them(tmp_path, capsys, args, words):
    with pytest.raises(SystemExit) as e:
        raise SystemExit(main(["edge", "--out", str(tmp_path / "o"), *args]))
    assert e.value.code == 2
    assert words in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_a_results_page_without_markers_is_refused_before_flying(tmp_path, capsys):
    page = tmp_path / "r.md"
    page.write_text("no markers\n")
    assert main(["edge", "--out", str(tmp_path / "o"), "--results-md", str(page)]) == 2
    assert "no <!-- edge:begin -->" in capsys.readouterr().err
    assert not (tmp_path / "o").exists() and page.read_text() == "no markers\n"


def test_a_second_run_into_the_same_folder_reuses_its_flights(tmp_path):
    out = str(tmp_path / "out")
    first = edge.run_edge(out, workers=2, duration=20.0, controllers=("bsmc2",),
                          settings=("paper",))
    flown = []
    again = edge.run_edge(out, workers=2, duration=20.0, controllers=("bsmc2",),
                          settings=("paper", "bounded"), progress=flown.append)
    # Only the new setting flies: its six starts, nominal, II and III (it is not bisected).
    assert len(flown) == edge.STARTS + 3
    assert [r for r in again["spread"] if r["setting"] == "paper"] == first["spread"]
    assert [r for r in again["holdable"] if r["setting"] == "paper"] == first["holdable"]
    flown.clear()
    edge.run_edge(out, workers=2, duration=20.0, controllers=("bsmc2",), settings=("paper",),
                  progress=flown.append, fresh=True)
    assert len(flown) == edge.STARTS + 3 + edge.BISECT[2]
