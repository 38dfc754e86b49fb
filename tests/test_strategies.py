"""Strategies: FSA anchor and spring axis, MBA mirror geometry, HWA floor, ramps, stale data."""

from __future__ import annotations

import numpy as np
import pinocchio
import pytest

from balancebot.control.admittance import Admittance
from balancebot.control.dz_edges import inward_normal, mirror_cop
from balancebot.control.setpoints import StiffnessRamp, hold_setpoint, principal_frame
from balancebot.control.strategies import STRATEGIES, make_strategy
from balancebot.core.errors import UsageError
from balancebot.core.interfaces import BalanceState, DzState, Setpoint
from balancebot.core.profiles import RobotProfile

ROBOT = RobotProfile()
DT = 0.002
K_P1 = ROBOT.strategy.k_p1
M_P1 = ROBOT.admittance.mass[0]
RAMP_S = ROBOT.strategy.stiffness_ramp_s
BOX = np.array([[-0.05, -0.1], [0.1, -0.1], [0.1, 0.1], [-0.05, 0.1]])  # CCW, metres
FRONT = (BOX[1], BOX[2])
BACK = (BOX[3], BOX[0])
DIAMOND = np.array([[0.1, 0.0], [0.0, 0.1], [-0.1, 0.0], [0.0, -0.1]])
OBLIQUE = (DIAMOND[0], DIAMOND[1])  # the line x + y = 0.1


