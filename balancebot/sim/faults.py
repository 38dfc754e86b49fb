"""Fault injection in the simulation, and the fault × strategy matrix (DESIGN §6).

Each fault is a small wrapper around one of the plant's four roles (``mocap``,
``wrench_source``, ``robot``, ``clock``) that misbehaves inside a :class:`Window` of time,
anchored at the start of the trial (quiet stance) or at the person's loss of balance (the
plant's ``exit`` event). Every onset and end is logged as an ``inject:<fault>`` event in the
run log's ``fault`` column. ``sigkill`` is different: a ``balancebot run --sim`` subprocess
killed mid-run, to measure what the crash-safe log kept.

Outcome of one cell (precedence in this order): ``fell`` (the person stepped, also in the
2 s after an early stop, the robot at rest), ``stopped`` (the loop ended before the trial
did), ``held`` (some ticks in mode hold, then recovered), ``recovered``, ``unresolved``
(neither recovered nor stepped by the trial timeout); ``killed`` for ``sigkill``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from balancebot.analysis.runlog import read_run_log
from balancebot.balance.feet import Pose2
from balancebot.control.strategies import STRATEGIES
from balancebot.errors import DriverError, UsageError
from balancebot.interfaces import (
    Clock,
    HumanSample,
    MocapSource,
    Robot,
    RobotState,
    WrenchReading,
    WrenchSource,
)
from balancebot.loop import ControlTick, LoopSummary, Roles
from balancebot.physics import GRAVITY_M_S2 as GRAVITY
from balancebot.profiles import RobotProfile, SubjectProfile
from balancebot.robot_model import URDF_PATH, base_q_for_handle
from balancebot.session import run_session
from balancebot.sim.campaign import (
    SIM_COLUMNS,
    TRIAL_TIMEOUT_S,
    CampaignConfig,
    TrialDriver,
    calibrate,
    population,
)
from balancebot.sim.executor import LocalPool, run_ordered
from balancebot.sim.person import PersonParams
from balancebot.sim.plant import Plant

EVENT_PREFIX = "inject:"
MOCAP_ROTATED_P = (1.0, 0.0, -1.0, 0.0)  # MVN world in the plant's: turned by π, 1 m off
MOCAP_HEADING_ERROR_RAD = math.radians(10.0)
ODOMETRY_DRIFT_RAD_S = math.radians(0.5)
PULL_ONSET_S, PULL_S, PULL_N = 2.0, 2.0, 60.0  # s of plant time, s, N upward
AFTER_STOP_S = 2.0  # s the person is simulated on after an early stop, the robot at rest
QUIET_ONSET_S = 1.7  # s of plant time: after the 0.4 s bias and the 1.2 s registration motion
ASSIST_DELAY_S = 0.1  # s after the person's loss of balance (``exit``)
FLUSH_PERIOD_S = 0.1  # s of loop time: the run log's flush bound (recording.RunLog)
TRUTH_FORCE_COLUMN = "true_force_N"
#: The handle's force on the person along the way they face [N] (the plant's truth): in a
#: forward fall a positive value pulls them further forward, outward.
TRUTH_FORCE_X_COLUMN = "true_force_x_N"


@dataclass(frozen=True)
class Window:
    """When a fault is active: ``delay_s`` after its anchor, for ``duration_s`` (inf = for
    good). ``start`` = trial start (plant time 0), ``exit`` = the person's loss of balance."""

    anchor: Literal["start", "exit"]
    delay_s: float
    duration_s: float = math.inf


class Injection:
    """The shared state of one injected fault: is it active now, and its log events."""

    def __init__(self, name: str, plant: Plant, window: Window):
        self.name, self._plant, self.window = name, plant, window
        self.events: list[str] = []
        self.onset_t: float | None = None  # plant time of the onset
        self._was_active = False

    def _anchor_t(self) -> float | None:
        if self.window.anchor == "start":
            return 0.0
        return next((e.t for e in self._plant.events if e.name == "exit"), None)

    def active(self) -> bool:
        """True inside the window; records the onset and end events on the transitions."""
        anchor = self._anchor_t()
        t = self._plant.t
        now = (
            anchor is not None
            and anchor + self.window.delay_s <= t + 1e-9
            and t < anchor + self.window.delay_s + self.window.duration_s - 1e-9
        )
        if now and not self._was_active:
            self.onset_t = t
            self.events.append(EVENT_PREFIX + self.name)
        elif self._was_active and not now:
            self.events.append(f"{EVENT_PREFIX}{self.name}:end")
        self._was_active = now
        return now

    @property
    def t(self) -> float:
        """The plant's time now [s]."""
        return self._plant.t

    def pop_events(self) -> str:
        text = ";".join(self.events)
        self.events.clear()
        return text


