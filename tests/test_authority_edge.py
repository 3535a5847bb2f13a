"""Control at the edge of authority: the bounded and conditioned adaptive estimate, the
observer's compensation inside the command limits, the shortfall, the lumped disturbance as
truth, the propellers' and tilt's dynamics, and the chatter counts (docs/spec/control.md
§11.8, §13.3, §13.5; docs/spec/observers.md §8.5)."""

from __future__ import annotations

import numpy as np
import pytest

from airship.analysis.chatter import Chatter
from airship.physics import dynamics as D
from airship.physics import vehicle as V
from autopilot.control import attitude
from autopilot.control import core as C
from autopilot.control.allocation import problem
from params import table
from sitl.plant import Plant, actuator_step
from sitl.scenarios import get_scenario


def _law(aw: int):
    p = table.validated({"CTRL_AW": aw, "ATT_GAMMA_D": 5.0})
    return attitude.gains(p, "bsmc2"), np.zeros(1, attitude.STATE), p


def _fly_law(g, s, short, ticks=2000, clipped=(0.0, 0.0, 0.0)):
    eta = np.array([0.3, -0.2, 0.4])  # held far from eta_d = 0: z2 stays large
    zero = np.zeros(3)
    for _ in range(ticks):
        attitude.omega_dot(g[0], s[0], 0.01, eta, zero, zero, zero, zero, np.asarray(short),
                           np.asarray(clipped))
    return s[0]["d_hat"].copy()


def test_adaptive_estimate_without_anti_windup_grows_past_the_command_limits():
    g, s, p = _law(0)
    d_hat = _fly_law(g, s, (0.0, 0.0, 0.0))
    limits = np.array([p["ATT_ACC_MAX_R"], p["ATT_ACC_MAX_P"], p["ATT_ACC_MAX_Y"]])
    assert (np.abs(d_hat) > 10 * limits).all()


def test_adaptive_estimate_is_projected_onto_the_command_limits():
    g, s, p = _law(1)
    d_hat = _fly_law(g, s, (0.0, 0.0, 0.0))
    limits = np.array([p["ATT_ACC_MAX_R"], p["ATT_ACC_MAX_P"], p["ATT_ACC_MAX_Y"]])
    np.testing.assert_allclose(np.abs(d_hat), limits)  # at the bound, not beyond


def test_adaptive_estimate_holds_an_axis_that_falls_short_the_same_way():
    g, s, _ = _law(1)
    free = _fly_law(g, s, (0.0, 0.0, 0.0), ticks=1)
    direction = np.sign(free)  # where each axis integrates for this error
    assert (direction != 0).all()
    g, s, _ = _law(1)
    # The roll axis falls short in the direction a step of d_hat would deepen (short * step
    # < 0): held. Pitch falls short the other way: integrates. Yaw delivers: integrates.
    short = (-direction[0] * 1e5, direction[1] * 1e5, 0.0)
    d_hat = _fly_law(g, s, short, ticks=1)
    assert d_hat[0] == 0.0
    assert d_hat[1] == free[1] and d_hat[2] == free[2]
    # The same for a demand the command limits cut (rad/s^2).
    g, s, _ = _law(1)
    d_hat = _fly_law(g, s, (0.0, 0.0, 0.0), ticks=1, clipped=(0.0, 0.0, -direction[2] * 0.1))
    assert d_hat[2] == 0.0 and d_hat[0] == free[0]


def _limits(aw: bool, share: bool = True):
    lim = np.zeros(1, C.LIMITS)[0]
    lim["acc_max"] = [0.3, 0.3, 0.3, 0.005, 0.003, 0.05]
    lim["limit_share"], lim["compensate"], lim["anti_windup"] = share, True, aw
    return lim


