"""URArm, URClock and URFlangeWrench against ur_rtde stand-ins that record every call."""

from __future__ import annotations

import builtins
import time

import numpy as np
import pytest

from balancebot.drivers import ur
from balancebot.drivers.ur import URArm, URClock, URFlangeWrench
from balancebot.errors import DriverError
from balancebot.profiles import ControlSection, LimitsSection, UrEndpoint

LIMITS = LimitsSection(arm_acceleration=3.0)
CONTROL = ControlSection(rate_hz=500.0)
Q = [0.0, -2.0, 1.8, -1.37, -1.5708, 0.0]


class StandIn:
    """Records every method call as (name, args); ``fail`` maps a name to the error it raises."""

    def __init__(self, **returns):
        self.calls: list[tuple[str, tuple]] = []
        self.fail: dict[str, Exception] = {}
        self.returns = returns

    def __getattr__(self, name):
        def method(*args):
            self.calls.append((name, args))
            if name in self.fail:
                raise self.fail[name]
            value = self.returns.get(name)
            return value() if callable(value) else value

        return method

    def names(self) -> list[str]:
        return [name for name, _ in self.calls]


@pytest.fixture
def rtde():
    control = StandIn(speedJ=True, initPeriod=lambda: time.monotonic())
    receive = StandIn(
        getActualQ=Q, getActualQd=[0.1] * 6, getTimestamp=1.0, getFtRawWrench=[0.0] * 6
    )
    return control, receive


def make_arm(control, receive, opened=None) -> URArm:
    def factory(stand_in):
        def open_interface(host, frequency):
            if opened is not None:
                opened.append((host, frequency))
            return stand_in

        return open_interface

    return URArm(
        UrEndpoint(host="127.0.0.1"),
        LIMITS,
        CONTROL,
        control_factory=factory(control),
        receive_factory=factory(receive),
    )


def test_interfaces_open_at_the_control_rate(rtde):
    opened = []
    make_arm(*rtde, opened=opened)
    assert opened == [("127.0.0.1", 500.0), ("127.0.0.1", 500.0)]


def test_read_returns_six_joint_positions_and_rates(rtde):
    q, qd = make_arm(*rtde).read()
    np.testing.assert_array_equal(q, Q)
    np.testing.assert_array_equal(qd, [0.1] * 6)


def test_command_is_speedj_with_acceleration_and_tick_time(rtde):
    control, receive = rtde
    make_arm(control, receive).command(np.arange(6) * 0.1)
    ((name, args),) = control.calls
    assert name == "speedJ"
    assert args == (pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4, 0.5]), 3.0, 0.002)


@pytest.mark.parametrize("qd", [np.zeros(5), np.array([0, 0, np.nan, 0, 0, 0])])
def test_bad_rates_are_refused_before_reaching_the_robot(rtde, qd):
    control, receive = rtde
    with pytest.raises(DriverError, match="refusing"):
        make_arm(control, receive).command(qd)
    assert control.calls == []


def test_rejected_speedj_is_a_driver_error(rtde):
    control, receive = rtde
    control.returns["speedJ"] = False
    with pytest.raises(DriverError, match="control script"):
        make_arm(control, receive).command(np.zeros(6))


def test_stop_sends_speedstop_then_stopscript_once(rtde):
    control, receive = rtde
    arm = make_arm(control, receive)
    arm.stop()
    arm.stop()
    arm.close()
    assert control.calls == [("speedStop", (3.0,)), ("stopScript", ()), ("disconnect", ())]
    assert receive.names() == ["disconnect"]
    with pytest.raises(DriverError, match="stopped"):
        arm.command(np.zeros(6))


def test_stop_after_a_failed_command(rtde):
    control, receive = rtde
    control.fail["speedJ"] = RuntimeError("RTDE connection lost")
    with pytest.raises(DriverError, match="speedJ failed"), make_arm(control, receive) as arm:
        arm.command(np.zeros(6))
    assert control.names() == ["speedJ", "speedStop", "stopScript", "disconnect"]