# -- mocap ------------------------------------------------------------------------------------


class DroppingMocap:
    """No sample reaches the loop while active (the samples are lost, not queued)."""

    def __init__(self, inner, injection: Injection):
        self._inner, self._injection = inner, injection

    def latest(self) -> HumanSample | None:
        sample = self._inner.latest()
        return None if self._injection.active() else sample


class LaggingMocap:
    """While active each sample arrives ``latency_s`` + U(0, ``jitter_s``) late; a sample
    overtaken by a newer one is dropped, as the receiver drops stale counters."""

    def __init__(self, inner, injection: Injection, latency_s: float, jitter_s: float, seed: int):
        self._inner, self._injection = inner, injection
        self._latency_s, self._jitter_s = latency_s, jitter_s
        self._rng = np.random.default_rng(seed)
        self._queue: list[tuple[float, HumanSample]] = []
        self._delivered = -1

    def latest(self) -> HumanSample | None:
        now = self._injection.t
        sample = self._inner.latest()
        if sample is not None:
            delay = 0.0
            if self._injection.active():
                delay = self._latency_s + self._rng.uniform(0.0, self._jitter_s)
            self._queue.append((now + delay, sample))
        due = [s for t, s in self._queue if t <= now + 1e-9]
        self._queue = [(t, s) for t, s in self._queue if t > now + 1e-9]
        due = [s for s in due if s.counter > self._delivered]
        if not due:
            return None
        newest = max(due, key=lambda s: s.counter)
        self._delivered = newest.counter
        return dataclasses.replace(newest, t=now)  # stamped on arrival, like the receiver


class RestartingMocap:
    """The MVN stream restarts: silent while active, then the sample counter starts from 0."""

    def __init__(self, inner, injection: Injection):
        self._inner, self._injection = inner, injection
        self._offset: int | None = None

    def latest(self) -> HumanSample | None:
        sample = self._inner.latest()
        if self._injection.active() or sample is None:
            return None
        if self._injection.onset_t is None:
            return sample
        if self._offset is None:
            self._offset = sample.counter
        return dataclasses.replace(sample, counter=sample.counter - self._offset)


class ScriptedMocap:
    """While active the suit reports a scripted CoM ground path (x, y) in M instead of the
    person's (height and velocity kept): the loop sees a fall the person does not make."""

    def __init__(self, inner, injection: Injection, path: Callable[[float], tuple[float, float]]):
        self._inner, self._injection, self._path = inner, injection, path

    def latest(self) -> HumanSample | None:
        sample = self._inner.latest()
        if sample is None or not self._injection.active():
            return sample
        x, y = self._path(self._injection.t - (self._injection.onset_t or 0.0))
        com = sample.com_W.copy()
        com[0], com[1] = x, y
        return dataclasses.replace(sample, com_W=com, com_vel_W=None)


def reexit_path(dz_F: np.ndarray) -> Callable[[float], tuple[float, float]]:
    """CoM ground path [m] in F from the onset τ [s]: 2 cm beyond the front DZ edge for 0.6 s,
    back to the DZ centre in 0.15 s, then within 0.1 s 2 cm behind the back edge (inside the
    stiffness ramp-out), held there."""
    front, back = float(np.max(dz_F[:, 0])), float(np.min(dz_F[:, 0]))
    centre = 0.5 * (front + back)
    knots = ((0.0, front + 0.02), (0.6, front + 0.02), (0.75, centre), (0.85, back - 0.02))

    def path(tau: float) -> tuple[float, float]:
        times, xs = zip(*knots, strict=True)
        return float(np.interp(tau, times, xs)), 0.0

    return path


# -- F/T --------------------------------------------------------------------------------------


class CorruptWrench:
    """While active: ``dropout`` returns nothing, ``nan`` NaN readings, ``spike`` one reading
    ``spike_N`` beyond the range on f_x (onset tick only), ``stuck`` the onset reading again and
    again with the counter still counting."""

    def __init__(
        self,
        inner,
        injection: Injection,
        kind: Literal["dropout", "nan", "spike", "stuck"],
        spike_N: float = 0.0,
    ):
        self._inner, self._injection, self._kind = inner, injection, kind
        self._spike_N = spike_N
        self._stuck: np.ndarray | None = None
        self._spiked = False

    def latest(self) -> WrenchReading | None:
        reading = self._inner.latest()
        if reading is None or not self._injection.active():
            return reading
        if self._kind == "dropout":
            return None
        if self._kind == "nan":
            return dataclasses.replace(reading, wrench_S=np.full(6, np.nan))
        if self._kind == "spike":
            if self._spiked:
                return reading
            self._spiked = True
            wrench = reading.wrench_S.copy()
            wrench[0] += self._spike_N
            return dataclasses.replace(reading, wrench_S=wrench)
        if self._stuck is None:
            self._stuck = reading.wrench_S.copy()
        return dataclasses.replace(reading, wrench_S=self._stuck.copy())


