"""Steady flight and authority: the numbers of docs/spec/scenarios.md §6, checked against the
plant."""

from __future__ import annotations

import math

import numpy as np
import pytest

from airship.physics import state as S
from airship.physics import vehicle as V
from airship.analysis.authority import axis_authority, disturbance_forces, largest_scale
from airship.physics.constants import DEG
from airship.analysis.trim import TrimRequest, flight_state, trim
from sitl.environment import PAPER_DISTURBANCE, Environment
from sitl.plant import Plant


def steady(profile, res):
    """nu_dot of the plant at the trimmed state and actuators (should vanish)."""
    x = flight_state(res.request, res.roll, res.pitch, res.alpha, res.beta)
    x[2] = -20000.0
    plant = Plant(profile, Environment(), x, act0=np.array(res.act))
    return plant, plant.derivatives()[S.NU]


def test_straight_trim_at_20_m_s_balances_drag_and_net_lift():
    prof = V.PAPER
    res = trim(prof, TrimRequest(speed=20.0))
    assert res.feasible and res.balanced
    qbar = 0.5 * prof.rho * 20.0**2
    assert res.t_x == pytest.approx(qbar * abs(prof.cx1), rel=0.05)  # about 3.5 kN
    assert res.t_z == pytest.approx(prof.buoyancy - prof.weight, rel=0.05)  # about 2.7 kN
    assert res.act[0] == res.act[1]  # profile paper: equal thrusts
    _, nu_dot = steady(prof, res)
    np.testing.assert_allclose(nu_dot, 0.0, atol=1e-8)


def test_trimmed_straight_flight_holds_open_loop():
    prof = V.PAPER_DT
    res = trim(prof, TrimRequest(speed=20.0))
    plant, _ = steady(prof, res)
    x0 = plant.x.copy()
    plant.run(np.tile(res.act, (3000, 1)), record_every=3000)  # 30 s
    # Straight and level at 20 m/s north: 600 m flown, height and speed kept.
    assert plant.x[0] - x0[0] == pytest.approx(600.0, rel=1e-3)
    assert abs(plant.x[2] - x0[2]) < 0.05
    np.testing.assert_allclose(plant.x[S.VB], x0[S.VB], atol=1e-3)


def test_gentle_turn_matches_the_spec_check():
    # Spec section 6: a 4000 m turn at 20 m/s needs about -2.5 deg sideslip, 9 deg rudder.
    res = trim(V.PAPER, TrimRequest(speed=20.0, turn_radius=4000.0))
    assert res.feasible
    assert res.beta / DEG == pytest.approx(-2.5, abs=0.3)
    rudder = 0.5 * (res.act[5] + res.act[6]) / DEG
    assert rudder == pytest.approx(9.0, abs=1.0)
    _, nu_dot = steady(V.PAPER, res)
    np.testing.assert_allclose(nu_dot, 0.0, atol=1e-8)


def test_helix_turn_is_infeasible_on_rudders_alone():
    res = trim(V.PAPER, TrimRequest(speed=20.0, turn_radius=955.0))
    assert res.balanced and not res.feasible
    names = {b.name for b in res.beyond}
    assert names == {"rudder_upper", "rudder_lower"}
    assert all(b.value > 25.0 for b in res.beyond)
    assert res.beta / DEG == pytest.approx(-10.0, abs=1.0)


def test_helix_turn_is_feasible_with_differential_reversing_thrust():
    prof = V.PAPER_DT
    res = trim(prof, TrimRequest(speed=20.0, turn_radius=955.0))
    assert res.feasible
    assert min(res.act[0], res.act[1]) < 0.0 < max(res.act[0], res.act[1])  # one reverses
    assert all(abs(a) <= prof.surf_max * (1 + 1e-9) for a in res.act[3:])
    _, nu_dot = steady(prof, res)
    np.testing.assert_allclose(nu_dot, 0.0, atol=1e-8)


def test_helix_turn_is_infeasible_with_physical_thrust():
    res = trim(V.PHYSICAL, TrimRequest(speed=20.0, turn_radius=955.0))
    assert not res.feasible
    assert {b.name for b in res.beyond} & {"thrust_port", "thrust_starboard"}
    assert all(b.unit == "N" for b in res.beyond)


def test_trim_request_refuses_bad_input():
    for bad in (dict(speed=-1.0), dict(speed=float("nan")), dict(speed=20.0, turn_radius=0.0),
                dict(speed=20.0, disturbance=(1.0, 2.0))):
        with pytest.raises(ValueError):
            TrimRequest(**bad)


def test_scenario_one_pitch_is_beyond_authority_for_every_profile():
    for prof in V.PROFILES.values():
        axes = {a.axis: a for a in axis_authority(prof, 20.0, PAPER_DISTURBANCE)}
        assert axes["M"].beyond, prof.name
        # The pitch authority is a few percent of the disturbance at most.
        assert max(axes["M"].positive, axes["M"].negative) < 0.1 * 0.1
    # The disturbance as force, M_a f (docs/spec/scenarios.md §6.8).
    np.testing.assert_allclose(
        disturbance_forces(V.PAPER, PAPER_DISTURBANCE),
        [129e3, -102e3, 39e3, 3.0e6, 25.7e6, 24.5e6], rtol=0.01)


def test_authority_reflects_the_actuators():
    paper = {a.axis: a for a in axis_authority(V.PAPER, 20.0)}
    dt = {a.axis: a for a in axis_authority(V.PAPER_DT, 20.0)}
    # Without differential thrust nothing makes a pure side force or yaw without side force;
    # without reversal, no pure deceleration.
    assert paper["Y"].positive == pytest.approx(0.0, abs=1e-9)
    assert paper["X"].negative == pytest.approx(0.0, abs=1e-9)
    assert paper["X"].positive > 1.0
    assert dt["Y"].positive > 0.01 and dt["X"].negative > 1.0
    # Surfaces lose authority with dynamic pressure.
    slow = {a.axis: a for a in axis_authority(V.PAPER_DT, 10.0)}
    assert slow["L"].positive == pytest.approx(dt["L"].positive / 4.0, rel=1e-3)
    with pytest.raises(ValueError, match="speed"):
        axis_authority(V.PAPER, -1.0)


@pytest.mark.slow
def test_largest_holdable_scale_is_well_below_one():
    s_dt = largest_scale(V.PAPER_DT, PAPER_DISTURBANCE, tol=0.002)
    assert 0.005 < s_dt < 0.05
    s_dt_5 = largest_scale(V.PAPER_DT, PAPER_DISTURBANCE, 5.0 * DEG, tol=0.005)
    assert s_dt < s_dt_5 < 0.2
    # paper and physical cannot fly the helix at all.
    assert largest_scale(V.PAPER, PAPER_DISTURBANCE) == 0.0
    assert largest_scale(V.PHYSICAL, PAPER_DISTURBANCE) == 0.0


def test_helix_turn_radius_constant():
    from airship.analysis.authority import HELIX_RADIUS
    assert HELIX_RADIUS == pytest.approx(20.0 * 300.0 / (2 * math.pi))
