"""Whole-body IK: tracking a moving handle target, and limits for any target and state."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from balancebot.control.wholebody import WholeBody
from balancebot.core.errors import IKError
from balancebot.core.interfaces import RobotState, Target
from balancebot.core.profiles import load_robot
from balancebot.robot.model import URDF_PATH, T_B_handle, T_W_base, base_q_for_handle

PROFILE = load_robot()
ARM_Q = np.array(PROFILE.ik.preferred_arm_q)


@pytest.fixture(scope="module")
def wb() -> WholeBody:
    return WholeBody(URDF_PATH, PROFILE)


def start_q() -> np.ndarray:
    return np.r_[base_q_for_handle(np.array([0.3, 0.0]), ARM_Q), ARM_Q]


def test_limit_arrays_come_from_urdf_and_profile(wb):
    limits = PROFILE.limits
    assert wb.qd_max[:3] == pytest.approx([limits.base_speed, limits.base_speed, 1.0])
    assert wb.qd_max[3:] == pytest.approx(
        np.array([2.094, 2.094, 3.142, 3.142, 3.142, 3.142]) * limits.joint_speed_scale
    )
    assert wb.q_max[2] == pytest.approx(2 * np.pi)
    assert wb.q_max[5] == pytest.approx(np.pi)
    assert np.all(wb.q_min == -wb.q_max)


def test_fk_matches_the_robot_model(wb):
    q = start_q()
    T_W_handle, T_W_ft_sensor = wb.fk(q)
    assert np.allclose(T_W_handle, T_W_base(q[:3]) @ T_B_handle(ARM_Q), atol=1e-9)
    assert np.allclose(wb.T_W_frame(q, "ft_sensor"), T_W_ft_sensor)


def test_tracks_a_moving_target_with_the_base(wb):
    """0.35 m / 0.3 m sinusoids in x, y and 3 cm in z, integrated kinematically at 500 Hz.

    They start at rest (1 − cos): the QP's acceleration bounds make a velocity step at t = 0
    impossible to follow, as on the robot."""
    dt = wb.dt
    q = start_q()
    T0, _ = wb.fk(q)
    amp = np.array([0.35, 0.3, 0.03])
    omega = np.array([1.5, 1.2, 3.0])  # rad/s, peak hand speed ≈ 0.65 m/s

    def p_d(t: float) -> np.ndarray:
        return T0[:3, 3] + amp * (1.0 - np.cos(omega * t))

    errors, arm_dev, qs = [], [], []
    for k in range(2500):
        t = k * dt
        T_d = T0.copy()
        T_d[:3, 3] = p_d(t)
        twist = np.r_[amp * omega * np.sin(omega * t), 0.0, 0.0, 0.0]
        q = q + wb.solve(Target(T_d, twist), RobotState(t, q, np.zeros(9))) * dt
        T, _ = wb.fk(q)
        errors.append(np.linalg.norm(T[:3, 3] - p_d(t + dt)))
        arm_dev.append(np.abs(q[3:] - ARM_Q).max())
        qs.append(q)
    qs = np.array(qs)
    assert max(errors[250:]) < 1e-3
    # rad: the arm stays near its preferred posture (it takes what the base, bounded in
    # acceleration inside the QP, cannot do at once)
    assert max(arm_dev) < 0.2
    assert np.ptp(qs[:, 0]) > 0.6 and np.ptp(qs[:, 1]) > 0.5  # the base takes the large motion


def test_bad_inputs(wb):
    q = start_q()
    T, _ = wb.fk(q)
    with pytest.raises(IKError) as caught:
        wb.solve(Target(T, np.full(6, np.nan)), RobotState(0.0, q, np.zeros(9)))
    # the evidence: the configuration solved from and the target, no solver status (rejected)
    assert np.array_equal(caught.value.q, q) and np.array_equal(caught.value.T_W_target, T)
    assert caught.value.status == ""
    with pytest.raises(ValueError, match="9 entries"):
        wb.solve(Target(T, np.zeros(6)), RobotState(0.0, q[:6], np.zeros(6)))


unit = st.floats(0.0, 1.0)


@given(
    state_u=st.lists(unit, min_size=9, max_size=9),
    offset=st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3),
    rotvec=st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3),
    twist=st.lists(st.floats(-5.0, 5.0), min_size=6, max_size=6),
    reach=st.sampled_from([0.0, 0.05, 1.0]),
)
def test_limits_hold_for_any_target(wb, state_u, offset, rotvec, twist, reach):
    """Random in-limit states (base within ±2 m); targets near the handle or far away."""
    q_lo = np.r_[-2.0, -2.0, wb.q_min[2:]]
    q_hi = np.r_[2.0, 2.0, wb.q_max[2:]]
    q = q_lo + np.array(state_u) * (q_hi - q_lo)
    T_W_handle, _ = wb.fk(q)
    T_d = T_W_handle.copy()
    T_d[:3, 3] += reach * np.array(offset)
    angle = np.linalg.norm(rotvec) * reach
    if angle > 0:
        axis = np.array(rotvec) / np.linalg.norm(rotvec)
        K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        T_d[:3, :3] = (np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K) @ T_d[:3, :3]
    for _ in range(5):
        qdot = wb.solve(Target(T_d, np.array(twist)), RobotState(0.0, q, np.zeros(9)))
        assert np.all(np.abs(qdot) <= wb.qd_max * (1 + 1e-9))
        assert np.hypot(qdot[0], qdot[1]) <= wb.base_speed * (1 + 1e-9)
        q = q + qdot * wb.dt
        assert np.all(q >= wb.q_min - 1e-9) and np.all(q <= wb.q_max + 1e-9)
