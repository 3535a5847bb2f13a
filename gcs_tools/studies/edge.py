"""Control at the edge of authority: the studies behind docs/results.md's section of that name
(``airship edge``).

Each study flies the eight controllers in process (:func:`gcs_tools.sim.fly`) under named
**settings**, each a vehicle profile and parameter overrides:

- ``paper``: the paper's experiment as the defaults fly it (profile ``paper-dt``: thrust and
  tilt at once; the path from its start; eq. (51) and u_f as written);
- ``bounded``: the same with anti-windup (CTRL_AW 1, docs/spec/control.md §11.8, §13.3);
- ``joined``: anti-windup and a joining path onto the helix (GUID_JOIN 1, guidance §7.10);
- ``actuated``: ``joined`` on the assumed propeller and tilt dynamics (profile
  ``paper-dt-act``, dynamics §5.1);
- ``layered``: ``actuated`` with the sliding laws' boundary layer widened from 0.05 to
  0.2 rad/s (ATT_BLAYER, control §11.7): inside the layer the switching term is a gain of
  zeta / layer, 20 /s as the defaults have it, beyond what propellers lagging by 0.3 s follow;
- ``floating``: anti-windup, the bank floating on the pendulum (GUID_BANK_FREE 1, guidance
  §7.11) and the roll put after the other channels in the allocation (ALLOC_W_L 1e7, ten times
  the typical roll demand of the defaults: allocation §9.4).

The studies, as the metrics of :mod:`gcs_tools.studies.metrics` answer them:

- **spread**: Scenario I at s = 0.0127 from the start as given and moved by up to 1 cm on
  each axis (uniform, seed 7), six runs: the spread of the RMS error after 60 s
  (:data:`SPREAD_SETTINGS`);
- **nominal**: when each controller first comes within 2 m of the path;
- **scenarios**: I, II and III at s = 0.0127: the approach, the steady tracking, the gust's
  window, the adaptive estimate beside the lumped disturbance, the observer's error against
  it, the chatter;
- **scale 0.03**: Scenario I at s = 0.03, the DO variants;
- **holdable**: the largest scale of Scenario I each controller holds (600 s without loss of
  control, steady RMS below 2 m), by bisection between 0.0127 and 0.05
  (:data:`BISECT_SETTINGS`).

Everything goes to ``OUT/edge.json`` and ``OUT/report.md``; with ``results_md`` the report
also replaces the part of that file between its two markers. The flights are independent and
run in a process pool. Re-running into the same ``OUT`` reuses every flight of ``edge.json``
with the same setting (profile and parameters), controller, scenario, scale, start and
duration, so adding a setting flies only its flights (``fresh`` flies everything again: after a
change of the code that flies them).
"""

from __future__ import annotations

import json
import math
import os
import pathlib
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace

import numpy as np

from airship.physics import vehicle as V
from airship.physics.state import State
from gcs_tools.studies.compare import CONTROLLERS
from gcs_tools.studies.metrics import metrics
from sitl.scenarios import INITIAL_STATE, get_scenario

SETTINGS = {
    "paper": ("paper-dt", {}),
    "bounded": ("paper-dt", {"CTRL_AW": 1}),
    "joined": ("paper-dt", {"CTRL_AW": 1, "GUID_JOIN": 1, "GUID_JOIN_ACC": 0.1}),
    "actuated": ("paper-dt-act", {"CTRL_AW": 1, "GUID_JOIN": 1, "GUID_JOIN_ACC": 0.1}),
    "layered": ("paper-dt-act", {"CTRL_AW": 1, "GUID_JOIN": 1, "GUID_JOIN_ACC": 0.1,
                                 "ATT_BLAYER": 0.2}),
    "floating": ("paper-dt", {"CTRL_AW": 1, "GUID_BANK_FREE": 1, "ALLOC_W_L": 1e7}),
}
SPREAD_SETTINGS = ("paper", "bounded", "joined", "floating")
"""The settings of the spread (the others fly its unmoved start only)."""
BISECT_SETTINGS = ("paper", "joined", "floating")
"""The settings whose holdable scale is bisected."""
SCALE = 0.0127
HIGH_SCALE = 0.03
BISECT = (SCALE, 0.05, 5)   # low, high, steps
STARTS = 6
START_MOVE = 0.01           # m, each axis
HOLD_STEADY = 2.0           # m: "holds" means steady RMS below this, 600 s flown
MARK_BEGIN, MARK_END = "<!-- edge:begin -->", "<!-- edge:end -->"
KEEP = ("rms_error_after_60s_m", "steady_rms_error_m", "approach_time_2m_s", "peak_error_m",
        "saturated_time_s", "lost_control_at_s", "lost_control_reason", "post_gust_rms_error_m",
        "gust_recovery_at_s", "adaptive_peak_after_approach",
        "lumped_angular_peak_after_approach", "observer_lumped_rms", "lumped_rms",
        "thrust_reversals_per_min", "surface_swings_per_min", "thrust_rate_max_N_s",
        "tilt_rate_max_rad_s", "surface_rate_max_rad_s", "speed_overshoot_m_s", "thrust_rms_N",
        "surface_rms_deg", "wind_estimate_rms_m_s")