# -- robot and clock --------------------------------------------------------------------------


class RecordingRobot:
    """Forwards to the plant's robot and keeps every command with its plant time (for the
    deceleration and rest checks); with an injection, ``command`` raises
    :class:`DriverError` at its onset."""

    def __init__(self, inner, plant: Plant, injection: Injection | None = None):
        self._inner, self._plant, self._injection = inner, plant, injection
        self.commands: list[np.ndarray] = []
        self.times: list[float] = []
        self.stop_calls = 0

    def read(self) -> RobotState:
        return self._inner.read()

    def command(self, qdot: np.ndarray) -> None:
        if self._injection is not None and self._injection.active():
            raise DriverError("injected: robot command failed (connection lost)")
        self._inner.command(qdot)
        self.commands.append(np.array(qdot, dtype=float))
        self.times.append(self._plant.t)

    def stop(self) -> None:
        self.stop_calls += 1
        self._inner.stop()


class DriftingOdometry:
    """The base's odometry turns at ``rate_rad_s`` about its origin from the trial start: the
    reported base pose is rotated by δ = rate·t, and base rates commanded in the drifted frame
    are rotated back by δ before they reach the base."""

    def __init__(self, inner, injection: Injection, rate_rad_s: float):
        self._inner, self._injection, self._rate = inner, injection, rate_rad_s

    def _delta(self) -> float:
        return self._rate * self._injection.t if self._injection.active() else 0.0

    def read(self) -> RobotState:
        state = self._inner.read()
        d = self._delta()
        c, s = math.cos(d), math.sin(d)
        q, qd = state.q.copy(), state.qd.copy()
        q[0], q[1], q[2] = c * q[0] - s * q[1], s * q[0] + c * q[1], q[2] + d
        qd[0], qd[1] = c * qd[0] - s * qd[1], s * qd[0] + c * qd[1]
        return dataclasses.replace(state, q=q, qd=qd)

    def command(self, qdot: np.ndarray) -> None:
        d = -self._delta()
        c, s = math.cos(d), math.sin(d)
        rates = np.array(qdot, dtype=float)
        rates[0], rates[1] = c * qdot[0] - s * qdot[1], s * qdot[0] + c * qdot[1]
        self._inner.command(rates)

    def stop(self) -> None:
        self._inner.stop()


class InterruptingClock:
    """Raises KeyboardInterrupt from ``wait`` once, at the onset (Ctrl-C in the loop)."""

    def __init__(self, inner, injection: Injection):
        self._inner, self._injection = inner, injection
        self._fired = False

    def now(self) -> float:
        return self._inner.now()

    def wait(self) -> None:
        self._inner.wait()
        if not self._fired and self._injection.active():
            self._fired = True
            raise KeyboardInterrupt


def start_near_limit(plant: Plant, joint: int, margin_rad: float) -> None:
    """Put arm ``joint`` (0-5) ``margin_rad`` inside its lower limit, the base moved so the
    handle stays in the person's hand (a point grip: the handle's roll does not matter)."""
    q, _ = plant.joint_state_P()
    arm_q = np.array(q[3:])
    lower = plant.client.getJointInfo(plant.robot_id, plant.robot_joints[3 + joint])[8]
    arm_q[joint] = lower + margin_rad
    hand, _ = plant.person.hand_W()
    base_q = base_q_for_handle(np.array(hand[:2]), arm_q, float(q[2]))
    for j, value in zip(plant.robot_joints, [*base_q, *arm_q], strict=True):
        plant.client.resetJointState(plant.robot_id, j, float(value), 0.0)


# -- the catalogue ----------------------------------------------------------------------------


@dataclass(frozen=True)
class FaultSpec:
    """One fault of the matrix: which role misbehaves, how, and when."""

    name: str
    role: Literal[
        "none", "mocap", "wrench", "robot", "clock", "start", "process", "world", "person"
    ]
    kind: str
    window: Window
    expect: str  # DESIGN §6: the behaviour the fault must produce
    description: str


def _quiet(duration_s: float = math.inf) -> Window:
    return Window("start", QUIET_ONSET_S, duration_s)


def _assist(duration_s: float = math.inf) -> Window:
    return Window("exit", ASSIST_DELAY_S, duration_s)


