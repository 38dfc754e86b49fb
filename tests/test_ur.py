"""URArm, URClock and URFlangeWrench against ur_rtde stand-ins that record every call."""

from __future__ import annotations

import builtins
import time

import numpy as np
import pytest

from balancebot.core.errors import DriverError
from balancebot.core.profiles import ControlSection, LimitsSection, UrEndpoint
from balancebot.drivers import ur
from balancebot.drivers.emulators.ur import RtdeEmulator
from balancebot.drivers.ur import RtdeLibrary, URArm, URClock, URFlangeWrench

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


#: One speed command, then the stop on close: decelerate, end the script, disconnect.
COMMAND_THEN_STOP = ["speedJ", "speedStop", "stopScript", "disconnect"]


@pytest.fixture
def rtde():
    control = StandIn(speedJ=True, initPeriod=lambda: time.monotonic())
    receive = StandIn(
        isConnected=True,
        getActualQ=Q,
        getActualQd=[0.1] * 6,
        getTimestamp=1.0,
        getFtRawWrench=[0.0] * 6,
    )
    return control, receive


def make_arm(control, receive, opened=None, version="URSoftware 5.11.1.108318 (Mar 22 2021)"):
    def factory(stand_in):
        def open_interface(host, frequency):
            if opened is not None:
                opened.append((host, frequency))
            return stand_in

        return open_interface

    arm = URArm(
        UrEndpoint(host="127.0.0.1"),
        LIMITS,
        CONTROL,
        rtde=RtdeLibrary(factory(control), factory(receive), lambda host: version),
    )
    arm.arm_watchdog()
    return arm


def motion_calls(control) -> list[tuple[str, tuple]]:
    """The control calls after the start-up watchdog, without the per-tick kicks."""
    return [c for c in control.calls[1:] if c[0] != "kickWatchdog"]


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
    ((name, args),) = motion_calls(control)
    assert name == "speedJ"
    assert args == (pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4, 0.5]), 3.0, 0.002)


@pytest.mark.parametrize("qd", [np.zeros(5), np.array([0, 0, np.nan, 0, 0, 0])])
def test_bad_rates_are_refused_before_reaching_the_robot(rtde, qd):
    control, receive = rtde
    with pytest.raises(DriverError, match="refusing"):
        make_arm(control, receive).command(qd)
    assert motion_calls(control) == []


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
    assert motion_calls(control) == [
        ("speedStop", (3.0,)),
        ("stopScript", ()),
        ("disconnect", ()),
    ]
    assert receive.names() == ["disconnect"]
    with pytest.raises(DriverError, match="stopped"):
        arm.command(np.zeros(6))


def test_stop_after_a_failed_command(rtde):
    control, receive = rtde
    control.fail["speedJ"] = RuntimeError("RTDE connection lost")
    with pytest.raises(DriverError, match="speedJ failed"), make_arm(control, receive) as arm:
        arm.command(np.zeros(6))
    assert [n for n, _ in motion_calls(control)] == COMMAND_THEN_STOP


def test_stopscript_is_sent_even_when_speedstop_fails(rtde):
    control, receive = rtde
    control.fail["speedStop"] = RuntimeError("boom")
    arm = make_arm(control, receive)
    with pytest.raises(DriverError, match="stopping failed: boom"):
        arm.close()
    assert [n for n, _ in motion_calls(control)] == ["speedStop", "stopScript", "disconnect"]
    assert receive.names() == ["disconnect"]
    arm.close()
    assert control.names().count("speedStop") == 1


def test_close_on_context_exit(rtde):
    control, receive = rtde
    with make_arm(control, receive) as arm:
        arm.command(np.zeros(6))
    assert [n for n, _ in motion_calls(control)] == COMMAND_THEN_STOP