@pytest.mark.parametrize("share", [True, False])
def test_compensation_is_limited_with_the_law_and_the_cut_is_known(share):
    M = D.mass_matrix(V.PAPER_DT)
    law = np.array([0.1, 0.0, 0.2, 0.001, 0.002, 0.01])
    free = np.array([0.05, 0.0, -0.1, 0.0005, -0.001, 0.0])
    f_hat = np.array([-1.0, 0.0, 1.0, -0.02, 0.02, 0.0])  # far beyond the limits
    lim = _limits(True, share)
    clipped = np.zeros(6)
    a = np.linalg.solve(M, C.force_demand(lim, law, free, f_hat, M, clipped))
    beyond = a + (0.0 if share else free)  # what the clip bounds
    for i in (0, 2, 3, 4, 5):
        assert abs(beyond[i]) <= lim["acc_max"][i] * (1 + 1e-12)
        want = law[i] - f_hat[i] - (free[i] if share else 0.0)
        assert clipped[i] == pytest.approx(want - np.clip(want, -lim["acc_max"][i],
                                                          lim["acc_max"][i]), abs=1e-15)
    # Without anti-windup the compensation goes on top of the limit (eq. 17 as written).
    clipped0 = np.zeros(6)
    a0 = np.linalg.solve(M, C.force_demand(_limits(False, share), law, free, f_hat, M,
                                           clipped0))
    assert abs(a0[0] + (free[0] if not share else 0.0)) > 0.9


def test_the_tick_logs_what_the_allocation_could_not_give():
    sc = get_scenario("I", disturbance_scale=0.0127)
    plant = Plant(V.PAPER_DT, sc.env, sc.x0)
    core = C.AutopilotCore(V.PAPER_DT, table.load_set("do-bsmc2"), sc.reference)
    from gcs_tools.sim import measure

    shorts = []
    for _ in range(300):  # the first 3 s of the approach, far off the path
        m = measure(plant)
        cmd = core.step(m)
        log = core.last
        short = log.short
        nz = short != 0.0
        np.testing.assert_allclose(short[nz], (log.demand - log.achieved)[nz])
        shorts.append(nz.any())
        plant.step(cmd)
    assert any(shorts)


def test_lumped_disturbance_is_the_injected_one_in_still_air():
    sc = get_scenario("I", disturbance_scale=0.0127)
    plant = Plant(V.PAPER_DT, sc.env, sc.x0)
    plant.step(np.array([1e5, 1e5, 0.1, 0.05, 0.05, -0.05, 0.02]))
    np.testing.assert_allclose(plant.lumped(np.zeros(3)), sc.env.scaled_disturbance,
                               rtol=1e-9, atol=1e-12)


def test_lumped_disturbance_holds_the_uncertainty_and_the_wind_estimate_error():
    sc = get_scenario("II", disturbance_scale=0.0127)
    plant = Plant(V.PAPER_DT, sc.env, sc.x0)
    plant.step(np.zeros(D.N_ACT))
    from sitl.truth import uncertainty_force

    expected = sc.env.scaled_disturbance + plant.Minv @ uncertainty_force(plant)
    np.testing.assert_allclose(plant.lumped(plant.wind()), expected, rtol=1e-9, atol=1e-12)
    # A wrong wind estimate is part of what the observer must estimate.
    assert np.abs(plant.lumped(np.array([0.0, 3.0, 0.0])) - expected).max() > 1e-4


def test_chatter_counts_reversals_beyond_the_band_and_limit_to_limit_swings():
    c = Chatter(thrust_max=1e5, surf_max=0.4)
    cmd = np.zeros(D.N_ACT)
    seq = [(1e4, 0.0), (-1e4, 0.39), (500.0, -0.39), (-500.0, -0.39), (2e3, 0.2), (-2e3, 0.37)]
    for k, (thrust, surface) in enumerate(seq):
        cmd[D.A_TP], cmd[D.A_EL] = thrust, surface
        c.see(float(k), cmd)
    # Thrust: + then - (a reversal), +-500 N inside the 1 kN band (no sign), + (reversal),
    # - (reversal). Elevator: +limit, -limit (a swing), 0.2 (no side), +limit (a swing).
    assert c.reversals == [1.0, 4.0, 5.0]
    assert c.swings == [2.0, 5.0]
    assert c.per_minute(0.0, 6.0) == (30.0, 20.0)