FAULTS: dict[str, FaultSpec] = {
    f.name: f
    for f in (
        FaultSpec("none", "none", "", _quiet(0.0), "recovered", "no fault (the baseline)"),
        FaultSpec(
            "mocap_dropout_short_quiet", "mocap", "dropout", _quiet(0.05), "recovered",
            "mocap silent 0.05 s in quiet stance (below mocap_stale_s)",
        ),
        FaultSpec(
            "mocap_dropout_short_assist", "mocap", "dropout", _assist(0.05), "recovered",
            "mocap silent 0.05 s while assisting",
        ),
        FaultSpec(
            "mocap_dropout_long_quiet", "mocap", "dropout", _quiet(1.0), "held",
            "mocap silent 1 s in quiet stance",
        ),
        FaultSpec(
            "mocap_dropout_long_assist", "mocap", "dropout", _assist(1.0), "held",
            "mocap silent 1 s while assisting",
        ),
        FaultSpec(
            "mocap_latency", "mocap", "latency", _quiet(), "recovered",
            "every sample 0.06 s + U(0, 0.03) s late from quiet stance on",
        ),
        FaultSpec(
            "mocap_restart", "mocap", "restart", _assist(0.3), "held",
            "MVN restarts while assisting: 0.3 s silent, then the counter from 0",
        ),
        FaultSpec(
            "ft_dropout", "wrench", "dropout", _assist(), "stopped",
            "F/T silent from 0.1 s after the loss of balance",
        ),
        FaultSpec(
            "ft_spike", "wrench", "spike", _assist(), "stopped",
            "one F/T reading 2 × force_range beyond the range on f_x",
        ),
        FaultSpec(
            "ft_nan", "wrench", "nan", _assist(0.05), "stopped",
            "F/T readings NaN for 0.05 s while assisting",
        ),
        FaultSpec(
            "ft_stuck", "wrench", "stuck", _assist(), "stopped",
            "F/T repeats one reading (counter still counting) while assisting",
        ),
        FaultSpec(
            "robot_command_failure", "robot", "raise", _assist(), "stopped",
            "robot.command raises DriverError while assisting",
        ),
        FaultSpec(
            "joint_near_limit", "start", "wrist_3", Window("start", 0.0), "recovered",
            "wrist_3 starts 0.05 rad inside its lower limit",
        ),
        FaultSpec(
            "ctrl_c", "clock", "interrupt", _assist(), "stopped",
            "KeyboardInterrupt from the clock's wait while assisting",
        ),
        FaultSpec(
            "sigkill", "process", "sigkill", Window("start", 3.0), "killed",
            "balancebot run --sim SIGKILLed after 3 s of loop time",
        ),
        FaultSpec(
            "mocap_frame_rotated", "world", "rotated", _quiet(0.0), "recovered",
            "the MVN world turned by π and offset by 1 m from the person's",
        ),
        FaultSpec(
            "mocap_heading_error", "world", "heading", _quiet(0.0), "recovered",
            "the MVN heading reset 10° off the person's",
        ),
        FaultSpec(
            "odometry_drift", "robot", "drift", Window("start", 0.0), "recovered",
            f"the base odometry turns {math.degrees(ODOMETRY_DRIFT_RAD_S):g}°/s from the start",
        ),
        FaultSpec(
            "release_after_pull", "person", "pull", Window("start", PULL_ONSET_S, PULL_S),
            "at_rest",
            f"the person pulls the handle up with {PULL_N:g} N for {PULL_S:g} s, then lets go",
        ),
        FaultSpec(
            "reexit_other_edge", "mocap", "script", _assist(3.0), "recovered",
            "the suit reports a forward exit, re-entry and a backward exit within the ramp",
        ),
    )
}  # fmt: skip
DEFAULT_STRATEGIES = ("fsa", "mba", "hwa")
NEAR_LIMIT_JOINT = 5  # wrist_3
NEAR_LIMIT_MARGIN_RAD = 0.05
MOCAP_LATENCY_S, MOCAP_JITTER_S = 0.06, 0.03


def parse_faults(text: str | None) -> tuple[str, ...]:
    """Names from a comma-separated list (None or "all" = every fault); UsageError if unknown."""
    if text is None or text.strip().lower() == "all":
        return tuple(FAULTS)
    names = tuple(n.strip().lower() for n in text.split(",") if n.strip())
    unknown = [n for n in names if n not in FAULTS]
    if unknown or not names:
        raise UsageError(
            f"unknown fault {unknown[0] if unknown else text!r}: choose from {', '.join(FAULTS)}"
        )
    return names


# -- one cell ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class CellResult:
    """One fault × strategy cell of the matrix."""

    fault: str
    strategy: str
    expected: str  # the outcome DESIGN §6 asks for
    outcome: str
    reason: str  # how the loop ended
    peak_force_pct_bw: float  # true hand force, % of body weight
    rows_expected: int  # ticks the loop ran (its duration at the control rate)
    rows_logged: int
    rows_lost: int
    injected_t_s: float | None  # log time of the first inject event (sigkill: of the kill)
    hold_s: float  # time in mode hold [s]
    controlled_stop: bool | None  # commands ramped to rest within the limits (None: no stop)
    stop_calls: int  # robot.stop() calls
    joint_margin_min_rad: float  # smallest distance of an arm joint to its limit
    flush_bound_rows: int  # rows in the flush period (sigkill: lost rows must stay below)
    log: str
    outward_N: float = 0.0  # largest force the setpoint rendered outward of the DZ [N]
    rest_after_release_s: float | None = None  # release → robot at rest (person faults)


