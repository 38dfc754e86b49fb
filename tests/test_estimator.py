"""Feet frame, support polygon and the balance estimator on constructed samples."""

from __future__ import annotations

import math

import numpy as np
import pytest

from balancebot.balance.estimator import EDGE_SWITCH_M, BalanceEstimator
from balancebot.control.dz_edges import inward_normal
from balancebot.core.errors import UsageError
from balancebot.core.feet import T_W_F, nominal_support_F, support_polygon_W
from balancebot.core.geometry import ConvexPolygon, is_convex_ccw, signed_distance
from balancebot.core.interfaces import DzState, HumanSample
from balancebot.core.profiles import BalanceSection, DzSection, SubjectProfile

# A non-axis-aligned convex hexagon in the feet frame [m], ccw; edge i runs DZ_F[i] → DZ_F[i+1].
DZ_F = [(-0.04, -0.06), (0.03, -0.09), (0.09, -0.02), (0.07, 0.07), (-0.02, 0.08), (-0.05, 0.01)]
CENTRE_F = (0.02, 0.0)
STALE_S = 0.1
DT = 0.002


def subject(dz: list | None = DZ_F) -> SubjectProfile:
    return SubjectProfile(
        id="test",
        mass=70.0,
        height=1.75,
        sex="m",
        foot_length=0.26,
        foot_width=0.10,
        stance_width=0.20,
        dz=None if dz is None else DzSection(polygon=dz),
    )


def foot(x: float, y: float, yaw: float, z: float = 0.08) -> np.ndarray:
    """MVN foot segment pose in W: ankle at (x, y, z), x axis heading yaw."""
    T = np.eye(4)
    c, s = math.cos(yaw), math.sin(yaw)
    T[:3, :3] = ((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0))
    T[:3, 3] = (x, y, z)
    return T


class Feet:
    """Both feet placed by a horizontal pose (x, y, yaw) of the feet frame F in W."""

    def __init__(self, x: float = 0.0, y: float = 0.0, yaw: float = 0.0):
        self.x, self.y, self.yaw = x, y, yaw
        c, s = math.cos(yaw), math.sin(yaw)
        self.R = np.array(((c, -s), (s, c)))
        self.left = foot(*self.to_W((0.0, 0.1)), yaw)
        self.right = foot(*self.to_W((0.0, -0.1)), yaw)

    def to_W(self, p_F: tuple[float, float]) -> np.ndarray:
        return np.array((self.x, self.y)) + self.R @ np.asarray(p_F)

    def sample(self, t: float, com_F: tuple[float, float], z: float = 0.95, **kw) -> HumanSample:
        com = np.array((*self.to_W(com_F), z))
        return HumanSample(t, round(t / DT), com, self.left, self.right, **kw)


def estimator(use_xcom: bool = False, tolerance: float = 0.0) -> BalanceEstimator:
    balance = BalanceSection(use_xcom=use_xcom, border_tolerance=tolerance)
    return BalanceEstimator(subject(), balance, STALE_S)


def ray_exit_edge(direction: tuple[float, float]) -> int:
    """Independent oracle: the DZ edge segment hit by the ray from CENTRE_F along direction."""
    o, d = np.array(CENTRE_F), np.array(direction)
    for i in range(len(DZ_F)):
        a, b = np.array(DZ_F[i]), np.array(DZ_F[(i + 1) % len(DZ_F)])
        # o + s d = a + u (b − a), s > 0, 0 ≤ u ≤ 1
        s, u = np.linalg.solve(np.column_stack((d, a - b)), a - o)
        if s > 0 and 0.0 <= u <= 1.0:
            return i
    raise AssertionError("the ray hits no edge")


def walk(est, feet: Feet, path_F: list[tuple[float, float]], t0: float = 0.0) -> list:
    return [est.update(feet.sample(t0 + k * DT, p), t0 + k * DT) for k, p in enumerate(path_F)]


def line(p0, p1, n: int) -> list[tuple[float, float]]:
    return [tuple(np.asarray(p0) + s * (np.subtract(p1, p0))) for s in np.linspace(0, 1, n)]


# --- feet frame and support polygon -------------------------------------------------------


def test_feet_frame_midway_between_ankles_mean_heading() -> None:
    left, right = foot(1.0, 2.2, 0.3, z=0.09), foot(1.2, 2.0, 0.1, z=0.07)
    T = T_W_F(left, right)
    np.testing.assert_allclose(T[:3, 3], [1.1, 2.1, 0.0])
    np.testing.assert_allclose(T[:3, 0], [math.cos(0.2), math.sin(0.2), 0.0], atol=1e-12)
    np.testing.assert_allclose(T[:3, 2], [0, 0, 1])
    np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-12)


