"""The ``airship`` command: JSON output agrees with the library; bad input exits 2."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from airship.physics import vehicle as V
from airship.analysis.trim import TrimRequest, trim


def airship(*args):
    return subprocess.run([sys.executable, "-m", "gcs_tools.cli", *args], capture_output=True,
                          text=True, timeout=300)


def test_trim_json_matches_the_library():
    out = airship("trim", "--vehicle", "paper", "--speed", "20", "--json")
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)
    res = trim(V.PAPER, TrimRequest(speed=20.0))
    assert d["feasible"] is True
    assert d["T_x_N"] == pytest.approx(res.t_x)
    assert d["T_z_N"] == pytest.approx(res.t_z)


def test_trim_reports_the_infeasible_turn_in_words():
    out = airship("trim", "--vehicle", "paper", "--speed", "20", "--turn-radius", "955")
    assert out.returncode == 0
    assert "INFEASIBLE" in out.stdout and "rudder_upper" in out.stdout


def test_authority_json_names_the_components_beyond():
    out = airship("authority", "--vehicle", "physical", "--scenario", "I", "--json")
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)
    assert "M" in d["beyond_authority"]
    assert d["helix"]["largest_disturbance_scale"] == 0.0
    assert len(d["axes"]) == 6


@pytest.mark.parametrize("args, words", [
    (("trim", "--vehicle", "blimp", "--speed", "20"), "unknown vehicle 'blimp'"),
    (("trim", "--speed", "-5"), "speed must be > 0"),
    (("trim", "--speed", "fast"), "speed must be a number"),
    (("trim", "--speed", "nan"), "speed must be finite"),
    (("trim", "--speed", "20", "--turn-radius", "0"), "turn radius must be at least 1 m"),
    (("authority", "--speed", "-1"), "speed must be >= 0"),
    (("authority", "--scenario", "IV"), "invalid choice: 'IV'"),
    (("authority", "--disturbance-scale", "x"), "disturbance scale must be a number"),
    (("trim",), "--speed"),
])
def test_bad_input_exits_2_naming_the_problem(args, words):
    out = airship(*args)
    assert out.returncode == 2
    assert words in out.stderr


def _options(parser, path):
    """Every argument of ``parser`` and its subcommands, as (command path, argument, help)."""
    import argparse

    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            for name, sub in a.choices.items():
                yield from _options(sub, path + [name])
        elif not isinstance(a, (argparse._HelpAction, argparse._VersionAction)):
            yield " ".join(path), "/".join(a.option_strings) or a.dest, a.help


def test_every_option_of_every_command_has_plain_help():
    import re

    from autopilot.__main__ import build_parser as autopilot_parser
    from gcs_tools.cli import build_parser
    from sitl.__main__ import build_parser as sitl_parser

    found = [*_options(build_parser(), ["airship"]), *_options(sitl_parser(), ["sitl"]),
             *_options(autopilot_parser(), ["autopilot"])]
    assert len(found) > 100
    missing = [f"{c} {a}" for c, a, h in found if not h]
    marked = [f"{c} {a}: {h}" for c, a, h in found if h and re.search(r"`|\*\*|<[a-z]+>", h)]
    assert not missing and not marked, (missing, marked)


def test_version():
    p = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "--version"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 0 and p.stdout.startswith("airship ") and "." in p.stdout