class _FaultTrials(TrialDriver):
    """A trial driver whose log rows also carry the true hand force and the inject events.

    For the ``person`` faults (the scripted pull) no trial starts: the person stands quietly;
    while the injection is active the handle carries the pull alone (the hand's coupling
    replaced by a PULL_N upward force on the grip), then it is let go; done 2 s after."""

    def __init__(self, plant: Plant, injection: Injection | None, spec: FaultSpec):
        self._pulling = spec.role == "person"
        if self._pulling:
            self.plant, self._ended_at, self._n_events = plant, None, 0
        else:
            super().__init__(plant, +1)
        self._injection = injection
        self.released_t: float | None = None  # plant time the hand let go

    def done(self) -> bool:
        if self._pulling:
            return self.released_t is not None and self.plant.t >= self.released_t + 2.0
        return super().done()

    def extra(self) -> tuple[list[object], str]:
        values, event = super().extra()
        force = self.plant.hand_force_W
        values += [math.hypot(*force), force[0]]  # TRUTH_FORCE_COLUMN, TRUTH_FORCE_X_COLUMN
        if self._injection is not None:
            active = self._injection.active()  # onset and end events on time
            if self._pulling:
                self._pull(active)
            event = ";".join(filter(None, (event, self._injection.pop_events())))
        return values, event

    def _pull(self, active: bool) -> None:
        """While active the hand's force on the handle is the scripted load alone; then let go."""
        plant = self.plant
        if active:
            if plant.grip_held:
                plant.release_grip()
            plant.handle_load_W = (0.0, 0.0, PULL_N)
        elif plant.handle_load_W != (0.0, 0.0, 0.0):
            plant.handle_load_W = (0.0, 0.0, 0.0)
            self.released_t = plant.t


def fault_roles(
    plant: Plant, spec: FaultSpec, injection: Injection | None, seed: int, dz_F: np.ndarray
) -> tuple[Roles, RecordingRobot]:
    """The plant's roles with ``spec``'s wrapper in place (the robot always recorded)."""
    mocap: MocapSource = plant.mocap
    wrench: WrenchSource = plant.wrench_source
    clock: Clock = plant.clock
    inner_robot: Robot = plant.robot
    if injection is not None and spec.role == "robot" and spec.kind == "drift":
        inner_robot = DriftingOdometry(plant.robot, injection, ODOMETRY_DRIFT_RAD_S)
    failing = injection if spec.role == "robot" and spec.kind == "raise" else None
    robot = RecordingRobot(inner_robot, plant, failing)
    if injection is not None:
        if spec.role == "mocap" and spec.kind == "script":
            mocap = ScriptedMocap(mocap, injection, reexit_path(dz_F))
        elif spec.role == "mocap" and spec.kind == "dropout":
            mocap = DroppingMocap(mocap, injection)
        elif spec.role == "mocap" and spec.kind == "latency":
            mocap = LaggingMocap(mocap, injection, MOCAP_LATENCY_S, MOCAP_JITTER_S, seed)
        elif spec.role == "mocap":
            mocap = RestartingMocap(mocap, injection)
        elif spec.role == "wrench":
            spike_N = 2.0 * plant.profile.wrench.force_range
            wrench = CorruptWrench(wrench, injection, spec.kind, spike_N)  # type: ignore[arg-type]
        elif spec.role == "clock":
            clock = InterruptingClock(clock, injection)
    return Roles(mocap, wrench, robot, clock), robot


def _qdd_max(robot: RobotProfile) -> np.ndarray:
    lim = robot.limits
    return np.r_[
        lim.base_acceleration,
        lim.base_acceleration,
        lim.base_yaw_acceleration,
        np.full(6, lim.arm_acceleration),
    ]


def controlled_stop(commands: Sequence[np.ndarray], robot: RobotProfile) -> bool:
    """The commands end at rest and never change faster than the acceleration limits."""
    if not commands:
        return True
    q = np.array(commands)
    steps_ok = np.all(np.abs(np.diff(q, axis=0)) <= _qdd_max(robot) * robot.control.dt * 1.0001)
    return bool(steps_ok and not q[-1].any())


def _settle_after_stop(plant: Plant, seconds: float) -> None:
    """The person goes on with the robot commanded to rest (it decelerates in the plant)."""
    for _ in range(round(seconds / plant.control_dt)):
        plant.robot.command(np.zeros(9))
        plant.clock.wait()


