"""Fault injection in the simulation: wrappers around the plant's roles.

See docs/architecture.md#stop-behaviours.

Each fault is a small wrapper around one of the plant's four roles (``mocap``,
``wrench_source``, ``robot``, ``clock``) that misbehaves inside a :class:`Window` of time,
anchored at the start of the trial (quiet stance) or at the person's loss of balance (the
plant's ``exit`` event). Every onset and end is logged as an ``inject:<fault>`` event in the
run log's ``fault`` column. The catalogue and the matrix that use them:
:mod:`balancebot.experiment.faults`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from balancebot.core.errors import DriverError
from balancebot.core.interfaces import (
    HumanSample,
    RobotState,
    WrenchReading,
)
from balancebot.robot.model import ARM, ROBOT_JOINTS, base_q_for_handle
from balancebot.sim.plant import Plant

EVENT_PREFIX = "inject:"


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
    arm_q = np.array(q[ARM])
    arm_q[joint] = ROBOT_JOINTS.q_min[ARM][joint] + margin_rad
    hand, _ = plant.person.hand_W()
    base_q = base_q_for_handle(np.array(hand[:2]), arm_q, float(q[2]))
    for j, value in zip(plant.robot_joints, [*base_q, *arm_q], strict=True):
        plant.client.resetJointState(plant.robot_id, j, float(value), 0.0)
