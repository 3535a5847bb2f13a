"""A campaign's spec: the TOML file, checked field by field, and the runs it names.

A spec names the controllers, scenarios, disturbance scales, vehicle, duration, number of runs,
the randomised factors with their distributions, parameter overrides and a base seed
(docs/campaigns.md gives the format). Every run ``i`` draws its factors from the base seed and
``i`` alone, so the runs of every controller, scenario and scale with the same index share their
draws (common random numbers: comparisons are paired), and any run can be flown again alone.
A factor's draw depends on its own name too, not on which other factors the spec has, so adding
a factor leaves the others' draws unchanged.
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
import zlib
from dataclasses import dataclass

import numpy as np

from airship.physics import vehicle as V
from gcs_tools.studies.compare import CONTROLLERS
from params import table
from sitl.scenarios import NAMES as SCENARIOS

FACTORS = {
    # name: (unit, what it sets, the value when the spec does not randomise it)
    "start_north": ("m", "start position offset north of the scenario's start", 0.0),
    "start_east": ("m", "start position offset east of the scenario's start", 0.0),
    "start_down": ("m", "start position offset down from the scenario's start", 0.0),
    "start_speed": ("m/s", "start forward speed (the scenarios' 18 m/s)", 18.0),
    "start_heading_deg": ("deg", "start heading (the scenarios' 0, north)", 0.0),
    "disturbance_azimuth_deg": ("deg", "the constant disturbance of eq. (62) turned about "
                                       "the body z axis", 0.0),
    "aero_xy": ("1", "eq. (67) factor on the hull's X and Y at zero angle of attack (II, III)",
                1.3),
    "aero_z": ("1", "eq. (67) factor on the hull's Z at zero angle of attack (II, III)", 1.3),
    "aero_moment": ("1", "eq. (67) factor on the hull's L, M, N at zero angle of attack "
                         "(II, III)", 0.7),
    "aero_xy_slope": ("1/rad", "eq. (67) slope of the X and Y factor in alpha (II, III)", 0.5),
    "aero_z_slope": ("1/rad", "eq. (67) slope of the Z factor in alpha (II, III)", -0.5),
    "aero_moment_slope": ("1/rad", "eq. (67) slope of the moment factor in alpha (II, III)",
                          -0.5),
    "gust_start": ("s", "the gust's onset (III)", 200.0),
    "gust_length": ("m", "the gust's gradient distance H of eq. (69) (III)", 106.68),
    "gust_speed": ("m/s", "the gust's reference speed U_ref of eq. (69) (III)", 6.3),
    "gust_heading_deg": ("deg", "the heading the gust's first leg blows along (III)", 0.0),
    "turbulence_sigma": ("m/s", "intensity of seeded Dryden turbulence, its seed the run's "
                                "(any scenario; 0: none)", 0.0),
}

DISTRIBUTIONS = {
    # name: (required keys, optional keys)
    "uniform": (("min", "max"), ()),
    "loguniform": (("min", "max"), ()),
    "normal": (("mean", "std"), ("min", "max")),
    "choice": (("values",), ()),
    "fixed": (("value",), ()),
}

TOP_FIELDS = {"name", "controllers", "scenarios", "disturbance_scales", "vehicle", "duration",
              "runs", "seed", "params", "factors"}
MAX_RUNS = 1_000_000
NORMAL_TRIES = 1000


class SpecError(ValueError):
    """A spec that cannot be flown; ``field`` names the culprit."""

    def __init__(self, field: str, message: str):
        super().__init__(f"{field}: {message}")
        self.field = field


@dataclass(frozen=True)
class Factor:
    name: str
    distribution: str
    args: tuple  # the distribution's values, in DISTRIBUTIONS order (None where omitted)

    def draw(self, rng: np.random.Generator) -> float:
        d, a = self.distribution, self.args
        if d == "uniform":
            return float(rng.uniform(a[0], a[1]))
        if d == "loguniform":
            return float(math.exp(rng.uniform(math.log(a[0]), math.log(a[1]))))
        if d == "normal":
            mean, std, lo, hi = a
            for _ in range(NORMAL_TRIES):  # truncated by rejection
                v = float(rng.normal(mean, std))
                if (lo is None or v >= lo) and (hi is None or v <= hi):
                    return v
            raise ValueError(f"factor {self.name}: no draw inside [{lo}, {hi}]")
        if d == "choice":
            return float(a[0][int(rng.integers(len(a[0])))])
        return float(a[0])

    def as_dict(self) -> dict:
        req, opt = DISTRIBUTIONS[self.distribution]
        out = {"distribution": self.distribution}
        for k, v in zip(req + opt, self.args, strict=True):
            if v is not None:
                out[k] = list(v) if isinstance(v, tuple) else v
        return out


@dataclass(frozen=True)
class Run:
    """One flight of a campaign."""

    run_id: str
    index: int
    controller: str
    scenario: str
    disturbance_scale: float


@dataclass(frozen=True)
class CampaignSpec:
    name: str
    controllers: tuple[str, ...]
    scenarios: tuple[str, ...]
    disturbance_scales: tuple[float, ...]
    vehicle: str
    duration: float
    runs: int
    seed: int
    params: tuple[tuple[str, float], ...]
    factors: tuple[Factor, ...]

    def as_dict(self) -> dict:
        return {"name": self.name, "controllers": list(self.controllers),
                "scenarios": list(self.scenarios),
                "disturbance_scales": list(self.disturbance_scales), "vehicle": self.vehicle,
                "duration": self.duration, "runs": self.runs, "seed": self.seed,
                "params": dict(self.params),
                "factors": {f.name: f.as_dict() for f in self.factors}}

    @property
    def digest(self) -> str:
        """Names the campaign: equal for specs that fly the same runs, however written."""
        text = json.dumps(self.as_dict(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def all_runs(self) -> list[Run]:
        """Every run, scenario by scale by index by controller (the order of the results)."""
        return [Run(run_id(sc, s, c, i), i, c, sc, s)
                for sc in self.scenarios for s in self.disturbance_scales
                for i in range(self.runs) for c in self.controllers]

    def run_seed(self, index: int) -> int:
        """The seed of run ``index`` (its turbulence's), from the base seed and the index."""
        ss = np.random.SeedSequence(entropy=self.seed, spawn_key=(index,))
        return int(ss.generate_state(1, dtype=np.uint32)[0])

    def draws(self, index: int) -> dict[str, float]:
        """Run ``index``'s randomised values, by factor name."""
        out = {}
        for f in self.factors:
            key = zlib.crc32(f.name.encode())
            rng = np.random.default_rng(np.random.SeedSequence(entropy=self.seed,
                                                               spawn_key=(index, key)))
            out[f.name] = f.draw(rng)
        return out

    def find(self, rid: str) -> Run:
        for r in self.all_runs():
            if r.run_id == rid:
                return r
        raise SpecError("--replay", f"no run {rid!r} in this spec (ids look like "
                                    f"{self.all_runs()[0].run_id!r})")


def run_id(scenario: str, scale: float, controller: str, index: int) -> str:
    return f"{scenario}-s{scale:g}-{controller}-{index:05d}"


def _number(field, v, lo=-math.inf, hi=math.inf, strict_lo=False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise SpecError(field, f"expected a finite number, got {v!r}")
    if v < lo or (strict_lo and v == lo) or v > hi:
        rng = f"{'>' if strict_lo else '>='} {lo:g}" + (f" and <= {hi:g}" if hi < math.inf
                                                        else "")
        raise SpecError(field, f"must be {rng}, got {v!r}")
    return float(v)


def _integer(field, v, lo, hi) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise SpecError(field, f"expected an integer, got {v!r}")
    if not lo <= v <= hi:
        raise SpecError(field, f"must be between {lo} and {hi}, got {v}")
    return v


def _names(field, v, allowed) -> tuple[str, ...]:
    if not isinstance(v, list) or not v:
        raise SpecError(field, "expected a non-empty list")
    for x in v:
        if x not in allowed:
            raise SpecError(field, f"unknown {x!r}: choose from {', '.join(allowed)}")
    if len(set(v)) != len(v):
        raise SpecError(field, "lists a name twice")
    return tuple(v)


def _factor(name: str, d) -> Factor:
    field = f"factors.{name}"
    if name not in FACTORS:
        raise SpecError(field, f"unknown factor: choose from {', '.join(FACTORS)}")
    if not isinstance(d, dict) or "distribution" not in d:
        raise SpecError(field + ".distribution", "missing (one of "
                        f"{', '.join(DISTRIBUTIONS)})")
    dist = d["distribution"]
    if dist not in DISTRIBUTIONS:
        raise SpecError(field + ".distribution",
                        f"unknown {dist!r}: choose from {', '.join(DISTRIBUTIONS)}")
    req, opt = DISTRIBUTIONS[dist]
    for k in d:
        if k != "distribution" and k not in req + opt:
            raise SpecError(f"{field}.{k}", f"not a field of a {dist} distribution "
                                            f"({', '.join(req + opt)})")
    for k in req:
        if k not in d:
            raise SpecError(f"{field}.{k}", f"missing (a {dist} distribution needs "
                                            f"{', '.join(req)})")
    if dist == "choice":
        vals = d["values"]
        if not isinstance(vals, list) or not vals:
            raise SpecError(field + ".values", "expected a non-empty list of numbers")
        return Factor(name, dist, (tuple(_number(field + ".values", v) for v in vals),))
    args = [_number(f"{field}.{k}", d[k]) if k in d else None for k in req + opt]
    if dist in ("uniform", "loguniform") and args[0] > args[1]:
        raise SpecError(field, f"min {args[0]:g} > max {args[1]:g}")
    if dist == "loguniform" and args[0] <= 0.0:
        raise SpecError(field + ".min", "a loguniform range must be above 0")
    if dist == "normal":
        if args[1] <= 0.0:
            raise SpecError(field + ".std", f"must be > 0, got {args[1]:g}")
        if args[2] is not None and args[3] is not None and args[2] > args[3]:
            raise SpecError(field, f"min {args[2]:g} > max {args[3]:g}")
    return Factor(name, dist, tuple(args))


def parse(data: dict) -> CampaignSpec:
    """A checked spec from the TOML's table; :class:`SpecError` names the first bad field."""
    for k in data:
        if k not in TOP_FIELDS:
            raise SpecError(k, f"unknown field: the fields are {', '.join(sorted(TOP_FIELDS))}")
    for k in ("controllers", "scenarios", "disturbance_scales", "duration", "runs", "seed"):
        if k not in data:
            raise SpecError(k, "missing")
    name = data.get("name", "campaign")
    if not isinstance(name, str) or not name.strip():
        raise SpecError("name", "expected a non-empty string")
    scales = data["disturbance_scales"]
    if not isinstance(scales, list) or not scales:
        raise SpecError("disturbance_scales", "expected a non-empty list of numbers >= 0")
    scales = tuple(_number("disturbance_scales", s, 0.0) for s in scales)
    if len(set(scales)) != len(scales):
        raise SpecError("disturbance_scales", "lists a scale twice")
    vehicle = data.get("vehicle", "paper-dt")
    if vehicle not in V.PROFILES:
        raise SpecError("vehicle", f"unknown {vehicle!r}: choose from {', '.join(V.PROFILES)}")
    params = data.get("params", {})
    if not isinstance(params, dict):
        raise SpecError("params", "expected a table of NAME = value")
    checked = {}
    for k, v in params.items():
        if k not in table.BY_NAME:
            raise SpecError(f"params.{k}", "unknown parameter")
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise SpecError(f"params.{k}", f"expected a number, got {v!r}")
        try:
            checked[k] = table.BY_NAME[k].check(v)
        except ValueError as exc:
            raise SpecError(f"params.{k}", str(exc)) from None
    factors = data.get("factors", {})
    if not isinstance(factors, dict):
        raise SpecError("factors", "expected a table of factor tables")
    return CampaignSpec(
        name=name.strip(),
        controllers=_names("controllers", data["controllers"], CONTROLLERS),
        scenarios=_names("scenarios", data["scenarios"], SCENARIOS),
        disturbance_scales=scales, vehicle=vehicle,
        duration=_number("duration", data["duration"], 0.0, 86400.0, strict_lo=True),
        runs=_integer("runs", data["runs"], 1, MAX_RUNS),
        seed=_integer("seed", data["seed"], 0, 2**63 - 1),
        params=tuple(sorted(checked.items())),
        factors=tuple(_factor(k, factors[k]) for k in sorted(factors)))


def load(path: str) -> tuple[CampaignSpec, str]:
    """The spec of the file ``path`` and its text."""
    try:
        with open(path, "rb") as fh:
            raw = fh.read()
        text = raw.decode("utf-8")
        data = tomllib.loads(text)
    except OSError as exc:
        raise SpecError(path, exc.strerror or str(exc)) from None
    except UnicodeDecodeError:
        raise SpecError(path, "not a UTF-8 text file") from None
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(path, f"not valid TOML: {exc}") from None
    return parse(data), text
