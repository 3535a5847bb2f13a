"""``DIR/report.md`` of a campaign: distributions, loss of control, paired differences.

Per scenario and disturbance scale:

- each controller's runs: flown, failed (an error), lost control, with the loss-of-control
  probability and its Wilson 95 % interval; median and quartiles of the steady tracking (RMS
  error from 300 s, or from half a shorter flight: :mod:`gcs_tools.studies.metrics`) and of
  the paper's RMS after 60 s over the runs that kept control; a box plot of both per
  controller;
- every pair of twins in the campaign (each DO variant against its law without the observer,
  and BSMC2 against BSMC1): the paired difference, first minus second, of both figures over the
  runs with the same draws: median, bootstrap 95 % interval of the median, and the fraction of
  runs the first wins (ties count half). A run that lost control counts as infinitely bad; two
  that both lost are a tie. Negative differences favour the first.

The bootstrap's generator is seeded from the campaign's seed, so the report is a function of the
rows alone.
"""

from __future__ import annotations

import math
import os

import numpy as np

from gcs_tools.campaign.spec import CampaignSpec
from gcs_tools.studies.metrics import STEADY_FROM

FIGURES = ("steady_rms_error_m", "rms_error_after_60s_m")
PAIRS = (("do-bs", "bs"), ("do-smc", "smc"), ("do-bsmc1", "bsmc1"), ("do-bsmc2", "bsmc2"),
         ("bsmc2", "bsmc1"), ("do-bsmc2", "do-bsmc1"))
BOOTSTRAP = 2000
Z95 = 1.959963984540054


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a proportion k / n."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    den = 1.0 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, mid - half), min(1.0, mid + half))


def paired(a: np.ndarray, b: np.ndarray, rng: np.random.Generator) -> dict:
    """Paired difference a - b (inf: lost control): median, bootstrap 95 % interval of the
    median, fraction of pairs a wins."""
    both = np.isinf(a) & np.isinf(b)
    with np.errstate(invalid="ignore"):
        d = np.where(both, 0.0, a - b)
    n = len(d)
    if n == 0:
        return {"n": 0, "median": None, "low": None, "high": None, "wins": None}
    idx = rng.integers(0, n, size=(BOOTSTRAP, n))
    meds = np.quantile(d[idx], 0.5, axis=1, method="inverted_cdf")
    low, high = np.quantile(meds, [0.025, 0.975], method="inverted_cdf")
    wins = (np.count_nonzero(d < 0) + 0.5 * np.count_nonzero(d == 0)) / n
    return {"n": n, "median": float(np.quantile(d, 0.5, method="inverted_cdf")),
            "low": float(low), "high": float(high), "wins": float(wins)}


def labels(spec: CampaignSpec) -> dict[str, str]:
    """The figures' names, the steady window's start given (300 s, or half a shorter flight)."""
    return {"steady_rms_error_m": f"steady tracking: RMS error from "
                                  f"{min(STEADY_FROM, 0.5 * spec.duration):g} s (m)",
            "rms_error_after_60s_m": "RMS error after 60 s (m)"}


def _fmt(v, spec=".3g") -> str:
    if v is None:
        return "-"
    if isinstance(v, float) and math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return format(v, spec)


def _value(r: dict, key: str) -> float:
    """A run's figure for pairing: inf if it lost control, NaN if the flight has none (too
    short for it)."""
    if r["lost_control_at_s"] is not None:
        return math.inf
    return math.nan if r[key] is None else float(r[key])


def _group_table(spec, group) -> list[str]:
    lines = ["| controller | runs | failed | lost control | P(lost), 95 % | "
             + " | ".join(f"{labels(spec)[k]}: median [quartiles]" for k in FIGURES) + " |",
             "|" + "---|" * 7]
    for c in spec.controllers:
        rows = group.get(c, [])
        ok = [r for r in rows if not r["error"]]
        lost = [r for r in ok if r["lost_control_at_s"] is not None]
        held = [r for r in ok if r["lost_control_at_s"] is None]
        lo, hi = wilson(len(lost), len(ok))
        cells = []
        for key in FIGURES:
            v = np.array([r[key] for r in held if r[key] is not None], dtype=float)
            cells.append("-" if not len(v) else
                         f"{np.median(v):.3g} [{np.quantile(v, 0.25):.3g}, "
                         f"{np.quantile(v, 0.75):.3g}]")
        p = len(lost) / len(ok) if ok else 0.0
        lines.append(f"| {c} | {len(rows)} | {len(rows) - len(ok)} | {len(lost)} | "
                     f"{p:.2f} [{lo:.2f}, {hi:.2f}] | {cells[0]} | {cells[1]} |")
    return lines


