"""MBA pushes only inward, and only as hard as the current excursion calls for.

The estimator and the strategy run together on scripted CoP paths, the three scenarios of the
control-core review: a re-exit through the other edge within the ramp-out, a CoP that slides
around a corner outside the DZ, and a CoP back inside but still counted outside (border
tolerance). On the code before the fix they gave 390 N forward for a 2 cm backward excursion,
240 N forward to a person outside the side edge, and an outward push.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from balancebot.balance.estimator import BalanceEstimator
from balancebot.control.strategies import make_strategy
from balancebot.core.interfaces import DzState, HumanSample
from balancebot.core.profiles import BalanceSection, DzSection, RobotProfile, SubjectProfile

ROBOT = RobotProfile()
K_P1 = ROBOT.strategy.k_p1
RAMP_S = ROBOT.strategy.stiffness_ramp_s
DT = 0.002
# DZ box in the feet frame (= W here): front edge x = 0.10, back x = −0.05, sides y = ±0.08
DZ = [(-0.05, -0.08), (0.10, -0.08), (0.10, 0.08), (-0.05, 0.08)]
T_HANDLE = np.eye(4)
T_HANDLE[:3, 3] = (0.5, -0.2, 1.0)


def subject() -> SubjectProfile:
    return SubjectProfile(
        id="t", mass=70.0, height=1.75, sex="m", foot_length=0.26, foot_width=0.1,
        stance_width=0.2, dz=DzSection(polygon=DZ),
    )  # fmt: skip


def foot(y: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (0.0, y, 0.08)
    return T


def run(path: list[tuple[float, float]], tolerance: float = 0.0) -> list[tuple]:
    """(balance, setpoint) per tick for a CoP path (one point per tick)."""
    estimator = BalanceEstimator(subject(), BalanceSection(border_tolerance=tolerance), 0.1)
    mba = make_strategy("mba", ROBOT)
    mba.reset(T_HANDLE, 0.0)
    out = []
    for k, (x, y) in enumerate(path):
        t = k * DT
        sample = HumanSample(t, k, np.array((x, y, 0.95)), foot(0.1), foot(-0.1))
        balance = estimator.update(sample, t)
        out.append((balance, mba.update(balance, T_HANDLE, t)))
    return out


def hold(p: tuple[float, float], seconds: float) -> list[tuple[float, float]]:
    return [p] * round(seconds / DT)


def move(p0, p1, seconds: float) -> list[tuple[float, float]]:
    n = round(seconds / DT)
    return [tuple(np.add(p0, np.subtract(p1, p0) * (i + 1) / n)) for i in range(n)]


def push(setpoint) -> np.ndarray:
    """The force [N, W] the setpoint renders on the admittance with the handle tracking it:
    its spring ``K (x_ref − r)`` plus its force field."""
    K_W = setpoint.R_WP @ np.diag(setpoint.k_p[:3]) @ setpoint.R_WP.T
    force = K_W @ (setpoint.T_W_ref[:3, 3] - T_HANDLE[:3, 3])
    if setpoint.wrench_extra_W is not None:
        force = force + setpoint.wrench_extra_W[:3]
    return force


def outside_m(balance) -> float:
    """Distance [m] of the CoP outside the DZ (0 inside): what the excursion calls for."""
    return max(0.0, balance.distance_out_m)


def assert_inward_and_bounded(ticks: list[tuple]) -> None:
    """Every push points back into the DZ (against the outward signed-distance gradient,
    checked on the box's half-planes) and is at most 2·k·(distance outside the DZ)."""
    for balance, setpoint in ticks:
        f = push(setpoint)
        assert np.linalg.norm(f) <= 2.0 * K_P1 * outside_m(balance) + 1e-9
        x, y = balance.cop_W
        # a push along +x only when behind the back edge, −x only beyond the front, etc.
        assert f[0] <= 1e-9 or x < -0.05
        assert f[0] >= -1e-9 or x > 0.10
        assert f[1] <= 1e-9 or y < -0.08
        assert f[1] >= -1e-9 or y > 0.08


def test_reexit_through_the_other_edge_within_the_ramp_pushes_for_the_new_excursion() -> None:
    path = move((0.0, 0.0), (0.12, 0.0), 0.3) + hold((0.12, 0.0), 0.6)
    path += move((0.12, 0.0), (0.0, 0.0), 0.15)  # re-entry: the ramp-out starts
    path += move((0.0, 0.0), (-0.07, 0.0), 0.1)  # out through the back edge within the ramp
    path += hold((-0.07, 0.0), 1.0)  # 2 cm behind the back edge
    ticks = run(path)
    assert_inward_and_bounded(ticks)
    balance, setpoint = ticks[-1]
    assert balance.state == DzState.OUTSIDE
    np.testing.assert_allclose(push(setpoint), [2.0 * K_P1 * 0.02, 0.0, 0.0], atol=1e-9)  # 60 N


def test_cop_sliding_around_a_corner_is_pushed_back_across_the_side_edge() -> None:
    path = move((0.0, 0.0), (0.12, 0.0), 0.3) + hold((0.12, 0.0), 0.6)
    path += move((0.12, 0.0), (0.12, 0.11), 0.3)  # around the front-left corner
    path += move((0.12, 0.11), (0.05, 0.11), 0.3) + hold((0.05, 0.11), 0.5)  # beside the DZ
    ticks = run(path)
    assert_inward_and_bounded(ticks)
    _, setpoint = ticks[-1]
    np.testing.assert_allclose(push(setpoint), [0.0, -2.0 * K_P1 * 0.03, 0.0], atol=1e-9)


@pytest.mark.parametrize("tolerance", [0.01, 0.02])
def test_cop_inside_within_the_border_tolerance_is_not_pushed(tolerance: float) -> None:
    path = move((0.0, 0.0), (0.13, 0.0), 0.3) + hold((0.13, 0.0), 0.6)
    path += move((0.13, 0.0), (0.10 - 0.5 * tolerance, 0.0), 0.2)  # inside, within tolerance
    path += hold((0.10 - 0.5 * tolerance, 0.0), 0.5)
    ticks = run(path, tolerance)
    assert_inward_and_bounded(ticks)
    balance, setpoint = ticks[-1]
    assert balance.state == DzState.OUTSIDE  # still counted outside by the hysteresis
    np.testing.assert_allclose(push(setpoint), 0.0, atol=1e-12)


def test_push_ramps_and_follows_the_excursion() -> None:
    """2·k·Δc·s with the ramp level s: no step at the exit, full spring after the ramp."""
    path = move((0.0, 0.0), (0.13, 0.0), 0.1) + hold((0.13, 0.0), RAMP_S + 0.2)
    ticks = run(path)
    forces = np.array([-push(s)[0] for _, s in ticks])
    steps = np.diff(forces)
    bound = 1.5 * 2 * K_P1 * 0.03 * DT / RAMP_S + 2 * K_P1 * 0.03 / round(0.1 / DT)
    assert np.max(np.abs(steps)) <= bound + 1e-9
    assert forces[-1] == pytest.approx(2.0 * K_P1 * 0.03)
    assert math.isclose(forces[0], 0.0, abs_tol=1e-12)