def test_propellers_and_tilt_follow_their_lag_and_rate_limit():
    prof = V.PAPER_DT.replace(thrust_tau=1.0, thrust_rate=2e5, tilt_tau=0.5,
                              tilt_rate=np.radians(10.0))
    P = V.pack(prof)
    act = np.zeros(D.N_ACT)
    cmd = np.zeros(D.N_ACT)
    cmd[D.A_TP], cmd[D.A_TS], cmd[D.A_MU] = 1e6, -1e3, 1.0
    out = actuator_step(act, cmd, 0.01, P)
    assert out[D.A_TP] == pytest.approx(2e3)                       # the rate limit binds
    assert out[D.A_TS] == pytest.approx(-1e3 * (1 - np.exp(-0.01)))  # the lag binds
    assert out[D.A_MU] == pytest.approx(np.radians(10.0) * 0.01)
    # Without them the command is taken at once, as before.
    ideal = actuator_step(act, cmd, 0.01, V.pack(V.PAPER_DT))
    assert ideal[D.A_TP] == 1e6 and ideal[D.A_TS] == -1e3


def test_allocation_bounds_keep_the_thrust_and_tilt_rates():
    prof = V.PAPER_DT.replace(thrust_rate=2e5, tilt_rate=np.radians(10.0))
    P = V.pack(prof)
    act = np.zeros(D.N_ACT)
    act[D.A_TP] = 5e4
    lo, hi = np.empty(D.N_ACT), np.empty(D.N_ACT)
    problem.bounds(act, 0.01, P, 0.005, np.radians(45.0), lo, hi)
    assert (lo[D.A_TP], hi[D.A_TP]) == pytest.approx((5e4 - 2e3, 5e4 + 2e3))
    assert (lo[D.A_MU], hi[D.A_MU]) == pytest.approx((-np.radians(0.1), np.radians(0.1)))
    problem.bounds(act, 0.01, V.pack(V.PAPER_DT), 0.005, np.radians(45.0), lo, hi)
    assert (lo[D.A_TP], hi[D.A_TP]) == (V.PAPER_DT.thrust_min, V.PAPER_DT.thrust_max)


def test_joining_starts_at_the_airship_and_ends_on_the_path_within_its_budget():
    from airship.mission.trajectory import Helix, JoiningPath

    helix = Helix()
    j = JoiningPath(helix, 5.0, (0.0, 0.0, -20000.0), accel=0.05, speed=2.0)
    np.testing.assert_allclose(j.sample(5.0)[0], (0.0, 0.0, -20000.0))
    ts = np.arange(5.0, 5.0 + j.duration + 1.0, 0.05)
    off = np.array([j.sample(t) - helix.sample(t) for t in ts])   # (n, 3, 3)
    assert np.abs(off[:, 2]).max() <= 0.05 and np.abs(off[:, 1]).max() <= 2.0
    # The offset's velocity and acceleration are the derivatives of its position.
    np.testing.assert_allclose(np.gradient(off[:, 0], ts, axis=0)[2:-2], off[2:-2, 1],
                               atol=1e-3)
    assert (off[ts >= 5.0 + j.duration] == 0.0).all()
    # The shortest tenth of a second within the budget: a tenth less breaks it.
    d = np.abs(j.dp).max()
    shorter = j.duration - 0.1
    assert 10.0 / np.sqrt(3.0) * d / shorter ** 2 > 0.05 or 15.0 / 8.0 * d / shorter > 2.0


