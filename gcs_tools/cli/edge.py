"""``airship edge --out DIR``: the studies of control at the edge of authority
(:mod:`gcs_tools.studies.edge`; docs/results.md, "At the edge of authority").

Exit codes: 0 done; 1 the results could not be written; 2 a bad argument (nothing is flown).
"""

from __future__ import annotations

import sys

from airship.argtypes import integer, number


def add_parser(sub) -> None:
    p = sub.add_parser("edge", help="fly the studies of control at the edge of authority "
                                    "(spread, approach, lumped disturbance, chatter, "
                                    "holdable scale)")
    p.add_argument("--out", required=True, help="results folder (edge.json, report.md)")
    p.add_argument("--workers", type=integer("workers", 1, 256), default=None,
                   help="processes flying at once (default: the core count)")
    p.add_argument("--duration", type=number("duration", 0.0, strict=True), default=600.0,
                   help="simulated seconds of each flight (default 600)")
    p.add_argument("--controllers", nargs="+", default=None, metavar="NAME",
                   help="ready parameter sets (default: all eight)")
    p.add_argument("--settings", nargs="+", default=None, metavar="NAME",
                   help="settings to fly: paper, bounded, joined, actuated, layered, "
                        "floating (default: all six)")
    p.add_argument("--fresh", action="store_true",
                   help="fly every flight again instead of reusing those of OUT/edge.json")
    p.add_argument("--results-md", default=None, metavar="FILE",
                   help="also write the report into FILE between its edge markers "
                        "(docs/results.md)")
    p.set_defaults(func=cmd_edge)


def _fail(msg: str, code: int = 2) -> int:
    print(f"airship edge: {msg}", file=sys.stderr)
    return code


def cmd_edge(args) -> int:
    from gcs_tools.studies.compare import CONTROLLERS
    from gcs_tools.studies.edge import MARK_BEGIN, MARK_END, SETTINGS, run_edge

    controllers = tuple(args.controllers or CONTROLLERS)
    settings = tuple(args.settings or SETTINGS)
    for name in controllers:
        if name not in CONTROLLERS:
            return _fail(f"unknown controller {name!r}: one of {', '.join(CONTROLLERS)}")
    for name in settings:
        if name not in SETTINGS:
            return _fail(f"unknown setting {name!r}: one of {', '.join(SETTINGS)}")
    if args.results_md is not None:
        try:
            with open(args.results_md, encoding="utf-8") as fh:
                doc = fh.read()
        except (OSError, UnicodeDecodeError) as exc:
            return _fail(f"--results-md {args.results_md}: {exc}")
        if MARK_BEGIN not in doc or MARK_END not in doc:
            return _fail(f"--results-md {args.results_md} has no {MARK_BEGIN} ... {MARK_END} "
                         "section")

    def progress(n: int) -> None:
        if n % 10 == 0:
            print(f"airship edge: {n} flights flown", file=sys.stderr, flush=True)

    try:
        run_edge(args.out, args.workers, args.duration, controllers, settings,
                 args.results_md, progress, args.fresh)
    except OSError as exc:
        return _fail(f"cannot write the results: {exc}", 1)
    print(f"airship edge: wrote {args.out}/edge.json and {args.out}/report.md")
    return 0