def _outcome(plant: Plant, summary: LoopSummary, hold_ticks: int) -> str:
    if any(e.name == "step" for e in plant.events):
        return "fell"
    if summary.reason not in ("done", "duration"):
        return "stopped"
    if plant.behaviour.outcome == "recovered":
        return "held" if hold_ticks else "recovered"
    return "unresolved"


def run_cell(
    robot: RobotProfile,
    person: PersonParams,
    subject: SubjectProfile,
    strategy: str,
    fault: str,
    log_path: Path,
    seed: int = 0,
    T_W_M: Pose2 | None = None,
) -> CellResult:
    """One forward trial of ``subject`` under ``fault`` (not ``sigkill``), logged to
    ``log_path``. ``T_W_M`` given skips the registration and takes that transform as known
    (e.g. the identity: the two worlds assumed one, as before registration existed)."""
    spec = FAULTS[fault]
    if spec.role == "process":
        raise UsageError("sigkill runs a subprocess: use sigkill_cell()")
    plant = Plant(robot, subject, person, seed=seed, mocap_world_P=_mocap_world(spec))
    try:
        passive = spec.role in ("none", "start", "world")
        injection = None if passive else Injection(fault, plant, spec.window)
        if spec.role == "start":
            start_near_limit(plant, NEAR_LIMIT_JOINT, NEAR_LIMIT_MARGIN_RAD)
        dz_F = subject.dz.polygon_F if subject.dz is not None else np.zeros((0, 2))
        roles, recorder = fault_roles(plant, spec, injection, seed, dz_F)
        tick = ControlTick(robot, subject, strategy, URDF_PATH, T_W_M=T_W_M)
        trials = _FaultTrials(plant, injection, spec)
        meta = {"fault": fault, "strategy": strategy, "subject": subject.id, "seed": seed}
        summary = run_session(
            tick, roles, log_path, meta, TRIAL_TIMEOUT_S,
            done=trials.done, extra=trials.extra,
            extra_columns=(*SIM_COLUMNS, TRUTH_FORCE_COLUMN, TRUTH_FORCE_X_COLUMN),
        )  # fmt: skip
        stopped_early = summary.reason not in ("done", "duration")
        if stopped_early:
            _settle_after_stop(plant, AFTER_STOP_S)
        log = read_run_log(log_path)
        dt = robot.control.dt
        rows_expected = round(summary.duration_s / dt) + 1
        holds = int(np.count_nonzero(log["mode"] == "hold"))
        injected = [i for i, f in enumerate(log["fault"]) if EVENT_PREFIX + fault in f]
        limits = np.array(
            [plant.client.getJointInfo(plant.robot_id, j)[9] for j in plant.robot_joints[3:]]
        )
        arm_q = np.column_stack([log[f"q{i}"] for i in range(1, 7)])
        assist = log["f_assist"][np.isfinite(log["f_assist"])]
        rest_s = _rest_after(recorder, trials.released_t, robot.safety.rest_speed)
        outcome = _outcome(plant, summary, holds)
        if spec.expect == "at_rest":
            outcome = (
                "at_rest"
                if rest_s is not None and rest_s <= robot.safety.stop_time_s
                else ("moving")
            )
        return CellResult(
            fault=fault,
            strategy=strategy,
            expected=spec.expect,
            outcome=outcome,
            reason=summary.reason,
            peak_force_pct_bw=float(
                100.0 * np.nanmax(log[TRUTH_FORCE_COLUMN]) / (subject.mass * GRAVITY)
            ),
            rows_expected=rows_expected,
            rows_logged=len(log),
            rows_lost=rows_expected - len(log),
            injected_t_s=float(log["t"][injected[0]]) if injected else None,
            hold_s=holds * dt,
            controlled_stop=controlled_stop(recorder.commands, robot) if stopped_early else None,
            stop_calls=recorder.stop_calls,
            joint_margin_min_rad=float(np.min(limits - np.abs(arm_q))),
            flush_bound_rows=round(FLUSH_PERIOD_S / dt),
            log=str(log_path),
            outward_N=float(max(0.0, -np.min(assist))) if len(assist) else 0.0,
            rest_after_release_s=rest_s,
        )
    finally:
        plant.close()


def _mocap_world(spec: FaultSpec) -> Pose2:
    """Where the MVN world lies in the plant's world for this fault (default: the person's)."""
    if spec.kind == "rotated":
        return MOCAP_ROTATED_P
    if spec.kind == "heading":
        return (0.0, 0.0, math.cos(MOCAP_HEADING_ERROR_RAD), math.sin(MOCAP_HEADING_ERROR_RAD))
    return (0.0, 0.0, 1.0, 0.0)