def pose(p_W, rotvec_W=(0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = pinocchio.exp3(np.asarray(rotvec_W, dtype=float))
    T[:3, 3] = p_W
    return T


def balance(state: DzState, cop=(0.0, 0.0), edge=None, dz=BOX, fresh=True) -> BalanceState:
    return BalanceState(
        t=0.0,
        cop_W=np.asarray(cop, dtype=float),
        support_W=dz * 1.5,
        dz_W=dz,
        state=state,
        distance_out_m=0.0,
        edge_W=edge,
        fresh=fresh,
    )


def stiffness_W(setpoint: Setpoint) -> np.ndarray:
    """Translational K in W: R_WP diag(k_p[:3]) R_WPᵀ."""
    return setpoint.R_WP @ np.diag(setpoint.k_p[:3]) @ setpoint.R_WP.T


T0 = pose([0.5, 0.0, 1.0], [0.0, 0.2, 0.0])


class Run:
    """Drives a strategy tick by tick on its own clock."""

    def __init__(self, name: str, T_W_handle: np.ndarray = T0):
        self.strategy = make_strategy(name, ROBOT)
        self.t = 0.0
        self.strategy.reset(T_W_handle, self.t)

    def tick(self, state: BalanceState, T_W_handle: np.ndarray) -> Setpoint:
        self.t += DT
        return self.strategy.update(state, T_W_handle, self.t)

    def ticks(self, n: int, state: BalanceState, T_W_handle: np.ndarray) -> list[Setpoint]:
        return [self.tick(state, T_W_handle) for _ in range(n)]


RAMP_TICKS = int(np.ceil(RAMP_S / DT)) + 2


# ---- shared pieces ---------------------------------------------------------------------------


def test_make_strategy_names_and_unknown_name() -> None:
    for name in STRATEGIES:
        assert callable(make_strategy(name, ROBOT).update)
    with pytest.raises(UsageError) as err:
        make_strategy("spring", ROBOT)
    for name in STRATEGIES:
        assert name in str(err.value)


@pytest.mark.parametrize(
    "p1", [[1.0, 0.0, 0.0], [0.3, -0.8, 0.1], [0.0, 0.0, 1.0], [0.1, 0.05, -0.99]]
)
def test_principal_frame_is_a_rotation_with_p1_first(p1: list[float]) -> None:
    R = principal_frame(np.array(p1))
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R[:, 0], np.array(p1) / np.linalg.norm(p1))


def test_horizontal_p1_gives_vertical_p3() -> None:
    np.testing.assert_allclose(principal_frame(np.array([0.6, 0.8, 0.0]))[:, 2], [0, 0, 1])


def test_transparent_is_the_stable_law() -> None:
    setpoint = Run("transparent").tick(balance(DzState.OUTSIDE), T0)
    np.testing.assert_array_equal(setpoint.k_p, 0.0)
    np.testing.assert_array_equal(setpoint.m_p, ROBOT.admittance.mass)
    np.testing.assert_array_equal(setpoint.d_p, ROBOT.admittance.damping)


def test_hold_setpoint_is_stiff_isotropic_and_critically_damped() -> None:
    setpoint = hold_setpoint(T0, ROBOT)
    m_p = np.array(ROBOT.admittance.mass)
    np.testing.assert_array_equal(setpoint.T_W_ref, T0)
    np.testing.assert_allclose(setpoint.k_p[:3], ROBOT.safety.hold_stiffness)
    np.testing.assert_allclose(setpoint.d_p, 2.0 * np.sqrt(setpoint.k_p * m_p))
    np.testing.assert_allclose(setpoint.k_p / m_p, setpoint.k_p[0] / m_p[0])  # one ω_n


def test_ramp_is_continuous_with_bounded_rate_and_reverses_in_place() -> None:
    ramp = StiffnessRamp(0.2)
    ramp.set_rising(True, 0.0)
    times = np.arange(0.0, 0.5, DT)
    levels = []
    for t in times:
        if np.isclose(t, 0.1):
            ramp.set_rising(False, t)
        if np.isclose(t, 0.15):
            ramp.set_rising(True, t)
        levels.append(ramp.level(t))
    assert max(np.abs(np.diff(levels))) <= 1.5 * DT / 0.2 + 1e-12
    assert levels[0] == 0.0
    assert levels[-1] == 1.0


# ---- FSA -------------------------------------------------------------------------------------


def fsa_run(exit_pose: np.ndarray = T0) -> Run:
    run = Run("fsa")
    run.ticks(5, balance(DzState.STABLE), T0)
    run.tick(balance(DzState.BORDER, (0.1, 0.0), FRONT), exit_pose)
    return run


def test_fsa_reference_is_the_pose_at_condition_1() -> None:
    T_star = pose([0.52, 0.01, 1.0], [0.0, 0.25, 0.1])
    run = fsa_run(T_star)
    for i in range(RAMP_TICKS):
        moved = pose([0.52 + 0.001 * i, 0.01, 1.0 - 0.0005 * i], [0.0, 0.3, 0.0])
        setpoint = run.tick(balance(DzState.OUTSIDE, (0.12, 0.0), FRONT), moved)
        np.testing.assert_array_equal(setpoint.T_W_ref, T_star)
    offset = moved[:3, 3] - T_star[:3, 3]
    np.testing.assert_allclose(setpoint.R_WP[:, 0], offset / np.linalg.norm(offset))
    np.testing.assert_allclose(setpoint.k_p, [K_P1, 0, 0, 0, 0, 0])
    assert setpoint.d_p[0] == pytest.approx(2.0 * np.sqrt(K_P1 * M_P1))
    np.testing.assert_array_equal(setpoint.d_p[1:], ROBOT.admittance.damping[1:])
    np.testing.assert_array_equal(setpoint.m_p, ROBOT.admittance.mass)


def test_fsa_spring_acts_only_along_p1() -> None:
    run = fsa_run()
    moved = pose(T0[:3, 3] + [0.04, 0.01, -0.02])
    setpoint = run.ticks(RAMP_TICKS, balance(DzState.OUTSIDE, (0.12, 0.0), FRONT), moved)[-1]
    K_W = stiffness_W(setpoint)
    p1, p2, p3 = setpoint.R_WP.T
    np.testing.assert_allclose(K_W @ (0.03 * p1), K_P1 * 0.03 * p1)
    np.testing.assert_allclose(K_W @ (0.03 * p2 - 0.02 * p3), 0.0, atol=1e-9)


def test_fsa_p1_defaults_to_the_edge_normal_at_the_exit_instant() -> None:
    run = fsa_run()
    setpoint = run.ticks(RAMP_TICKS, balance(DzState.OUTSIDE, (0.11, 0.0), FRONT), T0)[-1]
    np.testing.assert_allclose(setpoint.R_WP[:, 0], [-1.0, 0.0, 0.0])


# ---- MBA -------------------------------------------------------------------------------------


MBA_CASES = {
    # name: (dz, edge, cop, mirrored cop, Δc_p, p1)
    "forward": (BOX, FRONT, (0.13, 0.02), (0.07, 0.02), 0.03, (-1.0, 0.0)),
    "backward": (BOX, BACK, (-0.08, 0.0), (-0.02, 0.0), 0.03, (1.0, 0.0)),
    "oblique": (
        DIAMOND,
        OBLIQUE,
        (0.1, 0.1),
        (0.0, 0.0),
        0.1 / np.sqrt(2),
        (-(0.5**0.5), -(0.5**0.5)),
    ),
}


@pytest.mark.parametrize("case", MBA_CASES)
@pytest.mark.parametrize("reverse_edge", [False, True])
def test_mba_mirror_geometry(case: str, reverse_edge: bool) -> None:
    dz, edge, cop, mirrored, distance, p1 = MBA_CASES[case]
    edge = edge[::-1] if reverse_edge else edge  # the edge's orientation must not matter
    mirror = mirror_cop(np.array(cop), edge[0], inward_normal(edge, dz))
    np.testing.assert_allclose(mirror.cop_mirrored_W, mirrored, atol=1e-12)
    assert mirror.distance_m == pytest.approx(distance)
    np.testing.assert_allclose(mirror.p1_W, [*p1, 0.0], atol=1e-12)


@pytest.mark.parametrize("case", MBA_CASES)
def test_mba_setpoint(case: str) -> None:
    dz, edge, cop, _, distance, p1 = MBA_CASES[case]
    run = Run("mba")
    run.tick(balance(DzState.STABLE, dz=dz), T0)
    run.tick(balance(DzState.BORDER, edge[0], edge, dz), T0)
    hand = pose([0.55, 0.03, 0.97], [0.05, 0.3, -0.1])
    setpoint = run.ticks(RAMP_TICKS, balance(DzState.OUTSIDE, cop, edge, dz), hand)[-1]
    p1_W = np.array([*p1, 0.0])
    np.testing.assert_allclose(setpoint.T_W_ref[:3, 3], hand[:3, 3] + 2.0 * distance * p1_W)
    np.testing.assert_allclose(setpoint.T_W_ref[:3, :3], hand[:3, :3])
    np.testing.assert_allclose(setpoint.R_WP[:, 0], p1_W, atol=1e-12)
    # the paper's spring force at tracking, rendered as a force field: 2·k·Δc_p·p1
    np.testing.assert_allclose(setpoint.k_p, 0.0)
    np.testing.assert_allclose(setpoint.wrench_extra_W, [*(2.0 * K_P1 * distance * p1_W), 0, 0, 0])
    assert setpoint.d_p[0] == pytest.approx(2.0 * np.sqrt(K_P1 * M_P1))


def test_mba_pushes_nothing_without_an_edge() -> None:
    run = Run("mba")
    run.tick(balance(DzState.BORDER, (0.1, 0.03), FRONT), T0)
    run.ticks(RAMP_TICKS, balance(DzState.OUTSIDE, (0.13, 0.03), FRONT), T0)
    setpoint = run.tick(balance(DzState.STABLE, (0.05, 0.0)), T0)  # back inside: no edge
    np.testing.assert_allclose(setpoint.wrench_extra_W, 0.0)


def test_mba_force_fades_as_the_cop_returns() -> None:
    run = Run("mba")
    run.tick(balance(DzState.BORDER, (0.1, 0.0), FRONT), T0)
    run.ticks(RAMP_TICKS, balance(DzState.OUTSIDE, (0.14, 0.0), FRONT), T0)
    forces = []
    for cop_x in np.linspace(0.14, 0.1, 21):
        hand = pose(T0[:3, 3] + [0.3 * (cop_x - 0.1), 0.0, 0.0])  # the handle tracks x_d
        setpoint = run.tick(balance(DzState.OUTSIDE, (cop_x, 0.0), FRONT), hand)
        forces.append(setpoint.wrench_extra_W[:3])
    forces = np.array(forces)
    assert forces[0, 0] == pytest.approx(-2.0 * K_P1 * 0.04)  # 2·k·Δc_p, back into the DZ
    assert np.all(np.diff(np.linalg.norm(forces, axis=1)) < 0.0)
    assert np.linalg.norm(forces[-1]) < 1e-9


# ---- ramps, re-entry, stale data --------------------------------------------------------------


def test_stiffness_never_jumps_and_reference_freezes_during_ramp_out() -> None:
    run = fsa_run()
    hand = lambda i: pose(T0[:3, 3] + [0.0005 * i, 0.0002 * i, -0.0001 * i])  # noqa: E731
    n = round(RAMP_S / DT) + 50  # ticks: the whole ramp and some more
    out = [run.tick(balance(DzState.OUTSIDE, (0.12, 0.0), FRONT), hand(i)) for i in range(n)]
    back = [run.tick(balance(DzState.STABLE), hand(n - i)) for i in range(n)]
    k = np.array([s.k_p[0] for s in out + back])
    d = np.array([s.d_p[0] for s in out + back])
    bound = 1.5 * K_P1 * DT / RAMP_S
    assert np.max(np.abs(np.diff(k))) <= bound + 1e-9
    assert np.max(np.abs(np.diff(d))) <= bound * (2 * np.sqrt(K_P1 * M_P1) - d[0]) / K_P1 + 1e-9
    assert k[0] < bound and k[n - 1] == K_P1 and k[-1] == 0.0
    releasing = [s for s in back if s.k_p[0] > 0.0]
    assert len(releasing) >= RAMP_S / DT - 2
    for s in releasing:
        np.testing.assert_array_equal(s.T_W_ref, releasing[0].T_W_ref)
        np.testing.assert_array_equal(s.R_WP, out[-1].R_WP)
    assert back[-1].d_p[0] == ROBOT.admittance.damping[0]


def test_leaving_again_during_ramp_out_resumes_without_a_jump() -> None:
    T_star = pose([0.52, 0.0, 1.0])
    run = fsa_run(T_star)
    outside = balance(DzState.OUTSIDE, (0.12, 0.0), FRONT)
    moved = pose([0.56, 0.0, 0.99])
    setpoints = run.ticks(150, outside, moved)
    setpoints += run.ticks(30, balance(DzState.STABLE), moved)
    setpoints.append(run.tick(balance(DzState.BORDER, (0.1, 0.0), FRONT), moved))
    setpoints += run.ticks(150, outside, moved)
    k = np.array([s.k_p[0] for s in setpoints])
    assert np.max(np.abs(np.diff(k))) <= 1.5 * K_P1 * DT / RAMP_S + 1e-9
    np.testing.assert_array_equal(setpoints[-1].T_W_ref, T_star)  # the first anchor is kept


def test_no_decision_on_stale_balance() -> None:
    run = Run("fsa")
    run.ticks(5, balance(DzState.STABLE), T0)
    stale = run.ticks(50, balance(DzState.OUTSIDE, (0.12, 0.0), FRONT, fresh=False), T0)
    assert all(s.k_p[0] == 0.0 for s in stale)
    assisting = run.ticks(RAMP_TICKS, balance(DzState.OUTSIDE, (0.12, 0.0), FRONT), T0)
    assert assisting[-1].k_p[0] == K_P1
    stale_back = run.ticks(50, balance(DzState.STABLE, fresh=False), T0)
    assert all(s.k_p[0] == K_P1 for s in stale_back)


def test_mba_keeps_the_last_geometry_on_stale_data() -> None:
    run = Run("mba")
    run.tick(balance(DzState.BORDER, (0.1, 0.0), FRONT), T0)
    run.ticks(RAMP_TICKS, balance(DzState.OUTSIDE, (0.13, 0.0), FRONT), T0)
    stale = run.tick(balance(DzState.OUTSIDE, (0.3, 0.0), FRONT, fresh=False), T0)
    np.testing.assert_allclose(stale.T_W_ref[:3, 3], T0[:3, 3] + [-0.06, 0.0, 0.0])


# ---- HWA -------------------------------------------------------------------------------------


def closed_loop(name: str, wrench_W: np.ndarray, n: int) -> np.ndarray:
    """Handle positions (n, 3) with the handle tracking the admittance exactly."""
    run = Run(name)
    admittance = Admittance(DT)
    admittance.reset(T0)
    T_W_handle = T0
    positions = []
    for _ in range(n):
        setpoint = run.tick(balance(DzState.OUTSIDE, (0.3, 0.0), FRONT), T_W_handle)
        T_W_handle = admittance.step(wrench_W, setpoint).T_W_d
        positions.append(T_W_handle[:3, 3])
    return np.array(positions)


def test_hwa_floor_is_below_the_start_height() -> None:
    setpoint = Run("hwa").tick(balance(DzState.STABLE), pose([0.5, 0.0, 0.8]))
    assert setpoint.floor_z_W == pytest.approx(T0[2, 3] - ROBOT.strategy.hwa.threshold_drop)
    assert setpoint.floor_stiffness == ROBOT.strategy.hwa.wall_stiffness
    assert setpoint.floor_damping == ROBOT.strategy.hwa.wall_damping
    np.testing.assert_array_equal(setpoint.k_p, 0.0)


@pytest.mark.parametrize("force_W", [[30.0, -10.0, 0.0], [0.0, 0.0, 40.0], [20.0, 0.0, 15.0]])
def test_hwa_moves_like_transparent_above_the_floor(force_W: list[float]) -> None:
    wrench_W = np.array([*force_W, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(
        closed_loop("hwa", wrench_W, 1000), closed_loop("transparent", wrench_W, 1000), atol=1e-12
    )


def test_hwa_pushes_up_only_below_the_threshold() -> None:
    wrench_W = np.array([10.0, 0.0, -60.0, 0.0, 0.0, 0.0])
    hwa = closed_loop("hwa", wrench_W, 2000)
    free = closed_loop("transparent", wrench_W, 2000)
    z_floor = T0[2, 3] - ROBOT.strategy.hwa.threshold_drop
    above = free[:, 2] >= z_floor
    np.testing.assert_allclose(hwa[above, 2], free[above, 2], atol=1e-12)
    assert hwa[-1, 2] == pytest.approx(z_floor - 60.0 / ROBOT.strategy.hwa.wall_stiffness, abs=1e-6)
    np.testing.assert_allclose(hwa[:, 0], free[:, 0], atol=1e-12)  # horizontally free


def test_fsa_reexit_through_the_other_edge_during_the_ramp_out_reanchors() -> None:
    """Out forward, back in, out backward within the ramp-out: the spring is anchored at the
    handle of the new exit, not at the forward one (whose spring would now pull outward)."""
    T_star = pose([0.52, 0.0, 1.0])
    run = fsa_run(T_star)
    moved = pose([0.56, 0.0, 0.99])
    run.ticks(150, balance(DzState.OUTSIDE, (0.12, 0.0), FRONT), moved)
    run.ticks(30, balance(DzState.STABLE), moved)
    behind = pose([0.50, 0.0, 1.0])
    run.tick(balance(DzState.BORDER, (-0.05, 0.0), BACK), behind)
    setpoints = run.ticks(150, balance(DzState.OUTSIDE, (-0.07, 0.0), BACK), behind)
    np.testing.assert_array_equal(setpoints[-1].T_W_ref, behind)
    k = np.array([s.k_p[0] for s in setpoints])
    assert np.max(np.abs(np.diff(k))) <= 1.5 * K_P1 * DT / RAMP_S + 1e-9  # the ramp goes on


def test_fsa_never_pulls_the_person_back_outward() -> None:
    """Past x* inward (the person pushed themselves back beyond where balance was lost) the
    spring's force has no outward component; outward of x* it holds against the fall."""
    T_star = pose([0.52, 0.0, 1.0])
    run = fsa_run(T_star)
    n_in = np.array([-1.0, 0.0, 0.0])  # the front edge's inward normal
    for x in np.linspace(0.60, 0.44, 41):  # from 8 cm outward of x* to 8 cm inward of it
        hand = pose([x, 0.01, 0.99])
        setpoint = run.tick(balance(DzState.OUTSIDE, (0.12, 0.0), FRONT), hand)
        force = stiffness_W(setpoint) @ (setpoint.T_W_ref[:3, 3] - hand[:3, 3])
        assert force @ n_in >= -1e-9
        if x > 0.53 and run.t > RAMP_S:
            assert force @ n_in > 0.0