def moved_start(k: int) -> State:
    """The scenario's start, moved by up to START_MOVE per axis (run k > 0; k = 0 as given)."""
    if k == 0:
        return INITIAL_STATE
    d = np.random.default_rng([7, k]).uniform(-START_MOVE, START_MOVE, 3)
    return replace(INITIAL_STATE, p_n=tuple(float(v) for v in np.add(INITIAL_STATE.p_n, d)))


def fly_one(job: dict) -> dict:
    """One flight of ``job`` (setting, controller, scenario, scale, start, duration): the job
    with the metrics of :data:`KEEP`."""
    from gcs_tools.sim import fly

    profile, params = SETTINGS[job["setting"]]
    sc = get_scenario(job["scenario"], disturbance_scale=job["scale"])
    sc = replace(sc, initial=moved_start(job.get("start", 0)))
    f = fly(job["controller"], sc, V.get_profile(profile), duration=job["duration"],
            params=dict(params))
    m = metrics(f)
    return {**job, **{k: m[k] for k in KEEP}}


def job_key(job: dict) -> str:
    """What makes two flights the same: the setting's name, profile and parameters, the
    controller, scenario, scale, start and duration."""
    return json.dumps([job["setting"], SETTINGS.get(job["setting"]), job["controller"],
                       job["scenario"], job["scale"], job.get("start", 0), job["duration"]])


def known_flights(path: pathlib.Path) -> tuple[list[dict], list[dict]]:
    """The flights and the bisected holdable scales of an earlier ``edge.json`` whose settings
    are still defined as they were (none if there is no readable file)."""
    try:
        old = json.loads(path.read_text())
    except (OSError, ValueError):
        return [], []
    if not isinstance(old, dict):
        return [], []
    same = {k for k, v in old.get("settings", {}).items()
            if k in SETTINGS and [v.get("profile"), v.get("params")] == list(SETTINGS[k])}
    rows = [r for key in ("spread", "nominal", "scenarios", "scale_003", "bisection")
            for r in old.get(key, [])]
    duration = old.get("duration_s")
    holdable = [{**r, "bisect": list(BISECT), "duration": duration}
                for r in old.get("holdable", []) if isinstance(r, dict)
                and r.get("setting") in same and r.get("bisect", list(BISECT)) == list(BISECT)
                and r.get("duration", duration) == duration]
    return ([r for r in rows if isinstance(r, dict) and r.get("setting") in same
             and "duration" in r], holdable)


def _holds(r: dict) -> bool:
    return (r["lost_control_at_s"] is None and r["steady_rms_error_m"] is not None
            and r["steady_rms_error_m"] < HOLD_STEADY)


