"""The autopilot core flying the plant in process (paper section 4)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from airship.physics import dynamics as D
from airship.physics import vehicle as V
from autopilot.control.allocation import problem, solve_wls
from autopilot.control.core import AutopilotCore
from gcs_tools.sim import fly, measure
from gcs_tools.studies.metrics import metrics
from params import table
from sitl.plant import Plant
from sitl.scenarios import get_scenario


@pytest.fixture(scope="module")
def nominal_do_bsmc2():
    return fly("do-bsmc2", get_scenario("nominal"), V.PAPER_DT, duration=200.0)


def test_do_bsmc2_holds_the_helix_in_the_nominal_scenario(nominal_do_bsmc2):
    f = nominal_do_bsmc2
    a = f.arrays()
    err = np.linalg.norm(a["p"] - a["p_r"], axis=1)
    assert f.lost_control_at is None
    assert err[0] > 60.0  # the paper's initial offset
    assert err[a["t"] >= 120.0].max() < 2.0
    assert err[-1] < 0.5
    m = metrics(f)
    assert m["settling_time_2m_s"] is not None and m["settling_time_2m_s"] < 120.0
    # The trajectory really is the helix: 20 m/s around, climbing 1 m/s.
    speed = np.linalg.norm(a["p"][-1] - a["p"][-11]) / (a["t"][-1] - a["t"][-11])
    assert speed == pytest.approx(math.hypot(20.0, 1.0), rel=0.01)


@pytest.mark.parametrize("controller", ["bs", "smc", "bsmc1", "bsmc2", "do-bs", "do-smc"])
def test_the_other_controllers_hold_the_nominal_helix(controller):
    # DO-BSMC1 is left out: with the paper's gains it takes 439 s to settle (docs/results.md).
    f = fly(controller, get_scenario("nominal"), V.PAPER_DT, duration=200.0)
    a = f.arrays()
    err = np.linalg.norm(a["p"] - a["p_r"], axis=1)
    assert f.lost_control_at is None
    assert err[a["t"] >= 120.0].max() < 2.0


@pytest.mark.parametrize("limit, factor", [(1, 1.0), (0, 0.5)])
def test_the_observer_beats_its_twin_in_scenario_one(limit, factor):
    # Bounding the law's output (CTRL_LIMIT 0) leaves the compensation its full authority: the
    # observer then more than halves the error; bounding the share (1) it still lowers it.
    sc = get_scenario("I", disturbance_scale=0.0127)
    rms = {c: metrics(fly(c, sc, V.PAPER_DT, duration=240.0, params={"CTRL_LIMIT": limit}))[
        "rms_error_after_60s_m"] for c in ("bsmc2", "do-bsmc2")}
    assert rms["do-bsmc2"] < factor * rms["bsmc2"]


@pytest.mark.parametrize("scenario", ["II", "III"])
def test_every_controller_without_the_observer_survives_the_uncertainty(scenario):
    # With the law's share bounded (the default) the hull is never fought against its
    # pendulum, and the eq. (67) uncertainty no longer costs the non-DO laws control.
    sc = get_scenario(scenario, disturbance_scale=0.0127)
    f = fly("bsmc2", sc, V.PAPER_DT, duration=300.0)
    assert f.lost_control_at is None
    err = np.linalg.norm(f.arrays()["p"] - f.arrays()["p_r"], axis=1)
    assert err[-1] < 2.0


def test_observer_sees_no_disturbance_where_there_is_none(nominal_do_bsmc2):
    a = nominal_do_bsmc2.arrays()
    late = a["t"] >= 120.0
    assert np.abs(a["f_hat"][late]).max() < 1e-3


def test_scenario_one_at_a_holdable_scale():
    sc = get_scenario("I", disturbance_scale=0.01)
    f = fly("do-bsmc2", sc, V.PAPER_DT, duration=240.0)
    a = f.arrays()
    err = np.linalg.norm(a["p"] - a["p_r"], axis=1)
    assert f.lost_control_at is None
    assert err[a["t"] >= 200.0].max() < 1.0
    # The observer finds the injected disturbance (fast axes).
    late = a["t"] >= 200.0
    f_true = 0.01 * np.array([0.4, -0.5, 0.4, 0.05, 0.1, 0.1])
    np.testing.assert_allclose(a["f_hat"][late][-1][[0, 2, 3]], f_true[[0, 2, 3]], atol=5e-4)


def test_loss_of_control_is_detected_and_the_run_ends_cleanly():
    sc = get_scenario("I", disturbance_scale=1.0)
    f = fly("do-bsmc2", sc, V.PAPER_DT, duration=300.0)
    m = metrics(f)
    assert f.lost_control_at is not None and f.lost_reason
    assert all(math.isfinite(v) for v in (m["final_error_m"], m["saturated_fraction"]))
    assert m["saturated_fraction"] > 0.5


def _core_in_flight(scenario: str, scale: float, ticks: int, profile=V.PAPER_DT):
    """A DO-BSMC2 core and its plant after ``ticks`` ticks of ``scenario``."""
    sc = get_scenario(scenario, disturbance_scale=scale)
    plant = Plant(profile, sc.env, sc.x0)
    core = AutopilotCore(profile, table.load_set("do-bsmc2"), sc.reference)
    for _ in range(ticks):
        plant.step(core.step(measure(plant)))
    return core, plant


def test_a_gain_change_takes_effect_at_the_next_tick_and_keeps_the_estimates():
    core, plant = _core_in_flight("I", 0.01, 500)
    before = core.estimates
    assert np.abs(before.f_hat).max() > 0.0 and np.abs(before.d_hat).max() > 0.0
    values = dict(core.params, VEL_K3=1.0, VEL_ACC_MAX=0.2)
    core.set_params(values)
    assert core.params["VEL_K3"] == 1.0
    after = core.estimates
    np.testing.assert_array_equal(after.f_hat, before.f_hat)
    np.testing.assert_array_equal(after.d_hat, before.d_hat)
    with pytest.raises(ValueError, match="VEL_K3"):
        core.set_params(dict(values, VEL_K3=-1.0))
    assert core.params["VEL_K3"] == 1.0  # a refused set changes nothing
    # The next tick flies the new gain: the same tick with the old one asks for another force.
    twin, _ = _core_in_flight("I", 0.01, 500)
    m = measure(plant)
    core.step(m)
    twin.step(m)
    assert not np.array_equal(core.last.demand, twin.last.demand)


@pytest.mark.parametrize("profile", [V.PAPER, V.PAPER_DT], ids=lambda p: p.name)
def test_each_tick_logs_its_allocation_problem_and_result(profile):
    core, plant = _core_in_flight("III", 0.0127, 300, profile)
    m = measure(plant)
    prev = core.act
    cmd = core.step(m)
    log = core.last
    # The allocation problem is the one linearised about the previous command (rows X, Z,
    # L, M, N; one thrust column when the thrusts are equal).
    qbar = 0.5 * profile.rho * m.airspeed**2
    jac = D.control_jacobian(prev, qbar, profile)[list(problem.ROWS)]
    if not profile.diff_thrust:
        jac = np.column_stack([jac[:, 0] + jac[:, 1], jac[:, 2:]])
    np.testing.assert_array_equal(log.B, jac)
    # The result is the command, inside its bounds, and the WLS optimum of the problem.
    if profile.diff_thrust:
        np.testing.assert_array_equal(log.u, cmd)
    else:
        assert cmd[0] == cmd[1]
        np.testing.assert_array_equal(log.u, cmd[[0, 2, 3, 4, 5, 6]])
    assert np.all(log.lo <= log.u) and np.all(log.u <= log.hi)
    w_u, w_v = core.allocation_weights
    cold = solve_wls(log.B, log.v, log.lo, log.hi, log.u_p, w_u, w_v,
                     gamma=core.params["ALLOC_GAMMA"], max_iter=core.params["ALLOC_ITER"])
    np.testing.assert_allclose(cold.u, log.u, rtol=1e-9, atol=1e-9 * np.abs(log.hi).max())
    # The log: the force the command gives, the estimate, no side force asked for.
    np.testing.assert_array_equal(log.achieved, D.f_control(cmd, qbar, V.pack(profile)))
    minv = np.linalg.inv(D.mass_matrix(profile))
    np.testing.assert_allclose(log.g_u, minv @ log.achieved, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(log.f_hat, core.estimates.f_hat)
    assert abs(log.demand[1]) <= 1e-9 * np.abs(log.demand).max()
    c = cmd.tolist()
    tilt = min(profile.tilt_max, math.radians(core.params["ALLOC_TILT_MAX"]))
    assert log.saturated == (max(c[0], c[1]) >= profile.thrust_max
                             or min(c[0], c[1]) <= profile.thrust_min or abs(c[2]) >= tilt
                             or max(map(abs, c[3:])) >= profile.surf_max)
    # A tick's log is its own: the next tick leaves it alone.
    kept = log.cmd.copy(), log.f_hat.copy()
    core.step(measure(plant))
    np.testing.assert_array_equal(log.cmd, kept[0])
    np.testing.assert_array_equal(log.f_hat, kept[1])


def test_a_law_or_weight_change_mid_flight_starts_the_law_or_the_warm_start_afresh():
    core, plant = _core_in_flight("III", 0.0127, 200)
    assert core.law == "bsmc2" and np.abs(core.estimates.d_hat).max() > 0.0
    core.set_params(dict(core.params, CTRL_LIMIT=0, ALLOC_MU_STEP=0.01))
    assert core.law == "bsmc2" and np.abs(core.estimates.d_hat).max() > 0.0
    core.set_params(dict(core.params, CTRL_LAW=1, ALLOC_W_X=2e5))
    assert core.law == "smc"
    np.testing.assert_array_equal(core.estimates.d_hat, np.zeros(3))
    # The weights changed: the next solve is a cold one with the new weights.
    cmd = core.step(measure(plant))
    log = core.last
    w_u, w_v = core.allocation_weights
    assert w_v[0] == 1.0 / 2e5
    cold = solve_wls(log.B, log.v, log.lo, log.hi, log.u_p, w_u, w_v,
                     gamma=core.params["ALLOC_GAMMA"], max_iter=core.params["ALLOC_ITER"])
    np.testing.assert_array_equal(cold.u, log.u)
    assert cold.iterations == log.iterations
    for _ in range(200):
        plant.step(cmd)
        cmd = core.step(measure(plant))
        assert np.all(np.isfinite(cmd))
