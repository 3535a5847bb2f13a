"""Two campaigns of the same draws against each other: ``python -m gcs_tools.campaign.versus
BASE OTHER [--out FILE]``.

Two specs that differ only in their parameter overrides (``[params]``) and name fly the same
runs: run N of each has the same seed and the same randomised values (common random numbers),
so each run of OTHER pairs with the run of BASE of the same controller, scenario, scale and
index. For every controller and scenario the table gives OTHER - BASE of the steady tracking and
of the RMS error after 60 s: median, bootstrap 95 % interval of the median and how often OTHER
is better (:func:`gcs_tools.campaign.report.paired`; a flight that lost control counts as
infinitely far), and the losses of control of each. Runs are paired only where both rows hold
the same draws; any other difference is refused.

Exit codes: 0 written; 1 a folder could not be read or the file not written; 2 a bad argument or
campaigns that do not pair.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from gcs_tools.campaign.report import FIGURES, _fmt, _value, paired
from gcs_tools.campaign.store import held_rows

DRAWN = ("seed", "start_north", "start_east", "start_down", "disturbance_azimuth_deg",
         "aero_xy", "aero_z", "aero_moment", "gust_start", "gust_length", "gust_speed",
         "gust_heading_deg", "turbulence_sigma", "vehicle")
"""What two paired runs must share (the draws and the flight), where a row has it."""
NAMES = {"steady_rms_error_m": "steady", "rms_error_after_60s_m": "after 60 s"}


class NotPaired(ValueError):
    """Two campaigns whose runs are not the same draws."""


def _key(r: dict) -> tuple:
    return (r["controller"], r["scenario"], r["disturbance_scale"], r["index"])


def pairs(base: dict[str, dict], other: dict[str, dict]) -> dict[tuple, list[tuple]]:
    """The flown pairs (base row, other row) by (scenario, scale, controller); raises
    :class:`NotPaired` where a run's draws differ."""
    by_key = {_key(r): r for r in base.values() if not r["error"]}
    out: dict[tuple, list[tuple]] = {}
    for r in other.values():
        b = by_key.get(_key(r))
        if b is None or r["error"]:
            continue
        for k in DRAWN:
            if k in b and k in r and b[k] != r[k] and not (b[k] != b[k] and r[k] != r[k]):
                raise NotPaired(f"run {r['run_id']}: {k} is {b[k]!r} in the base and {r[k]!r}")
        out.setdefault((r["scenario"], r["disturbance_scale"], r["controller"]), []).append(
            (b, r))
    return out


def table(base: dict[str, dict], other: dict[str, dict], seed: int = 0) -> list[str]:
    """The Markdown table of OTHER - BASE per scenario, scale and controller."""
    rng = np.random.default_rng(seed)
    lines = ["| scenario | controller | pairs | "
             + " | ".join(f"{NAMES[k]}: median [95 %], other better" for k in FIGURES)
             + " | lost control, base / other |", "|" + "---|" * (4 + len(FIGURES))]
    for (sc, scale, c), ps in sorted(pairs(base, other).items()):
        cells = []
        for key in FIGURES:
            vb = np.array([_value(b, key) for b, _ in ps])
            vo = np.array([_value(o, key) for _, o in ps])
            keep = ~(np.isnan(vb) | np.isnan(vo))
            s = paired(vo[keep], vb[keep], rng)
            cells.append(f"{_fmt(s['median'])} [{_fmt(s['low'])}, {_fmt(s['high'])}], "
                         f"{_fmt(s['wins'], '.0%')}")
        lost = [sum(pair[i]["lost_control_at_s"] is not None for pair in ps) for i in (0, 1)]
        lines.append(f"| {sc} (s = {scale:g}) | {c} | {len(ps)} | " + " | ".join(cells)
                     + f" | {lost[0]} / {lost[1]} |")
    return lines


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m gcs_tools.campaign.versus",
                                description="pair two campaigns flown on the same draws")
    p.add_argument("base", help="the first campaign's folder (the reference)")
    p.add_argument("other", help="the second campaign's folder")
    p.add_argument("--out", default=None, help="write the table here instead of stdout")
    try:
        args = p.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    rows = []
    for folder in (args.base, args.other):
        try:
            held = held_rows(folder)
        except OSError as exc:
            print(f"versus: {folder}: {exc}", file=sys.stderr)
            return 1
        if not held:
            print(f"versus: {folder} holds no campaign rows", file=sys.stderr)
            return 2
        rows.append(held)
    try:
        text = "\n".join(table(*rows)) + "\n"
    except NotPaired as exc:
        print(f"versus: the campaigns do not pair: {exc}", file=sys.stderr)
        return 2
    if args.out is None:
        sys.stdout.write(text)
        return 0
    try:
        with open(args.out, "w", encoding="utf-8") as fh:
            fh.write(text)
    except OSError as exc:
        print(f"versus: cannot write {args.out}: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