class Study:
    """The studies' flights on a pool of ``workers`` processes; ``duration`` s each."""

    def __init__(self, workers: int, duration: float = 600.0, controllers=CONTROLLERS,
                 settings=tuple(SETTINGS), progress=None, known=(), known_holdable=()):
        self.workers, self.duration = workers, duration
        self.controllers, self.settings = tuple(controllers), tuple(settings)
        self.progress = progress
        self.flown = 0
        self.flights = {job_key(r): r for r in known}  # every flight, flown or reused
        self.holdable = {(r["setting"], r["controller"]): r for r in known_holdable}
        self.bisection: list[dict] = []  # the bisection's flights (reused ones included)

    def _run(self, pool, jobs: list[dict]) -> list[dict]:
        jobs = [{**j, "duration": self.duration} for j in jobs]
        todo = [j for j in jobs if job_key(j) not in self.flights]
        for r in pool.map(fly_one, todo):
            self.flights[job_key(r)] = r
            self.flown += 1
            if self.progress is not None:
                self.progress(self.flown)
        return [self.flights[job_key(j)] for j in jobs]

    def run(self) -> dict:
        c, s = self.controllers, self.settings
        spread = [st for st in s if st in SPREAD_SETTINGS]
        with ProcessPoolExecutor(self.workers) as pool:
            res = {
                "spread": self._run(pool, [
                    dict(setting=st, controller=x, scenario="I", scale=SCALE, start=k)
                    for st in spread for x in c for k in range(STARTS)]),
                "nominal": self._run(pool, [
                    dict(setting=st, controller=x, scenario="nominal", scale=0.0)
                    for st in s for x in c]),
                "scenarios": self._run(pool, [
                    dict(setting=st, controller=x, scenario=sc, scale=SCALE)
                    for st in s for x in c for sc in ("I", "II", "III")
                    if sc != "I" or st not in spread]),
                "scale_003": self._run(pool, [
                    dict(setting=st, controller=x, scenario="I", scale=HIGH_SCALE)
                    for st in s for x in c if x.startswith("do-")]),
            }
            res["holdable"] = self._bisect(pool)
        res["scenarios"] += [r for r in res["spread"] if r["start"] == 0]
        return {"settings": {k: {"profile": p, "params": v} for k, (p, v) in SETTINGS.items()
                             if k in s},
                "duration_s": self.duration, **res, "bisection": self.bisection}

    def _bisect(self, pool) -> list[dict]:
        """The largest holdable scale per (setting, controller), bisecting all at once."""
        lo0, hi0, steps = BISECT
        keys = [(st, x) for st in self.settings if st in BISECT_SETTINGS
                for x in self.controllers if (st, x) not in self.holdable]
        bracket = {k: (lo0, hi0) for k in keys}
        for _ in range(steps):
            mids = {k: 0.5 * (lo + hi) for k, (lo, hi) in bracket.items()}
            got = self._run(pool, [dict(setting=k[0], controller=k[1], scenario="I",
                                        scale=round(mids[k], 5)) for k in keys])
            self.bisection += got
            for k, r in zip(keys, got, strict=True):
                lo, hi = bracket[k]
                bracket[k] = (mids[k], hi) if _holds(r) else (lo, mids[k])
        found = {k: {"setting": k[0], "controller": k[1], "holds_up_to": lo, "fails_at": hi,
                     "bisect": list(BISECT), "duration": self.duration}
                 for k, (lo, hi) in bracket.items()}
        return [found.get(k) or self.holdable[k] for k in (
            (st, x) for st in self.settings if st in BISECT_SETTINGS for x in self.controllers)]


# -- the report ---------------------------------------------------------------------------------

def _f(x, digits=3) -> str:
    if x is None:
        return "-"
    if isinstance(x, float) and not math.isfinite(x):
        return str(x)
    return f"{x:.{digits}g}"


def _pick(rows, **match):
    return [r for r in rows if all(r.get(k) == v for k, v in match.items())]


def _spread_table(res) -> list[str]:
    settings = [s for s in res["settings"] if s in SPREAD_SETTINGS]
    out = ["| controller | " + " | ".join(f"{s}: RMS after 60 s, six starts (m) | spread"
                                         for s in settings) + " |",
           "|---|" + "---|---|" * len(settings)]
    for x in sorted({r["controller"] for r in res["spread"]}, key=CONTROLLERS.index):
        cells = []
        for st in settings:
            v = [r["rms_error_after_60s_m"] for r in _pick(res["spread"], setting=st,
                                                          controller=x)]
            v = [a for a in v if a is not None]
            if not v:
                cells += ["-", "-"]
                continue
            cells += [f"{_f(min(v))}-{_f(max(v))}",
                      f"{100 * (max(v) - min(v)) / np.mean(v):.1f} %"]
        out.append(f"| {x} | " + " | ".join(cells) + " |")
    return out


def _per_run_table(rows, settings, columns) -> list[str]:
    head = "| controller | setting | " + " | ".join(name for name, _ in columns) + " |"
    out = [head, "|---|---|" + "---|" * len(columns)]
    for x in sorted({r["controller"] for r in rows}, key=CONTROLLERS.index):
        for st in settings:
            for r in _pick(rows, setting=st, controller=x):
                out.append(f"| {x} | {st} | " + " | ".join(fn(r) for _, fn in columns) + " |")
    return out


def _vec(v, digits=2) -> str:
    return "-" if v is None else "(" + ", ".join(_f(a, digits) for a in v) + ")"


def _ratio(num, den, axes) -> str:
    if num is None or den is None:
        return "-"
    return "(" + ", ".join(_f(num[i] / den[i], 2) if den[i] > 0 else "-" for i in axes) + ")"