def test_connection_failure_is_actionable(rtde):
    _, receive = rtde

    def refuse(host, frequency):
        raise RuntimeError("Connection refused")

    with pytest.raises(DriverError, match="127.0.0.1.*Connection refused.*remote control mode"):
        URArm(
            UrEndpoint(host="127.0.0.1"),
            LIMITS,
            CONTROL,
            rtde=RtdeLibrary(refuse, lambda h, f: receive, lambda h: "URSoftware 5.11.1"),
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
        ur.rtde_library()
    with pytest.raises(DriverError, match="ur_rtde"):
        URArm(UrEndpoint(host="127.0.0.1"), LIMITS, CONTROL)


def test_clock_paces_with_init_and_wait_period(rtde):
    control, receive = rtde
    clock = URClock(make_arm(control, receive))
    clock.wait()
    clock.wait()
    assert control.names()[1:] == [
        "initPeriod",
        "waitPeriod",
        "initPeriod",
        "waitPeriod",
        "initPeriod",
    ]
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
    from balancebot.core.profiles import load_robot

    profile = load_robot()
    with URArm(profile.drivers.ur, profile.limits, profile.control) as arm:
        q, qd = arm.read()
        wrench = URFlangeWrench(arm, URClock(arm)).latest()
    assert q.shape == (6,) and np.all(np.isfinite(qd))
    assert wrench is None or wrench.wrench_S.shape == (6,)


# --- checked against ur_rtde's sources (issue 13), on the RTDE emulator ----------------------


class ManualClock:
    def __init__(self):
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def emulated_arm(emulator: RtdeEmulator, clock: ManualClock, **endpoint) -> URArm:
    arm = URArm(
        UrEndpoint(host="127.0.0.1", **endpoint),
        LIMITS,
        CONTROL,
        rtde=emulator.library(),
        now=clock,
    )
    arm.arm_watchdog()
    return arm


def test_the_arm_refuses_to_move_before_its_watchdog_is_armed():
    emulator = RtdeEmulator(Q)
    arm = URArm(UrEndpoint(host="127.0.0.1"), LIMITS, CONTROL, rtde=emulator.library())
    with pytest.raises(DriverError, match="watchdog not armed"):
        arm.command(np.full(6, 0.1))
    assert emulator.calls == [] and not np.any(emulator.qd)


def test_the_watchdog_is_armed_at_start_up_and_kicked_every_tick():
    clock = ManualClock()
    emulator = RtdeEmulator(Q, now=clock)
    arm = emulated_arm(emulator, clock, watchdog_hz=50.0)
    assert emulator.calls[0] == "setWatchdog" and arm.watchdog_hz == 50.0
    for _ in range(100):  # 0.2 s of ticks: each one kicks
        arm.command(np.full(6, 0.1))
        clock.t += 0.002
    assert emulator.running and emulator.watchdog_trips == 0


def test_a_silent_control_pc_is_stopped_by_the_controller_within_the_watchdog_period():
    """What a SIGKILL, a hang or a pulled cable leave: speedJ running, nobody kicking."""
    clock = ManualClock()
    emulator = RtdeEmulator(Q, now=clock)
    arm = emulated_arm(emulator, clock, watchdog_hz=50.0)
    arm.command(np.full(6, 0.5))
    clock.t += 0.019
    assert emulator.running  # within 1/50 s of the last kick
    clock.t += 0.5
    assert not emulator.running and emulator.watchdog_trips == 1
    np.testing.assert_allclose(emulator.q, np.array(Q) + 0.5 * 0.02)  # moved 20 ms, no more


def test_without_the_watchdog_speedj_keeps_the_arm_moving():
    """The emulator follows the control script: speedJ repeats until told to stop."""
    clock = ManualClock()
    emulator = RtdeEmulator(Q, now=clock)
    control = emulator.library().control("127.0.0.1", 500.0)
    control.speedJ([0.5] * 6, 3.0, 0.002)
    clock.t += 1.0
    assert emulator.running
    np.testing.assert_allclose(emulator.q, np.array(Q) + 0.5)


def test_a_refused_watchdog_refuses_the_arm():
    control, receive = StandIn(setWatchdog=False), StandIn(isConnected=True)
    with pytest.raises(DriverError, match="arming the controller watchdog at 50 Hz failed"):
        make_arm(control, receive)
    assert control.names()[-3:] == ["speedStop", "stopScript", "disconnect"]


def test_a_frozen_receive_link_is_a_driver_error_not_cached_joints():
    clock = ManualClock()
    emulator = RtdeEmulator(Q, now=clock)
    arm = emulated_arm(emulator, clock)
    arm.read()
    emulator.freeze_receive()
    with pytest.raises(DriverError, match="receive connection is down"):
        arm.read()


def test_a_timestamp_that_stops_advancing_is_stale_after_the_profile_bound():
    clock = ManualClock()
    receive = StandIn(isConnected=True, getActualQ=Q, getActualQd=[0.0] * 6, getTimestamp=7.0)
    arm = URArm(
        UrEndpoint(host="127.0.0.1", state_stale_s=0.02),
        LIMITS,
        CONTROL,
        rtde=RtdeLibrary(lambda h, f: StandIn(), lambda h, f: receive, lambda h: "5.11.1"),
        now=clock,
    )
    arm.read()
    clock.t += 0.019
    arm.read()
    clock.t += 0.002
    with pytest.raises(DriverError, match=r"arm state stale.*7\.000 s unchanged for 0\.021 s"):
        arm.read()


def test_the_emulated_timestamp_advances_at_500_hz():
    clock = ManualClock()
    receive = RtdeEmulator(Q, now=clock).library().receive("127.0.0.1", 500.0)
    first = receive.getTimestamp()
    clock.t += 0.0101
    assert receive.getTimestamp() - first == pytest.approx(0.010)


@pytest.mark.parametrize(("version", "works"), [("5.8.2", False), ("5.9.0", True)])
def test_the_flange_wrench_needs_polyscope_5_9(version, works):
    clock = ManualClock()
    arm = emulated_arm(RtdeEmulator(Q, polyscope=version, now=clock), clock)
    assert arm.polyscope == tuple(int(v) for v in version.split("."))
    if works:
        assert URFlangeWrench(arm, SteppingClock()).latest() is not None
    else:
        with pytest.raises(DriverError, match=r"PolyScope 5\.9 on.*5\.8\.2.*netft"):
            URFlangeWrench(arm, SteppingClock())


def test_an_old_version_reply_refuses_the_flange_wrench_even_if_the_getter_answers(rtde):
    control, receive = rtde
    arm = make_arm(control, receive, version="URSoftware 5.4.0.80000 (Jan 01 2019)")
    with pytest.raises(DriverError, match="5.4.0"):
        URFlangeWrench(arm, SteppingClock())


def test_a_missing_dashboard_is_reported_not_fatal(rtde):
    control, receive = rtde

    def no_dashboard(host):
        raise RuntimeError("Connection refused")

    arm = URArm(
        UrEndpoint(host="127.0.0.1"),
        LIMITS,
        CONTROL,
        rtde=RtdeLibrary(lambda h, f: control, lambda h, f: receive, no_dashboard),
    )
    assert arm.polyscope is None and "not reported" in arm.polyscope_version
