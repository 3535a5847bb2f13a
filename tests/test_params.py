"""The parameter table: one declaration, checked values, ready sets in MAVProxy's format."""

from __future__ import annotations

import math
import pathlib

import pytest

from params import table

PARAMS_DIR = pathlib.Path(table.__file__).resolve().parent


def test_table_is_well_formed():
    names = [p.name for p in table.TABLE]
    assert len(names) == len(set(names))
    for p in table.TABLE:
        assert 1 <= len(p.name) <= 16 and p.name.upper() == p.name
        assert "_" in p.name  # group prefix
        assert p.lo <= p.default <= p.hi
        assert p.kind in (int, float) and p.text
        assert p.check(p.default) == p.default


def test_defaults_are_the_papers_do_bsmc2_gains_except_the_guidance():
    d = table.defaults()
    assert table.CONTROLLERS[d["CTRL_LAW"]] == "bsmc2" and d["CTRL_DO"] == 1
    assert [d[f"NDO_L{i}"] for i in range(1, 7)] == [7.8, 0.008, 2.4, 1.8, 0.275, 0.45]
    assert (d["GUID_SIGMA1"], d["GUID_SIGMA2"]) == (0.1, 0.2)
    # Our guidance law is not the paper's (not public): its c_psi of 12 deg s/m destabilises
    # it from the paper's initial offset under eq. (67) uncertainty (docs/results.md).
    assert d["GUID_C_PSI"] == 2.0
    assert (d["ATT_K1"], d["VEL_K3"], d["ATT_GAMMA_D"]) == (0.5, 4.0, 0.2)


@pytest.mark.parametrize("value, words", [
    (float("nan"), "not finite"), (math.inf, "not finite"), ("abc", "not a number"),
    (1e9, "outside"), (-1.0, "outside"),
])
def test_bad_values_are_refused_with_the_reason(value, words):
    with pytest.raises(ValueError, match=words):
        table.BY_NAME["VEL_K3"].check(value)


def test_integer_parameters_refuse_fractions():
    with pytest.raises(ValueError, match="not an integer"):
        table.BY_NAME["CTRL_LAW"].check(1.5)
    assert table.BY_NAME["CTRL_LAW"].check("2") == 2


def test_validated_refuses_unknown_names():
    with pytest.raises(ValueError, match="unknown parameter 'VEL_K4'"):
        table.validated({"VEL_K4": 1.0})


def test_every_ready_set_loads_and_names_its_law():
    sets = sorted(p.stem for p in PARAMS_DIR.glob("*.parm"))
    assert sets == sorted(["bs", "smc", "bsmc1", "bsmc2", "do-bs", "do-smc", "do-bsmc1",
                           "do-bsmc2"])
    for name in sets:
        values = table.load_set(name)
        law = name.removeprefix("do-")
        assert table.CONTROLLERS[values["CTRL_LAW"]] == law
        assert values["CTRL_DO"] == (1 if name.startswith("do-") else 0)
    bsmc1 = table.load_set("do-bsmc1")
    assert [bsmc1[f"NDO_L{i}"] for i in range(1, 7)] == [2.6, 0.0088, 1.8, 0.5, 0.198, 1.0]
    assert bsmc1["GUID_C_PHI"] == 1.0


def test_parm_format_comments_commas_and_errors():
    text = "# a comment\n\nVEL_K3 2.5  # trailing\nATT_K1,0.7\n"
    assert table.parse_parm(text) == {"VEL_K3": 2.5, "ATT_K1": 0.7}
    with pytest.raises(ValueError, match="line 1: expected 'NAME VALUE'"):
        table.parse_parm("VEL_K3\n")
    with pytest.raises(ValueError, match="line 2: unknown parameter 'NOPE'"):
        table.parse_parm("VEL_K3 1\nNOPE 2\n")
    with pytest.raises(ValueError, match="no parameter set 'pid'"):
        table.load_set("pid")
