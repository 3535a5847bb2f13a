"""The paper's scenarios (section 4) as presets: environment, initial state, reference.

- ``nominal``: no disturbance, no uncertainty, no gust;
- ``I``: the constant disturbance of eq. (62), times the disturbance scale s;
- ``II``: I plus the aerodynamic uncertainty of eq. (67);
- ``III``: II plus the 1-cosine gust of eqs. (68)-(69).

The initial state is p0 = [0, 0, -20000] m, v0 = [18, 0, 0] m/s, level, at rest in rotation;
the reference is the helix of eq. (66). s = 1 is the paper's and is beyond the authority of
every profile (docs/spec/scenarios.md §6; ``airship authority`` computes the largest holdable s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from airship.physics.state import State
from airship.mission.trajectory import Helix
from sitl.environment import PAPER_DISTURBANCE, Environment, Gust, Turbulence

NAMES = ("nominal", "I", "II", "III")

INITIAL_STATE = State(p_n=(0.0, 0.0, -20000.0), euler=(0.0, 0.0, 0.0), v_b=(18.0, 0.0, 0.0),
                      w_b=(0.0, 0.0, 0.0))


@dataclass(frozen=True)
class Scenario:
    """One of the paper's scenarios, ready to build a plant from."""

    name: str
    env: Environment
    initial: State = INITIAL_STATE
    reference: Helix = Helix()

    @property
    def x0(self) -> np.ndarray:
        return self.initial.pack()


def get_scenario(name: str, disturbance_scale: float = 1.0, gust_start: float = 200.0,
                 gust_h: float | None = None, turbulence_seed: int | None = None,
                 turbulence_sigma: float = 0.5) -> Scenario:
    """Preset ``name`` (``nominal``, ``I``, ``II``, ``III``) with the given options.

    ``turbulence_seed`` adds the seeded turbulence field to any scenario.
    """
    if name not in NAMES:
        raise ValueError(f"unknown scenario {name!r}: choose one of {', '.join(NAMES)}")
    if not (math.isfinite(disturbance_scale) and disturbance_scale >= 0.0):
        raise ValueError(f"disturbance scale must be a number >= 0, got {disturbance_scale!r}")
    level = NAMES.index(name)
    gust = None
    if level >= 3:
        gust = Gust(start=gust_start) if gust_h is None else Gust(start=gust_start, h=gust_h)
    env = Environment(
        disturbance=PAPER_DISTURBANCE if level >= 1 else (0.0,) * 6,
        disturbance_scale=disturbance_scale,
        uncertainty=level >= 2,
        gust=gust,
    )
    if turbulence_seed is not None:
        env = replace(env, turbulence=Turbulence(seed=turbulence_seed, sigma=turbulence_sigma))
    return Scenario(name=name, env=env)
