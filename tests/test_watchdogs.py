"""The watchdogs of docs/architecture.md#stop-behaviours in the real loop: ControlTick + run_loop
with fake streams switched off, corrupted or overloaded on a stepped clock (no sleeping), the robot
a kinematic stand-in."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest

from balancebot.analysis.runlog import read_run_log
from balancebot.balance.registration import IDENTITY
from balancebot.core.interfaces import HumanSample, WrenchReading
from balancebot.core.physics import GRAVITY_M_S2 as GRAVITY
from balancebot.core.profiles import load_robot, load_subject
from balancebot.drivers.emulators.synthetic_person import SyntheticPerson
from balancebot.robot.model import (
    T_S_HANDLE,
    URDF_PATH,
    T_B_ft_sensor,
    T_W_base,
    base_q_for_handle,
)
from balancebot.runtime.hardware import DRY_RUN_HANDLE_XY_W, Q_MAX, Q_MIN, handle_weight_S
from balancebot.runtime.kinematic_robot import KinematicRobot
from balancebot.runtime.loop import ControlTick
from balancebot.runtime.recording import LOG_COLUMNS, RunLog
from balancebot.runtime.runner import LoopSummary, Roles, run_loop
from balancebot.runtime.session import run_session

ROBOT = load_robot()
SUBJECT = load_subject()  # demo: 70 kg, DZ x in [−0.03, 0.08] m
DT = ROBOT.control.dt
FORCE_CAP_N = ROBOT.safety.force_cap_body_weight * SUBJECT.mass * GRAVITY  # ≈ 343 N
SWITCH_S = 0.5  # loop time at which a stream is switched off or corrupted


class SteppedClock:
    """Loop clock that advances one period per wait; ``interrupt_at`` raises Ctrl-C once."""

    def __init__(self, start_s: float = 0.0, interrupt_at: float | None = None):
        self.t = start_s
        self._interrupt_at = interrupt_at

    def now(self) -> float:
        return self.t

    def wait(self) -> None:
        self.t += DT
        if self._interrupt_at is not None and self.t >= self._interrupt_at:
            self._interrupt_at = None
            raise KeyboardInterrupt


class FakeMocap:
    """A quiet synthetic person, one sample per tick stamped on the loop clock, until
    ``off_at`` (clock time)."""

    def __init__(self, clock: SteppedClock, off_at: float = np.inf):
        self.clock, self.off_at = clock, off_at
        self.person = SyntheticPerson("quiet")
        self.counter = 0

    def latest(self) -> HumanSample | None:
        t = self.clock.now()
        if t >= self.off_at:
            return None
        self.counter += 1
        p = self.person
        return HumanSample(
            t=t,
            counter=self.counter,
            com_W=p.com_W(t),
            T_W_foot_left=p.T_W_foot("left"),
            T_W_foot_right=p.T_W_foot("right"),
            com_vel_W=p.com_vel_W(t),
            elbow_rad=p.elbow_rad(t),
        )


class FakeWrench:
    """The sensor at the stand-in's pose: handle weight plus ``force_W`` [N] applied at the grip
    from ``push_at`` on (the handle is unloaded for the bias), one reading per tick. From
    ``switch_at`` on it is silent (``silent_after``), reads a raw 6-vector ``after`` (NaN, out of
    range), or the push becomes ``force_after_W``."""

    def __init__(
        self, clock: SteppedClock, robot: KinematicRobot, force_W=(0.0, 0.0, 0.0), push_at=DT
    ):
        self.clock, self.robot = clock, robot
        self.force_W = np.asarray(force_W, dtype=float)
        self.push_at = push_at
        self.switch_at = np.inf
        self.after: np.ndarray | None = None
        self.silent_after = False
        self.force_after_W: np.ndarray | None = None
        self.counter = 0
        self.rng = np.random.default_rng(0)

    def latest(self) -> WrenchReading | None:
        t = self.clock.now()
        switched = t >= self.switch_at
        if switched and self.silent_after:
            return None
        self.counter += 1
        if switched and self.after is not None:
            return WrenchReading(t=t, counter=self.counter, wrench_S=self.after.copy())
        force_W = self.force_W if t >= self.push_at else np.zeros(3)
        if switched and self.force_after_W is not None:
            force_W = self.force_after_W
        q = self.robot.q
        R_W_S = (T_W_base(q[:3]) @ T_B_ft_sensor(q[3:]))[:3, :3]
        f_S = R_W_S.T @ force_W
        human_S = np.concatenate([f_S, np.cross(T_S_HANDLE[:3, 3], f_S)])
        noise_S = self.rng.normal(0.0, [0.05] * 3 + [0.002] * 3)  # a live sensor's noise
        wrench_S = handle_weight_S(q, ROBOT.wrench) + human_S + noise_S
        return WrenchReading(t=t, counter=self.counter, wrench_S=wrench_S)


class RecordingRobot(KinematicRobot):
    """The kinematic stand-in, keeping every command."""

    def __init__(self, clock: SteppedClock):
        arm_q = np.array(ROBOT.ik.preferred_arm_q)
        q0 = np.r_[base_q_for_handle(np.array(DRY_RUN_HANDLE_XY_W), arm_q), arm_q]
        super().__init__(q0, DT, Q_MIN, Q_MAX, now=clock.now)
        self.commands: list[np.ndarray] = []

    def command(self, qdot: np.ndarray) -> None:
        super().command(qdot)
        self.commands.append(self.qd.copy())


def make_roles(
    clock: SteppedClock, force_W=(0.0, 0.0, 0.0), mocap_off_at=np.inf, push_at=DT
) -> Roles:
    robot = RecordingRobot(clock)
    wrench = FakeWrench(clock, robot, force_W, push_at)
    return Roles(FakeMocap(clock, mocap_off_at), wrench, robot, clock)


def run(roles: Roles, log_path: Path, duration_s: float = 1.0) -> LoopSummary:
    """Bias (at the clock's start, unloaded), reset at the measured pose, run the loop."""
    tick = ControlTick(ROBOT, SUBJECT, "transparent", URDF_PATH, T_W_M=IDENTITY)  # one world
    rest = [roles.wrench_source.latest() for _ in range(ROBOT.wrench.bias_samples)]
    tick.start(roles.robot.read(), rest, roles.clock.now())
    return run_loop(tick, roles, RunLog(log_path, LOG_COLUMNS), duration_s)


def assert_controlled_stop(robot: RecordingRobot) -> None:
    """Ends at rest, after a ramp within the acceleration limits (no velocity jump)."""
    commands = np.array(robot.commands)
    limits = ROBOT.limits
    qdd_max = np.r_[
        limits.base_acceleration,
        limits.base_acceleration,
        limits.base_yaw_acceleration,
        np.full(6, limits.arm_acceleration),
    ]
    assert robot.stopped
    np.testing.assert_array_equal(commands[-1], np.zeros(9))
    assert np.all(np.abs(np.diff(commands, axis=0)) <= qdd_max * DT * 1.0001)


def test_mocap_stale_holds_the_handle_where_it_is(tmp_path):
    clock = SteppedClock()
    roles = make_roles(clock, force_W=(15.0, 0.0, 0.0), mocap_off_at=SWITCH_S)
    summary = run(roles, tmp_path / "log.csv", duration_s=1.6)
    log = read_run_log(tmp_path / "log.csv")
    t, mode, ee_x = log["t"], log["mode"], log["ee_x"]
    stale_s = ROBOT.safety.mocap_stale_s
    assert set(mode[t < SWITCH_S]) == {"run"}
    hold = t > SWITCH_S + stale_s + 2 * DT
    assert set(mode[hold & (t < 1.0)]) == {"hold"}
    assert not log["fresh"][hold].any()
    assert ee_x[t < SWITCH_S][-1] - ee_x[0] > 0.01  # the 15 N push moved the handle …
    faded_in = hold & (t > SWITCH_S + stale_s + ROBOT.strategy.stiffness_ramp_s)  # bumpless …
    held = ee_x[faded_in & (t < 1.6)]
    assert held.max() - held.min() < 0.01  # … then the hold stops it within the spring's give
    assert summary.reason == "duration"  # a hold is not a stop: the run goes on


def test_mocap_stale_holds_when_the_clock_does_not_start_at_zero(tmp_path):
    clock = SteppedClock(start_s=1000.0)
    roles = make_roles(clock, mocap_off_at=1000.0 + SWITCH_S)
    run(roles, tmp_path / "log.csv")
    log = read_run_log(tmp_path / "log.csv")
    late = log["t"] > SWITCH_S + ROBOT.safety.mocap_stale_s + 2 * DT
    assert set(log["mode"][late & (log["t"] < 1.0)]) == {"hold"}


@pytest.mark.parametrize(
    ("corruption", "reason"),
    [
        ("silent", "ft_stale"),
        ("nan", "ft_stale"),  # rejected readings are missing readings
        ("out_of_range", "ft_fault"),
    ],
)
def test_ft_stale_or_bad_stops_the_robot(tmp_path, corruption, reason):
    clock = SteppedClock()
    roles = make_roles(clock, force_W=(20.0, 0.0, 0.0))
    wrench = roles.wrench_source
    wrench.switch_at = SWITCH_S
    if corruption == "silent":
        wrench.silent_after = True
    elif corruption == "nan":
        wrench.after = np.full(6, np.nan)
    else:
        wrench.after = np.array([2.0 * ROBOT.wrench.force_range, 0.0, 0.0, 0.0, 0.0, 0.0])
    summary = run(roles, tmp_path / "log.csv", duration_s=5.0)
    log = read_run_log(tmp_path / "log.csv")
    assert summary.reason.startswith(reason)
    assert log["t"][-1] < SWITCH_S + ROBOT.safety.ft_stale_s + 1.0  # well before 5 s
    assert log["mode"][-1] == "stop"
    assert set(log["mode"][log["t"] < SWITCH_S]) == {"run"}
    assert np.abs(roles.robot.commands).max() > 0.01  # the push moved it: a stop from motion
    assert_controlled_stop(roles.robot)


def test_force_above_the_cap_holds(tmp_path):
    clock = SteppedClock()
    roles = make_roles(clock, force_W=(10.0, 0.0, 0.0))
    roles.wrench_source.switch_at = SWITCH_S
    roles.wrench_source.force_after_W = np.array([1.2 * FORCE_CAP_N, 0.0, 0.0])
    summary = run(roles, tmp_path / "log.csv", duration_s=2.5)
    log = read_run_log(tmp_path / "log.csv")
    t, mode = log["t"], log["mode"]
    capped = (t > SWITCH_S + 0.1) & (t < 2.5)  # the wrench filter has risen past the cap
    assert set(mode[capped]) == {"hold"}
    assert "force_cap" in set(log["fault"][capped])
    assert summary.faults["force_cap"] > 0
    assert summary.reason == "duration"  # a hold, not a stop
    # the admittance renders the stiff hold spring once faded in (strategy.stiffness_ramp_s)
    # and once x_d, accelerating at most at limits.hand_acceleration, has settled: f / k_hold
    settled = (t > 2.2) & (t < 2.5)
    give = log["xd_x"][settled] - log["ref_x"][settled]
    expected = log["f_x"][settled] / ROBOT.safety.hold_stiffness
    np.testing.assert_allclose(give, expected, rtol=0.05)
    assert np.ptp(log["ref_x"][capped]) == 0.0  # the hold reference stays where it was taken


@pytest.mark.parametrize("where", ["wait", "tick"])
def test_ctrl_c_stops_under_control_and_closes_the_log_complete(tmp_path, where):
    bias_s = ROBOT.wrench.bias_samples * DT  # run_session biases on the stepped clock first
    interrupt_at = bias_s + SWITCH_S
    clock = SteppedClock(interrupt_at=interrupt_at if where == "wait" else None)
    roles = make_roles(clock, force_W=(20.0, 0.0, 0.0), push_at=bias_s + DT)
    if where == "tick":
        latest = roles.mocap.latest

        def interrupting_latest():
            if clock.now() >= interrupt_at and not getattr(clock, "interrupted", False):
                clock.interrupted = True
                raise KeyboardInterrupt
            return latest()

        roles.mocap.latest = interrupting_latest
    tick = ControlTick(ROBOT, SUBJECT, "transparent", URDF_PATH, T_W_M=IDENTITY)  # one world
    summary = run_session(tick, roles, tmp_path / "log.csv", {"test": where}, duration_s=5.0)
    log = read_run_log(tmp_path / "log.csv")
    meta = json.loads((tmp_path / "meta.json").read_text())
    assert summary.reason == "interrupted"
    assert summary.faults["interrupted"] == 1
    assert len(log) == summary.ticks  # every tick logged, the last line whole
    assert (tmp_path / "log.csv").read_bytes().endswith(b"\n")
    assert log["mode"][-1] == "stop"
    assert log["t"][-1] < SWITCH_S + 1.0
    assert meta["status"] == "finished"
    assert meta["summary"]["reason"] == "interrupted"
    assert np.abs(roles.robot.commands).max() > 0.01
    assert_controlled_stop(roles.robot)


def test_ticks_over_the_period_are_counted(tmp_path, monkeypatch):
    """Every 10th tick computes for 3 ms, longer than the 2 ms period: each is an overrun."""
    step, calls = ControlTick.step, [0]

    def slow_every_tenth(self, *args):
        calls[0] += 1
        if calls[0] % 10 == 0:
            time.sleep(0.003)
        return step(self, *args)

    monkeypatch.setattr(ControlTick, "step", slow_every_tenth)
    summary = run(make_roles(SteppedClock()), tmp_path / "log.csv", duration_s=0.2)
    # every slow tick counts; a busy machine may push some others over too
    assert calls[0] // 10 <= summary.overruns <= summary.ticks
    assert summary.tick_us_p99 > 3000.0