def test_support_polygon_spans_both_feet() -> None:
    sub = subject()
    sp = support_polygon_W(foot(0, 0.1, 0.0), foot(0, -0.1, 0.0), sub)
    assert is_convex_ccw(sp)
    heel, toe = -0.23 * 0.26, 0.77 * 0.26
    np.testing.assert_allclose(sp[:, 0].min(), heel)
    np.testing.assert_allclose(sp[:, 0].max(), toe)
    np.testing.assert_allclose(sp[:, 1].max(), 0.15)
    np.testing.assert_allclose(sp, nominal_support_F(sub))
    splayed = support_polygon_W(foot(0, 0.1, 0.3), foot(0, -0.1, -0.3), sub)
    assert len(splayed) > 4 and is_convex_ccw(splayed)  # toes out: a hexagon-like hull
    assert all(signed_distance(splayed, p) <= 1e-12 for p in [(0.19, 0.15), (-0.05, -0.12)])


# --- estimator ----------------------------------------------------------------------------


def test_subject_without_dz_asks_for_calibration() -> None:
    with pytest.raises(UsageError, match="balancebot calibrate"):
        BalanceEstimator(subject(dz=None), BalanceSection(), STALE_S)


def test_before_the_first_sample_not_fresh_but_well_formed() -> None:
    state = estimator().update(None, 0.0)
    assert state.fresh is False and state.state == DzState.STABLE and state.edge_W is None
    assert state.cop_W.shape == (2,) and state.dz_W.shape == (6, 2)
    assert is_convex_ccw(state.support_W) and state.distance_out_m < 0


def test_stable_border_once_outside_stable() -> None:
    est, feet = estimator(), Feet()
    out = (0.15, 0.0)
    states = walk(est, feet, line(CENTRE_F, out, 60) + line(out, CENTRE_F, 60)[1:])
    codes = [s.state for s in states]
    assert codes.count(DzState.BORDER) == 1
    first, back = codes.index(DzState.BORDER), codes.index(DzState.STABLE, 60)
    assert set(codes[:first]) == {DzState.STABLE}
    assert set(codes[first + 1 : back]) == {DzState.OUTSIDE}
    assert set(codes[back:]) == {DzState.STABLE}
    for s in states:
        assert s.fresh
        assert s.distance_out_m == pytest.approx(signed_distance(s.dz_W, s.cop_W), abs=1e-12)
        assert (s.state == DzState.STABLE) == (s.distance_out_m < 0)
        assert (s.edge_W is None) == (s.state == DzState.STABLE)
    edges = {tuple(np.concatenate(s.edge_W)) for s in states[first:back]}
    assert len(edges) == 1  # fixed from {1} until re-entry


# forward, backward, diagonal and sideways exits, at least one through each of the six edges
EXITS = [(1, 0), (-1, 0), (1, 1), (-1, -0.7), (0.3, -1), (1, -0.4), (-0.2, -1), (0.3, 1), (-1, 1)]


@pytest.mark.parametrize("direction", EXITS)
@pytest.mark.parametrize("feet", [Feet(), Feet(0.4, -0.3, 0.7)], ids=["home", "moved"])
def test_crossed_edge_forward_backward_diagonal(direction, feet: Feet) -> None:
    est = estimator()
    d = np.array(direction) / np.hypot(*direction)
    far = tuple(np.array(CENTRE_F) + 0.2 * d)
    states = walk(est, feet, line(CENTRE_F, far, 80))
    i = ray_exit_edge(direction)
    expected = (feet.to_W(DZ_F[i]), feet.to_W(DZ_F[(i + 1) % len(DZ_F)]))
    border = next(s for s in states if s.state == DzState.BORDER)
    np.testing.assert_allclose(np.concatenate(border.edge_W), np.concatenate(expected), atol=1e-9)
    # the CoP then swings sideways outside, nearer to other edges: the edge is re-anchored so
    # that the CoP is always outside its line, and it is the most violated one (hysteresis)
    late = walk(est, feet, line(far, (0.02 + 0.3 * d[1], -0.3 * d[0]), 20), t0=1.0)
    assert all(s.state == DzState.OUTSIDE for s in late)
    for s in late:
        a = s.edge_W[0]
        outside = -float(np.dot(s.cop_W - a, inward_normal(s.edge_W, s.dz_W)))
        worst = -min(ConvexPolygon(s.dz_W).line_distances(tuple(s.cop_W)))
        assert outside > 0.0
        assert outside >= worst - EDGE_SWITCH_M - 1e-9


def test_dz_moves_with_the_feet() -> None:
    est = estimator()
    home = est.update(Feet().sample(0.0, CENTRE_F), 0.0)
    np.testing.assert_allclose(home.dz_W, DZ_F, atol=1e-12)
    moved_feet = Feet(0.5, 0.2, math.radians(35))
    moved = est.update(moved_feet.sample(DT, CENTRE_F), DT)
    np.testing.assert_allclose(moved.dz_W, [moved_feet.to_W(p) for p in DZ_F], atol=1e-12)
    np.testing.assert_allclose(
        moved.support_W, support_polygon_W(moved_feet.left, moved_feet.right, subject())
    )
    assert moved.state == DzState.STABLE
    assert moved.distance_out_m == pytest.approx(home.distance_out_m, abs=1e-12)
    # the CoM left where it was in W while the feet moved: now outside the moved DZ
    left_behind = HumanSample(
        2 * DT, 2, np.array((*CENTRE_F, 0.95)), moved_feet.left, moved_feet.right
    )
    assert est.update(left_behind, 2 * DT).state == DzState.BORDER


