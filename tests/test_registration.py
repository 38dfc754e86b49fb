"""Registration of the mocap world to the robot world: closed-form fit, windowed updates,
the one transform every sample crosses through."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from balancebot.balance.registration import (
    Registration,
    fit_planar,
    pose2,
    residual,
    to_robot_world,
)
from balancebot.core.interfaces import HumanSample


def apply(T, points: np.ndarray) -> np.ndarray:
    x, y, c, s = T
    return points @ np.array(((c, -s), (s, c))).T + (x, y)


@settings(max_examples=60, deadline=None)
@given(
    x=st.floats(-5, 5), y=st.floats(-5, 5), yaw=st.floats(-math.pi, math.pi),
    seed=st.integers(0, 10_000),
)  # fmt: skip
def test_fit_recovers_any_planar_transform(x: float, y: float, yaw: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    h_M = rng.uniform(-0.05, 0.05, (30, 2)) + rng.uniform(-3, 3, 2)
    T = pose2(x, y, yaw)
    fit = fit_planar(h_M, apply(T, h_M))
    assert fit.residual_m < 1e-9
    np.testing.assert_allclose(fit.T_W_M, T, atol=1e-9)


def test_points_along_one_line_fix_the_heading_and_its_sign() -> None:
    """A fore-aft motion only: the order of the points along the line fixes ψ, even at π."""
    s = np.linspace(-0.02, 0.02, 50)
    h_M = np.column_stack((0.3 + s, np.full_like(s, -0.18)))
    for yaw in (math.pi, 0.3, -2.0):
        fit = fit_planar(h_M, apply(pose2(1.1, 0.2, yaw), h_M))
        np.testing.assert_allclose(fit.T_W_M[2:], (math.cos(yaw), math.sin(yaw)), atol=1e-9)
        assert fit.spread_m == pytest.approx(np.std(s), rel=1e-9)


def test_residual_measures_the_misfit() -> None:
    h = np.array([[0.0, 0.0], [1.0, 0.0]])
    assert residual(pose2(0.0, 0.0, 0.0), h, h + (0.0, 0.03)) == pytest.approx(0.03)


def test_heading_error_from_noise_shrinks_with_spread() -> None:
    rng = np.random.default_rng(1)
    errors = []
    for amplitude in (0.005, 0.02, 0.08):
        s = amplitude * np.sin(np.linspace(0, 2 * np.pi, 300))
        h_M = np.column_stack((s, np.zeros_like(s)))
        r_W = apply(pose2(0.5, 0.0, math.pi), h_M) + rng.normal(0, 0.002, h_M.shape)
        errors.append(abs(math.remainder(fit_planar(h_M, r_W).yaw_rad - math.pi, 2 * math.pi)))
    assert errors[0] > errors[1] > errors[2]


def test_window_refits_heading_with_motion_and_translation_when_still() -> None:
    reg = Registration(window_s=1.0, min_spread_m=0.005, refit_period_s=0.1)
    T = pose2(1.0, 0.0, math.pi)
    t = 0.0
    for k in range(500):  # a fore-aft motion: full fit
        t = k * 0.002
        h = np.array((0.3 + 0.02 * math.sin(2 * math.pi * t), -0.18, 0.9))
        reg.add(t, h, np.r_[apply(T, h[None, :2])[0], 0.9])
    fit = reg.fit_window()
    assert fit is not None and fit.yaw_rad == pytest.approx(math.pi, abs=1e-9)
    for _ in range(2000):  # then still, while the odometry drifts 2 cm in 4 s
        t += 0.002
        drifted = pose2(1.0 + 0.005 * (t - 1.0), 0.0025 * (t - 1.0), math.pi)
        h = np.array((0.3, -0.18, 0.9))
        reg.add(t, h, np.r_[apply(drifted, h[None, :2])[0], 0.9])
        reg.update(t)
    assert reg.fit is not None
    # the window lags a steady drift by half its length: 0.5 s × 5.6 mm/s = 2.8 mm
    np.testing.assert_allclose(reg.fit.T_W_M, drifted, atol=3.5e-3)
    assert reg.fit.yaw_rad == pytest.approx(math.pi, abs=1e-6)


def test_sample_crosses_into_the_robot_world() -> None:
    T_foot = np.eye(4)
    T_foot[:3, 3] = (0.0, 0.1, 0.08)
    sample = HumanSample(
        t=0.0, counter=0, com_W=np.array((0.03, 0.0, 0.95)), T_W_foot_left=T_foot,
        T_W_foot_right=T_foot, com_vel_W=np.array((0.1, 0.0, 0.0)),
        hand_W=np.array((0.3, -0.18, 0.9)), segments_W=np.zeros((23, 3)),
    )  # fmt: skip
    moved = to_robot_world(sample, pose2(1.0, 2.0, math.pi / 2))
    np.testing.assert_allclose(moved.com_W, (1.0, 2.03, 0.95), atol=1e-12)
    np.testing.assert_allclose(moved.com_vel_W, (0.0, 0.1, 0.0), atol=1e-12)
    np.testing.assert_allclose(moved.hand_W, (1.18, 2.3, 0.9), atol=1e-12)
    np.testing.assert_allclose(moved.T_W_foot_left[:3, 3], (0.9, 2.0, 0.08), atol=1e-12)
    np.testing.assert_allclose(moved.T_W_foot_left[:3, 0], (0.0, 1.0, 0.0), atol=1e-12)
    np.testing.assert_allclose(moved.segments_W, np.tile((1.0, 2.0, 0.0), (23, 1)), atol=1e-12)