def _rest_after(
    recorder: RecordingRobot, t_release: float | None, rest_speed: float
) -> float | None:
    """Seconds from ``t_release`` until the commands stay below ``rest_speed`` (None: never,
    or no release)."""
    if t_release is None or not recorder.commands:
        return None
    times = np.array(recorder.times)
    moving = np.max(np.abs(np.array(recorder.commands)), axis=1) >= rest_speed
    after = times >= t_release
    if not after.any():
        return None
    last_moving = np.flatnonzero(moving & after)
    if len(last_moving) == 0:
        return 0.0
    i = last_moving[-1]
    return None if i + 1 >= len(times) else float(times[i + 1] - t_release)


# -- SIGKILL ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class KillMeasurement:
    """What a SIGKILLed ``run --sim`` left behind, and how its log was being flushed."""

    rows_logged: int
    complete_lines: bool  # every terminated line has the header's number of cells
    contiguous: bool  # no tick missing between the first and the last row
    last_t_s: float  # loop time of the last row kept
    flush_step_max_s: float  # largest loop-time step between two flushes seen before the kill
    flush_wall_max_s: float  # largest wall-time gap between two flushes seen before the kill
    tick_s: float  # loop period seen in the log [s]
    rtf: float  # loop time / wall time while it ran
    rows_lost_est: int  # ticks computed after the last flush, from the kill instant × rtf
    meta_status: str  # meta.json's status after the kill
    torn_tail_bytes: int = 0  # an unterminated last line: a write the kill cut at a page


def _last_t(path: Path) -> float | None:
    """Loop time of the last complete row of a growing log (None before the first row)."""
    with open(path, "rb") as f:
        size = f.seek(0, os.SEEK_END)
        f.seek(max(0, size - 8192))
        lines = f.read().split(b"\n")[:-1]  # the text after the last \n is incomplete
    if len(lines) < 2 or lines[-1].startswith(b"t,"):
        return None
    return float(lines[-1].split(b",", 1)[0])


def balancebot_command(*args: str) -> list[str]:
    """The ``balancebot`` console entry point run by this interpreter."""
    return [sys.executable, "-c", "from balancebot.cli import main; main()", *args]