def test_crossed_edge_follows_the_feet_while_outside() -> None:
    est, feet = estimator(), Feet()
    walk(est, feet, [CENTRE_F])
    border = est.update(feet.sample(DT, (0.15, 0.0)), DT)
    assert border.state == DzState.BORDER
    moved_feet = Feet(0.1, 0.05, 0.3)
    outside = est.update(moved_feet.sample(2 * DT, (0.16, 0.0)), 2 * DT)
    assert outside.state == DzState.OUTSIDE
    a_F, b_F = border.edge_W  # the home feet frame is W
    np.testing.assert_allclose(outside.edge_W[0], moved_feet.to_W(a_F), atol=1e-12)
    np.testing.assert_allclose(outside.edge_W[1], moved_feet.to_W(b_F), atol=1e-12)


def test_none_ticks_carry_the_cop_and_border_stays_one_tick() -> None:
    est, feet = estimator(), Feet()
    walk(est, feet, [CENTRE_F])
    border = est.update(feet.sample(DT, (0.15, 0.0)), DT)
    assert border.state == DzState.BORDER
    after = [est.update(None, 2 * DT + k * DT) for k in range(10)]
    assert all(s.state == DzState.OUTSIDE and s.fresh for s in after)
    np.testing.assert_array_equal(after[-1].cop_W, border.cop_W)


def test_stale_mocap_keeps_last_values() -> None:
    est, feet = estimator(), Feet()
    walk(est, feet, [CENTRE_F])
    border = est.update(feet.sample(0.01, (0.15, 0.0)), 0.01)
    assert border.state == DzState.BORDER
    assert est.update(None, 0.01 + STALE_S).fresh  # exactly at the limit: still fresh
    stale = [est.update(None, 0.01 + STALE_S + 0.001 * (k + 1)) for k in range(5)]
    for s in stale:
        assert s.fresh is False and s.state == DzState.OUTSIDE
        np.testing.assert_array_equal(s.cop_W, border.cop_W)
        np.testing.assert_array_equal(np.concatenate(s.edge_W), np.concatenate(border.edge_W))
        assert s.distance_out_m == border.distance_out_m
    # a new sample (back inside) makes it fresh again and resumes decisions
    back = est.update(feet.sample(0.5, CENTRE_F), 0.5)
    assert back.fresh and back.state == DzState.STABLE and back.edge_W is None


def test_border_tolerance_is_hysteresis_on_re_entry() -> None:
    est, feet = estimator(tolerance=0.01), Feet()
    # forward along +x from the centre: the DZ border there is edge 1 region at x ≈ 0.08
    x_border = next(x for x in np.arange(0.02, 0.2, 1e-5) if signed_distance(DZ_F, (x, 0.0)) >= 0.0)
    codes = [
        s.state
        for s in walk(
            est,
            feet,
            [CENTRE_F, (x_border + 0.002, 0.0), (x_border - 0.005, 0.0), (x_border - 0.02, 0.0)],
        )
    ]
    assert codes == [DzState.STABLE, DzState.BORDER, DzState.OUTSIDE, DzState.STABLE]


@pytest.mark.parametrize("given_velocity", [True, False], ids=["com_vel_W", "finite-diff"])
def test_xcom_exits_earlier_than_the_com_projection(given_velocity: bool) -> None:
    v = 0.15  # m/s forward
    feet = Feet(0.3, 0.1, 0.4)
    v_W = np.array((*feet.R @ (v, 0.0), 0.0))

    def border_time(use_xcom: bool) -> float:
        est = estimator(use_xcom=use_xcom)
        for k in range(400):
            t = k * DT
            kw = {"com_vel_W": v_W} if given_velocity else {}
            s = est.update(feet.sample(t, (CENTRE_F[0] + v * t, 0.0), **kw), t)
            if s.state == DzState.BORDER:
                return t
        raise AssertionError("never left the DZ")

    t_com, t_xcom = border_time(False), border_time(True)
    lead = v / math.sqrt(9.81 / 0.95)  # XCoM leads the CoM by v/ω0
    assert t_xcom < t_com
    assert t_com - t_xcom == pytest.approx(lead / v, abs=0.03 if not given_velocity else 2 * DT)


def test_exit_directions_cover_every_edge() -> None:
    assert {ray_exit_edge(d) for d in EXITS} == set(range(len(DZ_F)))
