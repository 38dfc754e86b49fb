"""Safety filter: speed and acceleration caps, non-finite input, controlled stop."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from balancebot.control.safety import SafetyFilter
from balancebot.core.profiles import load_robot
from balancebot.robot.model import UR16E

PROFILE = load_robot()
DT = PROFILE.control.dt
TOL = 1e-9


def full_speed(safety: SafetyFilter) -> np.ndarray:
    """Every joint at its limit, the base at its planar speed along x."""
    qdot = safety.qd_max.copy()
    qdot[1] = 0.0
    return qdot


def ramp_to(safety: SafetyFilter, qdot: np.ndarray) -> None:
    for _ in range(2000):
        safety.filter(qdot, DT)
    assert np.allclose(safety.command, qdot)


def assert_within_limits(safety: SafetyFilter, u: np.ndarray, u_prev: np.ndarray, dt: float):
    assert np.all(np.abs(u[2:]) <= safety.qd_max[2:] * (1 + TOL))
    assert np.hypot(u[0], u[1]) <= safety.qd_max[0] * (1 + TOL)
    change = u - u_prev
    assert np.all(np.abs(change[2:]) <= dt * safety.qdd_max[2:] * (1 + TOL))
    assert np.hypot(change[0], change[1]) <= dt * safety.qdd_max[0] * (1 + TOL)


request = st.lists(
    st.one_of(st.floats(-20.0, 20.0), st.sampled_from([np.nan, np.inf, -np.inf])),
    min_size=9,
    max_size=9,
)


@given(
    requests=st.lists(request, min_size=1, max_size=60),
    dt=st.floats(1e-4, 0.02),
    stop_at=st.integers(0, 80),
)
def test_limits_are_never_exceeded(requests, dt, stop_at):
    safety = SafetyFilter(PROFILE)
    u_prev = safety.command
    for k, qdot in enumerate(requests):
        if k == stop_at:
            safety.begin_stop()
        u = safety.filter(np.array(qdot), dt)
        assert np.isfinite(u).all()
        assert_within_limits(safety, u, u_prev, dt)
        u_prev = u


def test_stop_from_full_speed_within_stop_time_when_accelerations_allow():
    fast = {"arm_acceleration": 12.0, "base_acceleration": 4.0, "base_yaw_rate": 0.5}
    profile = PROFILE.model_copy(update={"limits": PROFILE.limits.model_copy(update=fast)})
    safety = SafetyFilter(profile)
    qdot = full_speed(safety)
    ramp_to(safety, qdot)
    safety.begin_stop()
    assert safety.stopping
    u_prev, ticks = safety.command, 0
    while not safety.stopped:
        u = safety.filter(qdot, DT)
        assert np.all(np.abs(u - u_prev) <= DT * safety.qdd_max * (1 + TOL))
        u_prev, ticks = u, ticks + 1
    assert ticks * DT <= PROFILE.safety.stop_time_s + 1e-9
    assert np.all(safety.command == 0.0)
    assert np.all(safety.filter(qdot, DT) == 0.0)  # stays at rest until reset


def test_stop_never_decelerates_faster_than_the_limits():
    """With the default limits full arm speed needs |q̇|/a > stop_time: the ramp is longer."""
    safety = SafetyFilter(PROFILE)
    qdot = full_speed(safety)
    ramp_to(safety, qdot)
    expected_s = max(PROFILE.safety.stop_time_s, float(np.max(np.abs(qdot) / safety.qdd_max)))
    safety.begin_stop()
    u_prev, ticks = safety.command, 0
    while not safety.stopped:
        u = safety.filter(qdot, DT)
        assert np.all(np.abs(u - u_prev) <= DT * safety.qdd_max * (1 + TOL))
        assert np.all(np.abs(u) <= np.abs(u_prev) + TOL)  # monotone towards zero
        u_prev, ticks = u, ticks + 1
    assert ticks * DT == pytest.approx(expected_s, abs=DT)
    assert np.all(safety.command == 0.0)


def test_nan_gives_zero_motion_and_latches_a_stop():
    safety = SafetyFilter(PROFILE)
    u = safety.filter(np.r_[np.nan, np.zeros(8)], DT)
    assert np.all(u == 0.0)
    assert safety.stopped and safety.nonfinite_count == 1
    assert np.all(safety.filter(np.ones(9), DT) == 0.0)
    safety.reset()
    assert not safety.stopping and not safety.stopped
    assert np.any(safety.filter(np.ones(9), DT) != 0.0)


def test_nan_while_moving_ramps_down_instead_of_jumping():
    safety = SafetyFilter(PROFILE)
    ramp_to(safety, np.full(9, 0.5))
    before = safety.command
    u = safety.filter(np.full(9, np.inf), DT)
    assert safety.stopping
    assert np.all(np.abs(u - before) <= DT * safety.qdd_max * (1 + TOL))


def test_speed_cap_keeps_the_direction():
    safety = SafetyFilter(PROFILE)
    request = np.r_[3.0, 4.0, 0.0, np.zeros(6)]
    ramp_to(safety, request * safety.qd_max[0] / 5.0)
    u = safety.filter(request, DT)
    assert np.hypot(u[0], u[1]) == pytest.approx(safety.qd_max[0])
    assert u[1] / u[0] == pytest.approx(4.0 / 3.0)


def test_bad_tick_or_shape():
    safety = SafetyFilter(PROFILE)
    with pytest.raises(ValueError, match="positive tick"):
        safety.filter(np.zeros(9), 0.0)
    with pytest.raises(ValueError, match="9 entries"):
        safety.filter(np.zeros(6), DT)


def test_no_joint_coasts_past_its_limit_while_decelerating() -> None:
    """wrist_3 driven at full speed toward its limit, then a controlled stop: the joint brakes
    at its acceleration bound and stays inside."""
    safety = SafetyFilter(PROFILE)
    q = np.zeros(9)
    q[8] = UR16E[5].q_limit - 0.1
    qdot = np.zeros(9)
    qdot[8] = safety.qd_max[8]
    for _ in range(2000):  # reach full speed (the filter ramps), the limit braking acting
        u = safety.filter(qdot, DT, q)
        q = q + u * DT
    safety.begin_stop()
    for _ in range(2000):
        u = safety.filter(qdot, DT, q)
        q = q + u * DT
    assert q[8] <= UR16E[5].q_limit
    assert safety.stopped


def test_the_limit_brake_slows_at_most_at_the_acceleration_bound() -> None:
    safety = SafetyFilter(PROFILE)
    q = np.zeros(9)
    q[3] = UR16E[0].q_limit - 0.5
    qdot = np.zeros(9)
    qdot[3] = safety.qd_max[3]
    speeds = []
    for _ in range(3000):
        u = safety.filter(qdot, DT, q)
        q = q + u * DT
        speeds.append(u[3])
    assert q[3] <= UR16E[0].q_limit
    assert np.max(np.abs(np.diff(speeds))) <= safety.qdd_max[3] * DT * 1.01 + 1e-3