def _pair_table(spec, group, rng) -> list[str]:
    lines = []
    for a, b in PAIRS:
        if a not in spec.controllers or b not in spec.controllers:
            continue
        ra = {r["index"]: r for r in group.get(a, []) if not r["error"]}
        rb = {r["index"]: r for r in group.get(b, []) if not r["error"]}
        common = sorted(set(ra) & set(rb))
        for key in FIGURES:
            va = np.array([_value(ra[i], key) for i in common])
            vb = np.array([_value(rb[i], key) for i in common])
            keep = ~(np.isnan(va) | np.isnan(vb))
            s = paired(va[keep], vb[keep], rng)
            lines.append(f"| {a} - {b} | {labels(spec)[key]} | {s['n']} | "
                         f"{_fmt(s['median'])} | [{_fmt(s['low'])}, {_fmt(s['high'])}] | "
                         f"{_fmt(s['wins'], '.0%')} |")
    if lines:
        lines = ["| pair (first - second) | figure | pairs | median difference (m) | "
                 "bootstrap 95 % | first wins |", "|" + "---|" * 6] + lines
    return lines


def _figure(spec, group, path: str, title: str) -> None:
    from gcs_tools.studies.plots import pyplot

    plt = pyplot()
    fig, axes = plt.subplots(1, len(FIGURES), figsize=(5.5 * len(FIGURES), 3.8))
    for ax, key in zip(np.atleast_1d(axes), FIGURES, strict=True):
        data, names = [], []
        for c in spec.controllers:
            v = [r[key] for r in group.get(c, []) if not r["error"]
                 and r["lost_control_at_s"] is None and r[key] is not None]
            data.append(v or [math.nan])
            names.append(c)
        ax.boxplot(data, tick_labels=names, showfliers=True)
        ax.set_yscale("log")  # errors of centimetres and of tens of metres side by side
        ax.set_title(labels(spec)[key], fontsize=9)
        ax.tick_params(axis="x", labelrotation=45, labelsize=8)
        ax.grid(True, axis="y", alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def write_report(out_dir: str, spec: CampaignSpec, rows: list[dict],
                 figures: bool = True) -> str:
    """Write ``out_dir/report.md`` (and its figures) from ``rows``; returns its path."""
    rng = np.random.default_rng(spec.seed)
    wall = sum(r["wall_s"] or 0.0 for r in rows)
    flown = sum(r["duration_s"] or 0.0 for r in rows)
    md = [f"# Campaign {spec.name}", "",
          f"{len(rows)} runs: controllers {', '.join(spec.controllers)}; scenarios "
          f"{', '.join(spec.scenarios)}; disturbance scales "
          f"{', '.join(f'{s:g}' for s in spec.disturbance_scales)}; {spec.vehicle}; "
          f"{spec.duration:g} s each, {spec.runs} runs per case; base seed {spec.seed}; "
          f"spec digest {spec.digest}.", ""]
    if spec.params:
        md += ["Parameters: " + ", ".join(f"{k} = {v:g}" for k, v in spec.params) + ".", ""]
    if spec.factors:
        md += ["| factor | distribution |", "|---|---|"]
        for f in spec.factors:
            d = f.as_dict()
            args = ", ".join(f"{k} {v}" for k, v in d.items() if k != "distribution")
            md.append(f"| {f.name} | {d['distribution']}: {args} |")
        md.append("")
    md += [f"Flown: {flown:.0f} simulated s in {wall:.0f} s of worker time "
           f"({flown / wall:.0f} times real time per worker)." if wall > 0 else "", ""]
    for sc in spec.scenarios:
        for s in spec.disturbance_scales:
            group: dict[str, list] = {}
            for r in rows:
                if r["scenario"] == sc and r["disturbance_scale"] == s:
                    group.setdefault(r["controller"], []).append(r)
            md += [f"## Scenario {sc}, s = {s:g}", ""] + _group_table(spec, group) + [""]
            pairs = _pair_table(spec, group, rng)
            if pairs:
                md += pairs + [""]
            if figures:
                name = f"fig-{sc}-s{s:g}.png"
                _figure(spec, group, os.path.join(out_dir, name), f"Scenario {sc}, s = {s:g}")
                md += [f"![{name}]({name})", ""]
    errors = [r for r in rows if r["error"]]
    if errors:
        md += ["## Failed runs", ""] + [f"- {r['run_id']}: {r['error']}" for r in errors[:50]]
        if len(errors) > 50:
            md.append(f"- and {len(errors) - 50} more (the `error` column of runs.parquet)")
        md.append("")
    path = os.path.join(out_dir, "report.md")
    with open(path, "w") as fh:
        fh.write("\n".join(md))
    return path
