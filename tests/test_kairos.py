"""KairosRobot: world-rate to base-twist split, state assembly, stop of both parts."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from balancebot.core.errors import DriverError
from balancebot.drivers.base import BaseOdometry
from balancebot.drivers.kairos import (
    KairosRobot,
    base_twist_from_world_rates,
    world_rates_from_base_twist,
)

Q_ARM = np.array([0.0, -2.0, 1.8, -1.37, -1.5708, 0.0])


class FakeArm:
    def __init__(self, calls):
        self.calls, self.fail_stop = calls, None

    def read(self):
        return Q_ARM.copy(), np.full(6, 0.1)

    def command(self, qd):
        self.calls.append(("arm.command", tuple(qd)))

    def stop(self):
        self.calls.append(("arm.stop",))
        if self.fail_stop:
            raise self.fail_stop

    def close(self):
        self.calls.append(("arm.close",))


class FakeBase:
    def __init__(self, calls, yaw_rad=math.pi / 2):
        self.calls, self.fail_stop = calls, None
        self.odom = BaseOdometry(0.0, 1.0, 2.0, yaw_rad, np.array([1.0, 0.0, 0.3]))

    def odometry(self):
        return self.odom

    def command(self, vx, vy, wz):
        self.calls.append(("base.command", vx, vy, wz))

    def stop(self):
        self.calls.append(("base.stop",))
        if self.fail_stop:
            raise self.fail_stop

    def close(self):
        self.calls.append(("base.close",))


class FixedClock:
    def now(self) -> float:
        return 12.5

    def wait(self) -> None:
        pass


@pytest.fixture
def robot():
    calls = []
    arm, base = FakeArm(calls), FakeBase(calls)
    return KairosRobot(arm, base, FixedClock()), arm, base, calls


def test_world_x_at_yaw_90_deg_is_base_right():
    vx, vy, wz = base_twist_from_world_rates(np.array([1.0, 0.0, 0.2]), math.pi / 2)
    assert (vx, vy, wz) == pytest.approx((0.0, -1.0, 0.2))
    vx, vy, _ = base_twist_from_world_rates(np.array([0.0, 1.0, 0.0]), math.pi / 2)
    assert (vx, vy) == pytest.approx((1.0, 0.0))


@given(
    st.lists(st.floats(-2, 2), min_size=3, max_size=3),
    st.floats(-math.pi, math.pi),
)
def test_world_and_base_rates_are_inverse(rates, yaw):
    rates_W = np.array(rates)
    twist_B = base_twist_from_world_rates(rates_W, yaw)
    np.testing.assert_allclose(world_rates_from_base_twist(twist_B, yaw), rates_W, atol=1e-12)
    assert np.hypot(*twist_B[:2]) == pytest.approx(np.hypot(*rates_W[:2]), abs=1e-12)


def test_read_stacks_base_pose_and_arm_joints(robot):
    kairos, *_ = robot
    state = kairos.read()
    assert state.t == 12.5
    np.testing.assert_allclose(state.q, [1.0, 2.0, math.pi / 2, *Q_ARM])
    # odometry twist (1, 0) m/s forward in B at yaw 90° is +y in W
    np.testing.assert_allclose(state.qd, [0.0, 1.0, 0.3, *[0.1] * 6], atol=1e-12)


def test_command_splits_base_world_rates_and_arm_rates(robot):
    kairos, _, _, calls = robot
    kairos.command(np.array([1.0, 0.0, 0.2, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6]))
    (base_call, arm_call) = calls
    assert base_call[0] == "base.command"
    assert base_call[1:] == pytest.approx((0.0, -1.0, 0.2))
    assert arm_call == ("arm.command", (0.1, 0.2, 0.3, 0.4, 0.5, 0.6))


@pytest.mark.parametrize("qdot", [np.zeros(8), np.array([0.0] * 8 + [np.inf])])
def test_bad_command_reaches_neither_part(robot, qdot):
    kairos, _, _, calls = robot
    with pytest.raises(DriverError, match="refusing"):
        kairos.command(qdot)
    assert calls == []


def test_stop_stops_base_and_arm(robot):
    kairos, _, _, calls = robot
    kairos.stop()
    assert calls == [("base.stop",), ("arm.stop",)]


def test_stop_reaches_the_arm_when_the_base_fails(robot):
    kairos, arm, base, calls = robot
    base.fail_stop = DriverError("rosbridge gone")
    with pytest.raises(DriverError, match="rosbridge gone"):
        kairos.stop()
    assert calls == [("base.stop",), ("arm.stop",)]


def test_close_stops_and_closes_both_even_when_stop_fails(robot):
    kairos, arm, _, calls = robot
    arm.fail_stop = DriverError("RTDE gone")
    with pytest.raises(DriverError, match="RTDE gone"), kairos:
        pass
    assert calls == [("base.stop",), ("arm.stop",), ("base.close",), ("arm.close",)]


def test_stop_is_idempotent_on_the_real_adapters():
    """Two KairosRobot.stop() calls send speedStop/stopScript and the zero twist once each."""
    from balancebot.core.profiles import BaseEndpoint, ControlSection, LimitsSection, UrEndpoint
    from balancebot.drivers.base import SummitBase
    from balancebot.drivers.emulators.rosbridge import RosbridgeEmulator
    from balancebot.drivers.emulators.ur import RtdeEmulator
    from balancebot.drivers.ur import URArm

    rtde, ros = RtdeEmulator([0.0] * 6), RosbridgeEmulator()
    arm = URArm(
        UrEndpoint(host="127.0.0.1"), LimitsSection(), ControlSection(), rtde=rtde.library()
    )
    arm.arm_watchdog()
    summit = SummitBase(BaseEndpoint(host="127.0.0.1", port=9090), roslibpy=ros)
    kairos = KairosRobot(arm, summit, FixedClock())
    kairos.stop()
    kairos.stop()
    assert [m["linear"]["x"] for _, m in ros.delivered] == [0.0]
    assert rtde.calls == ["setWatchdog", "speedStop", "stopScript"]


def test_stale_odometry_or_a_lost_link_stops_a_kairos_read():
    from balancebot.core.errors import DriverError
    from balancebot.core.profiles import BaseEndpoint, ControlSection, LimitsSection, UrEndpoint
    from balancebot.drivers.base import SummitBase
    from balancebot.drivers.emulators.rosbridge import RosbridgeEmulator
    from balancebot.drivers.emulators.ur import RtdeEmulator
    from balancebot.drivers.ur import URArm

    t = [0.0]
    rtde, ros = RtdeEmulator([0.0] * 6), RosbridgeEmulator()
    arm = URArm(
        UrEndpoint(host="127.0.0.1"), LimitsSection(), ControlSection(), rtde=rtde.library()
    )
    arm.arm_watchdog()
    summit = SummitBase(BaseEndpoint(host="127.0.0.1", port=9090), roslibpy=ros, now=lambda: t[0])
    with KairosRobot(arm, summit, FixedClock()) as kairos:
        assert kairos.read().q.shape == (9,)
        t[0] = 1.0
        with pytest.raises(DriverError, match="odometry stale"):
            kairos.read()
        ros.publish_odometry()
        kairos.read()
        ros.drop()
        with pytest.raises(DriverError, match="rosbridge connection .* lost"):
            kairos.command(np.zeros(9))


@pytest.mark.hardware
def test_real_kairos_reads_its_state_without_moving():
    import time

    from balancebot.core.profiles import load_robot
    from balancebot.drivers.base import SummitBase
    from balancebot.drivers.ur import URArm

    profile = load_robot()

    class Monotonic:
        def now(self) -> float:
            return time.monotonic()

        def wait(self) -> None:
            pass

    arm = URArm(profile.drivers.ur, profile.limits, profile.control)
    summit = SummitBase(profile.drivers.base)
    with KairosRobot(arm, summit, Monotonic()) as kairos:
        state = kairos.read()
    assert state.q.shape == (9,) and np.all(np.isfinite(state.qd))