def test_stopscript_is_sent_even_when_speedstop_fails(rtde):
    control, receive = rtde
    control.fail["speedStop"] = RuntimeError("boom")
    arm = make_arm(control, receive)
    with pytest.raises(DriverError, match="stopping failed: boom"):
        arm.close()
    assert control.names() == ["speedStop", "stopScript", "disconnect"]
    assert receive.names() == ["disconnect"]
    arm.close()
    assert control.names().count("speedStop") == 1


def test_close_on_context_exit(rtde):
    control, receive = rtde
    with make_arm(control, receive) as arm:
        arm.command(np.zeros(6))
    assert control.names() == ["speedJ", "speedStop", "stopScript", "disconnect"]


def test_connection_failure_is_actionable(rtde):
    _, receive = rtde

    def refuse(host, frequency):
        raise RuntimeError("Connection refused")

    with pytest.raises(DriverError, match="127.0.0.1.*Connection refused.*remote control mode"):
        URArm(
            UrEndpoint(host="127.0.0.1"),
            LIMITS,
            CONTROL,
            control_factory=refuse,
            receive_factory=lambda h, f: receive,
        )
    assert receive.names() == ["disconnect"]  # the half-open connection is released


def test_missing_ur_rtde_names_the_extra(monkeypatch):
    real_import = builtins.__import__

    def no_rtde(name, *args, **kwargs):
        if name.startswith("rtde_"):
            raise ImportError(f"No module named {name!r}")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_rtde)
    with pytest.raises(DriverError, match=r"install balancebot\[hardware\]"):
        ur.rtde_factories()
    with pytest.raises(DriverError, match="ur_rtde"):
        URArm(UrEndpoint(host="127.0.0.1"), LIMITS, CONTROL)


def test_clock_paces_with_init_and_wait_period(rtde):
    control, receive = rtde
    clock = URClock(make_arm(control, receive))
    clock.wait()
    clock.wait()
    assert control.names() == ["initPeriod", "waitPeriod", "initPeriod", "waitPeriod", "initPeriod"]
    assert isinstance(clock.now(), float)


def test_clock_waits_on_the_stamp_of_the_tick_start():
    stamps = iter([10.0, 11.0, 12.0])
    control = StandIn(initPeriod=lambda: next(stamps))
    clock = URClock(make_arm(control, StandIn()))
    clock.wait()
    clock.wait()
    assert [args for name, args in control.calls if name == "waitPeriod"] == [(10.0,), (11.0,)]


class SteppingClock:
    def __init__(self):
        self.t = 0.0

    def now(self) -> float:
        self.t += 0.002
        return self.t

    def wait(self) -> None:
        pass


def test_flange_wrench_reads_new_controller_samples_only(rtde):
    control, receive = rtde
    receive.returns["getFtRawWrench"] = [1.0, 2.0, 3.0, 0.1, 0.2, 0.3]
    source = URFlangeWrench(make_arm(control, receive), SteppingClock())
    first = source.latest()
    np.testing.assert_array_equal(first.wrench_S, [1.0, 2.0, 3.0, 0.1, 0.2, 0.3])
    assert source.latest() is None  # same controller timestamp
    receive.returns["getTimestamp"] = 1.002
    assert source.latest().counter == first.counter + 1


def test_flange_wrench_never_raises_into_the_loop(rtde):
    control, receive = rtde
    source = URFlangeWrench(make_arm(control, receive), SteppingClock())
    receive.fail["getTimestamp"] = RuntimeError("RTDE receive lost")
    assert source.latest() is None
    assert source.errors == 1


@pytest.mark.hardware
def test_real_ur_reads_joints_without_moving():
    from balancebot.profiles import load_robot

    profile = load_robot()
    with URArm(profile.drivers.ur, profile.limits, profile.control) as arm:
        q, qd = arm.read()
        wrench = URFlangeWrench(arm, URClock(arm)).latest()
    assert q.shape == (6,) and np.all(np.isfinite(qd))
    assert wrench is None or wrench.wrench_S.shape == (6,)