def test_the_core_flies_a_joining_only_when_asked_and_logs_the_path():
    sc = get_scenario("nominal")
    from gcs_tools.sim import measure

    for join in (0, 1):
        plant = Plant(V.PAPER_DT, sc.env, sc.x0)
        core = C.AutopilotCore(V.PAPER_DT, table.validated({"GUID_JOIN": join}), sc.reference)
        core.step(measure(plant))
        log = core.last
        np.testing.assert_allclose(log.p_path, sc.reference.sample(0.0)[0])
        if join:
            np.testing.assert_allclose(log.p_r, plant.x[:3])  # the reference starts here
        else:
            assert core.flown is sc.reference and (log.p_r == log.p_path).all()
        core.reference = sc.reference   # a new reference: a new joining at the next tick
        assert core.flown is None


def test_floating_bank_is_where_the_pendulum_carries_the_roll_moment():
    from autopilot.control import guidance

    p = table.validated({"GUID_BANK_FREE": 1, "GUID_BANK_TAU": 0.0, "GUID_BANK_MAX": 15.0})
    g, s = guidance.gains(p), np.zeros(1, guidance.STATE)
    w_zg, theta = 53000 * 9.81 * 20.0, 0.05
    moment = w_zg * np.cos(theta) * np.sin(np.radians(5.0))
    assert guidance.bank_for_moment(g[0], s[0], 0.01, moment, theta, w_zg) == pytest.approx(
        np.radians(5.0), rel=1e-12)
    assert guidance.bank_for_moment(g[0], s[0], 0.01, -20 * moment, theta, w_zg) == pytest.approx(
        -np.radians(15.0))                             # bounded by GUID_BANK_MAX
    g["bank_tau"] = 10.0
    s[0]["bank"] = 0.0
    got = guidance.bank_for_moment(g[0], s[0], 1.0, moment, theta, w_zg)
    assert got == pytest.approx(np.radians(5.0) * (1.0 - np.exp(-0.1)), rel=1e-12)


def test_floating_bank_holds_scenario_one_where_the_level_bank_cannot():
    """Scenario I at s = 0.03 (the trim with the bank free holds it at about 9 deg of bank):
    BSMC2 with the roll put last and the bank floating ends within 2 m of the helix; with the
    default weights and the bank held level it is more than 100 m off (guidance §7.11,
    allocation §9.4)."""
    from gcs_tools.sim import fly
    from gcs_tools.studies.metrics import metrics

    sc = get_scenario("I", disturbance_scale=0.03)
    level = metrics(fly("bsmc2", sc, V.PAPER_DT, params={"CTRL_AW": 1}))
    floating = metrics(fly("bsmc2", sc, V.PAPER_DT, params={
        "CTRL_AW": 1, "ALLOC_W_L": 1e7, "GUID_BANK_FREE": 1}))
    assert floating["lost_control_at_s"] is None and floating["steady_rms_error_m"] < 2.0
    assert level["steady_rms_error_m"] > 100.0


def test_on_lagged_actuators_the_observer_takes_the_positions_the_plant_applies():
    """Profile paper-dt-act: the observer's G U is of the positions the commands move the
    actuators to (the plant's model run on the commands), not of the commands. Taken of the
    commands, its error against the lumped truth was 4 times the truth's RMS on surge, and
    the lag's force error made the propellers reverse 25 times a minute in Scenario III."""
    from airship.physics import actuators
    from gcs_tools.sim import fly
    from gcs_tools.studies.metrics import metrics

    prof = V.get_profile("paper-dt-act")
    assert actuators.has_dynamics(V.pack(prof))
    assert not actuators.has_dynamics(V.pack(V.PAPER_DT))
    f = fly("do-bsmc2", get_scenario("I", disturbance_scale=0.0127), prof, duration=300.0,
            params={"CTRL_AW": 1, "GUID_JOIN": 1, "GUID_JOIN_ACC": 0.1})
    m = metrics(f)
    err, truth = np.array(m["observer_lumped_rms"]), np.array(m["lumped_rms"])
    actuated = [0, 2, 3, 4, 5]  # u, w, p, q, r: the axes the actuators act on
    assert (err[actuated] < 0.1 * truth[actuated]).all(), (err, truth)