def report(res: dict) -> str:
    """The studies' tables, in markdown."""
    s = list(res["settings"])
    lines = ["Settings: " + "; ".join(
        f"`{k}` = profile `{v['profile']}`" + (", " + ", ".join(
            f"{p} {q:g}" for p, q in v["params"].items()) if v["params"] else "")
        for k, v in res["settings"].items()) + f". Every flight {res['duration_s']:g} s.", ""]
    lines += ["Scenario I, s = 0.0127, six starts moved by up to 1 cm:", ""]
    lines += _spread_table(res) + [""]
    lines += ["Nominal: first within 2 m of the path (s) and RMS after 60 s (m):", ""]
    lines += _per_run_table(res["nominal"], s, [
        ("within 2 m at (s)", lambda r: _f(r["approach_time_2m_s"])),
        ("RMS after 60 s (m)", lambda r: _f(r["rms_error_after_60s_m"]))]) + [""]
    for sc in ("I", "II", "III"):
        rows = _pick(res["scenarios"], scenario=sc)
        lines += [f"Scenario {sc}, s = 0.0127:", ""]
        cols = [("lost at (s)", lambda r: _f(r["lost_control_at_s"])),
                ("within 2 m at (s)", lambda r: _f(r["approach_time_2m_s"])),
                ("RMS after 60 s (m)", lambda r: _f(r["rms_error_after_60s_m"])),
                ("steady RMS (m)", lambda r: _f(r["steady_rms_error_m"]))]
        if sc == "III":
            cols += [("200 s after the gust (m)", lambda r: _f(r["post_gust_rms_error_m"])),
                     ("back within 2 m at (s)", lambda r: _f(r["gust_recovery_at_s"])),
                     ("wind estimate RMS error, N E D (m/s)",
                      lambda r: _vec(r["wind_estimate_rms_m_s"]))]
        cols += [("speed overshoot (m/s)", lambda r: _f(r["speed_overshoot_m_s"])),
                 ("RMS thrust (kN)", lambda r: _f(r["thrust_rms_N"] / 1e3)
                  if r["thrust_rms_N"] is not None else "-"),
                 ("RMS surfaces (deg)", lambda r: _f(r["surface_rms_deg"]))]
        cols += [
            ("d_hat peak / lumped peak, p q r", lambda r: _ratio(
                r["adaptive_peak_after_approach"], r["lumped_angular_peak_after_approach"],
                range(3)) if r["controller"].endswith("bsmc2") else "-"),
            ("observer error / lumped, u w p q r", lambda r: _ratio(
                r["observer_lumped_rms"], r["lumped_rms"], (0, 2, 3, 4, 5))
                if r["controller"].startswith("do-") else "-"),
            ("thrust reversals / min", lambda r: _f(r["thrust_reversals_per_min"], 2)),
            ("surface swings / min", lambda r: _f(r["surface_swings_per_min"], 2))]
        lines += _per_run_table(rows, s, cols) + [""]
    lines += [f"Scenario I, s = {HIGH_SCALE:g}, the DO variants:", ""]
    lines += _per_run_table(res["scale_003"], s, [
        ("lost at (s)", lambda r: _f(r["lost_control_at_s"])),
        ("steady RMS (m)", lambda r: _f(r["steady_rms_error_m"]))]) + [""]
    lo, hi, steps = BISECT
    lines += [f"The largest scale of Scenario I held (600 s, steady RMS below "
              f"{HOLD_STEADY:g} m), bisected {steps} times between {lo:g} and {hi:g}:", ""]
    b = [st for st in s if st in BISECT_SETTINGS]
    lines += ["| controller | " + " | ".join(b) + " |", "|---|" + "---|" * len(b)]
    for x in sorted({r["controller"] for r in res["holdable"]}, key=CONTROLLERS.index):
        cells = []
        for st in b:
            (r,) = _pick(res["holdable"], setting=st, controller=x)
            cells.append(f"{r['holds_up_to']:.4f}" if r["holds_up_to"] > lo else
                         f"below {r['fails_at']:.4f}")
        lines.append(f"| {x} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def splice(path: pathlib.Path, text: str) -> None:
    """Replace what lies between the markers of ``path`` with ``text``."""
    doc = path.read_text()
    try:
        head, rest = doc.split(MARK_BEGIN, 1)
        _, tail = rest.split(MARK_END, 1)
    except ValueError:
        raise ValueError(f"{path} has no {MARK_BEGIN} ... {MARK_END} section") from None
    path.write_text(head + MARK_BEGIN + "\n" + text + MARK_END + tail)


def run_edge(out: str, workers: int | None = None, duration: float = 600.0,
             controllers=CONTROLLERS, settings=tuple(SETTINGS), results_md: str | None = None,
             progress=None, fresh: bool = False) -> dict:
    """Fly the studies, write ``out``/edge.json and ``out``/report.md (and splice the report
    into ``results_md``); returns the results. The flights already in ``out``/edge.json are
    reused unless ``fresh``."""
    d = pathlib.Path(out)
    known, holdable = ([], []) if fresh else known_flights(d / "edge.json")
    holdable = [r for r in holdable if r["duration"] == duration]
    res = Study(workers or os.cpu_count() or 1, duration, controllers, settings,
                progress, known, holdable).run()
    d.mkdir(parents=True, exist_ok=True)
    (d / "edge.json").write_text(json.dumps(res, indent=1) + "\n")
    text = report(res)
    (d / "report.md").write_text(text)
    if results_md is not None:
        splice(pathlib.Path(results_md), text)
    return res
