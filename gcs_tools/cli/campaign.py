"""``airship campaign SPEC.toml --out DIR``: fly a campaign, or replay one of its runs.

Exit codes: 0 done; 1 a replay that does not match its campaign row, or a cluster that cannot
be reached or is lost (or a results folder that cannot be written); 2 a bad spec or argument
(nothing is written); 130 interrupted (the rows flown so far are kept: the same command flies
the rest).
"""

from __future__ import annotations

import json
import os
import re
import signal
import sys
import threading

from airship.argtypes import integer

SCHEDULER = re.compile(r"^(tcp|tls|ucx|inproc|ws|wss)://[^\s/]+$")


def _scheduler(text: str) -> str:
    import argparse

    if not SCHEDULER.match(text):
        raise argparse.ArgumentTypeError(
            f"expected a Dask scheduler address like tcp://HOST:PORT, got {text!r}")
    return text


def add_parser(sub) -> None:
    p = sub.add_parser("campaign", help="fly many randomised runs on Dask and report paired "
                                        "statistics (docs/campaigns.md)")
    p.add_argument("spec", metavar="SPEC.toml", help="the campaign's spec")
    p.add_argument("--out", required=True, help="results folder (re-running the same spec "
                                                "into it flies only the missing runs)")
    p.add_argument("--workers", type=integer("workers", 1, 4096), default=None,
                   help="worker processes of the embedded cluster (default: the core count)")
    p.add_argument("--scheduler", type=_scheduler, default=None, metavar="ADDRESS",
                   help="a running Dask scheduler, tcp://HOST:PORT, instead of the embedded "
                        "cluster")
    p.add_argument("--replay", default=None, metavar="RUN_ID",
                   help="fly this run alone, write its metrics and figures under "
                        "OUT/replay/RUN_ID and compare them with the campaign's row")
    p.add_argument("--no-report", action="store_true", help="skip report.md and its figures")
    p.set_defaults(func=cmd_campaign)


def _fail(msg: str, code: int = 2) -> int:
    print(f"airship campaign: {msg}", file=sys.stderr)
    return code


def cmd_campaign(args) -> int:
    from gcs_tools.campaign.spec import SpecError, load

    if args.workers is not None and args.scheduler is not None:
        return _fail("--workers sizes the embedded cluster; with --scheduler the running "
                     "cluster's workers fly the runs")
    try:
        spec, text = load(args.spec)
        if args.replay is not None:
            run = spec.find(args.replay)
    except SpecError as exc:
        return _fail(str(exc))
    if args.replay is not None:
        return replay(spec, run, args.out)
    return fly(spec, text, args)


def _same(a, b) -> bool:
    return a == b or (a != a and b != b)  # NaN equals NaN here


def replay(spec, run, out_dir: str) -> int:
    from gcs_tools.campaign import runs as R
    from gcs_tools.campaign.store import held_rows
    from gcs_tools.studies.plots import write_figures

    flight, row = R.fly_one(spec, run)
    folder = os.path.join(out_dir, "replay", run.run_id)
    os.makedirs(folder, exist_ok=True)
    with open(os.path.join(folder, "metrics.json"), "w") as fh:
        json.dump(row, fh, indent=2)
    if flight is not None:
        write_figures([flight], folder, f"{run.run_id} ({spec.name})")
    print(json.dumps(row, indent=2))
    held = held_rows(out_dir).get(run.run_id)
    if held is None:
        print(f"replay: {run.run_id} written to {folder}; the campaign in {out_dir} has no "
              "row for it yet", file=sys.stderr)
        return 0
    differ = [k for k in row if k != "wall_s" and not _same(row[k], held.get(k))]
    if differ:
        return _fail(f"replay of {run.run_id} differs from its campaign row in: "
                     f"{', '.join(differ)}", 1)
    print(f"replay: {run.run_id} identical to its campaign row (all but wall_s); written to "
          f"{folder}", file=sys.stderr)
    return 0


def fly(spec, text: str, args) -> int:
    from gcs_tools.campaign import engine
    from gcs_tools.campaign.store import SpecMismatch, Store
    from gcs_tools.studies.bench import machine

    try:
        store = Store(args.out, spec, text, machine())
    except SpecMismatch as exc:
        return _fail(str(exc))
    total = len(spec.all_runs())
    missing = total - len(store.done & {r.run_id for r in spec.all_runs()})
    where = args.scheduler or f"a local cluster of {args.workers or os.cpu_count()} workers"
    print(f"campaign {spec.name}: {total} runs, {total - missing} already in {args.out}, "
          f"flying {missing} on {where}", file=sys.stderr, flush=True)
    stop = threading.Event()

    def interrupt(signum, frame):
        # The first Ctrl-C (or SIGTERM) ends the campaign at the next row, whatever Dask is
        # waiting on; a second one interrupts at once.
        if stop.is_set():
            raise KeyboardInterrupt
        stop.set()

    previous = {sig: signal.signal(sig, interrupt) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        res = engine.fly_missing(spec, store, args.workers, args.scheduler, stop=stop)
        if stop.is_set() and len(store.done) < total:
            raise KeyboardInterrupt
    except KeyboardInterrupt:
        print(f"campaign interrupted: {len(store.done)} of {total} runs kept in {args.out}; "
              "the same command flies the rest", file=sys.stderr)
        return 130
    except OSError as exc:  # the scheduler unreachable or lost, or the results folder
        where = f"the Dask scheduler {args.scheduler}" if args.scheduler else "the local cluster"
        return _fail(f"{where} or {args.out} failed: {exc}", 1)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    path = store.finish()
    summary = {"runs": total, "flown": res["flown"], "failed_now": res["failed"],
               "failed": sum(1 for r in store.rows.values() if r["error"]),
               "wall_s": round(res["wall_s"], 2), "results": path}
    if not args.no_report:
        from gcs_tools.campaign.report import write_report

        summary["report"] = write_report(args.out, spec, list(store.rows.values()))
    print(json.dumps(summary))
    return 0