def sigkill_run(
    out_dir: Path,
    strategy: str,
    kill_at_s: float = 3.0,
    kill_delay_frac: float = 0.5,
    seed: int = 0,
    timeout_s: float = 120.0,
) -> KillMeasurement:
    """Start ``balancebot run --sim --duration 20``, watch its log's flushes, SIGKILL it
    ``kill_delay_frac`` of the median wall time between flushes after the first flush past
    ``kill_at_s`` of loop time (mid-way between two flushes, whatever the machine's speed)."""
    out_dir = Path(out_dir)
    log_path = out_dir / "log.csv"
    args = ("run", "--sim", "--strategy", strategy, "--duration", "20", "--seed", str(seed))
    proc = subprocess.Popen(
        balancebot_command(*args, "--out", str(out_dir)),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    stderr = proc.stderr
    assert stderr is not None  # a pipe: stderr=PIPE
    flushes: list[tuple[float, float]] = []  # (wall, loop time of the last row)
    size = -1
    deadline = time.monotonic() + timeout_s
    try:
        while True:
            if proc.poll() is not None:
                raise DriverError(
                    f"balancebot run --sim ended before the kill: {stderr.read().decode()}"
                )
            if time.monotonic() > deadline:
                raise DriverError(f"no log past {kill_at_s} s within {timeout_s} s")
            if log_path.exists() and log_path.stat().st_size != size:
                size = log_path.stat().st_size
                t = _last_t(log_path)
                if t is not None:
                    flushes.append((time.monotonic(), t))
                    if t >= kill_at_s:
                        break
            time.sleep(0.0005)
        wall = [w for w, _ in flushes]
        time.sleep(kill_delay_frac * float(np.median(np.diff(wall))) if len(wall) > 2 else 0.0)
        kill_wall = time.monotonic()
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        stderr.close()
    return _measure_kill(out_dir, flushes, kill_wall)


def _measure_kill(
    out_dir: Path, flushes: list[tuple[float, float]], kill_wall: float
) -> KillMeasurement:
    lines = (out_dir / "log.csv").read_bytes()
    rows = lines.split(b"\n")
    torn_tail_bytes = len(rows[-1])  # a write the kill interrupted (the reader leaves it out)
    rows = rows[:-1]
    width = rows[0].count(b",")
    complete = all(r.count(b",") == width for r in rows)
    ts = np.array([float(r.split(b",", 1)[0]) for r in rows[1:]])
    dt_s = float(np.median(np.diff(ts)))
    contiguous = bool(np.allclose(np.diff(ts), dt_s, atol=1e-6))
    wall, loop = np.array(flushes).T
    rtf = float((loop[-1] - loop[0]) / (wall[-1] - wall[0]))
    lost_s = max(0.0, loop[-1] + (kill_wall - wall[-1]) * rtf - ts[-1])
    meta = json.loads((out_dir / "meta.json").read_text(encoding="utf-8"))
    return KillMeasurement(
        rows_logged=len(ts),
        complete_lines=complete,
        contiguous=contiguous,
        last_t_s=float(ts[-1]),
        flush_step_max_s=float(np.max(np.diff(loop))),
        flush_wall_max_s=float(np.max(np.diff(wall))),
        tick_s=dt_s,
        rtf=rtf,
        rows_lost_est=round(lost_s / dt_s),
        meta_status=str(meta.get("status")),
        torn_tail_bytes=torn_tail_bytes,
    )


def sigkill_cell(strategy: str, out_dir: Path, seed: int = 0) -> CellResult:
    """The ``sigkill`` cell: rows lost against the flush bound (the robot profile's rate)."""
    m = sigkill_run(out_dir, strategy, seed=seed)
    return CellResult(
        fault="sigkill",
        strategy=strategy,
        expected=FAULTS["sigkill"].expect,
        outcome="killed" if m.complete_lines and m.meta_status == "running" else "corrupt log",
        reason="SIGKILL",
        peak_force_pct_bw=math.nan,
        rows_expected=m.rows_logged + m.rows_lost_est,
        rows_logged=m.rows_logged,
        rows_lost=m.rows_lost_est,
        injected_t_s=m.last_t_s + m.rows_lost_est * m.tick_s,
        hold_s=0.0,
        controlled_stop=None,
        stop_calls=0,
        joint_margin_min_rad=math.nan,
        flush_bound_rows=round(FLUSH_PERIOD_S / m.tick_s),
        log=str(out_dir / "log.csv"),
    )


# -- the matrix -------------------------------------------------------------------------------


@dataclass(frozen=True)
class MatrixConfig:
    faults: tuple[str, ...] = tuple(FAULTS)
    strategies: tuple[str, ...] = DEFAULT_STRATEGIES
    seed: int = 0
    workers: int = 2

    def __post_init__(self) -> None:
        unknown = [s for s in self.strategies if s not in STRATEGIES]
        if unknown or not self.strategies:
            raise UsageError(
                f"unknown strategy {unknown[0] if unknown else ''!r}: "
                f"choose from {', '.join(STRATEGIES)}"
            )
        if self.workers < 1:
            raise UsageError("--workers must be at least 1")
        parse_faults(",".join(self.faults))


def first_subject(robot: RobotProfile, seed: int) -> tuple[PersonParams, SubjectProfile]:
    """The campaign's first virtual subject (a woman), calibrated: its person and profile."""
    vs = population(CampaignConfig(subjects=2, trials=1, seed=seed))[0]
    return vs.person, calibrate(vs, robot, seed=seed + 1000)


def _cell_task(args: tuple) -> CellResult:
    robot, person, subject, strategy, fault, out_dir, seed = args
    if fault == "sigkill":
        return sigkill_cell(strategy, out_dir / f"sigkill_{strategy}", seed)
    return run_cell(
        robot, person, subject, strategy, fault, out_dir / f"{fault}_{strategy}.csv", seed
    )


def run_cells(
    robot: RobotProfile,
    person: PersonParams,
    subject: SubjectProfile,
    cells: Sequence[tuple[str, str]],
    logs_dir: Path,
    seed: int = 0,
    workers: int = 2,
    progress: Callable[[int, int], None] = lambda done, total: None,
) -> list[CellResult]:
    """The (fault, strategy) ``cells`` in parallel on ``workers`` local processes (the cells
    write their logs to ``logs_dir``), results in order."""
    logs_dir = Path(logs_dir)
    logs_dir.mkdir(parents=True, exist_ok=True)
    tasks = [(robot, person, subject, s, f, logs_dir, seed) for f, s in cells]
    with LocalPool(workers) as pool:
        return run_ordered(pool, _cell_task, tasks, progress)


def run_matrix(
    config: MatrixConfig,
    robot: RobotProfile,
    out_dir: Path | None = None,
    progress: Callable[[int, int], None] = lambda done, total: None,
) -> list[CellResult]:
    """Every fault × strategy cell, one forward trial of one subject each; the logs go to
    ``out_dir/logs`` (a temporary directory, deleted after, when ``out_dir`` is None)."""
    person, subject = first_subject(robot, config.seed)
    cells = [(f, s) for f in config.faults for s in config.strategies]
    with tempfile.TemporaryDirectory() as tmp:
        logs = Path(out_dir) / "logs" if out_dir is not None else Path(tmp)
        return run_cells(robot, person, subject, cells, logs, config.seed, config.workers, progress)
