"""Run the control loop: tick after tick until the duration, the session's end or a stop,
always ending with the robot at rest and the run log closed (docs/architecture.md#one-tick).

The tick's computation is :class:`balancebot.runtime.loop.ControlTick`; the row it logs,
:func:`balancebot.runtime.tick_log.log_row`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np

from balancebot.core.errors import BalancebotError
from balancebot.core.interfaces import Clock, MocapSource, Robot, RobotState, WrenchSource
from balancebot.core.outcomes import Fault, Mode, Note, StopReason
from balancebot.runtime.loop import ControlTick, TickResult
from balancebot.runtime.recording import RunLog
from balancebot.runtime.tick_log import log_row

_OVERRIDING = (StopReason.DRIVER, StopReason.CRASHED)


@dataclass
class LoopSummary:
    """How a loop run ended: ``stop`` (None while it runs), the fault that stopped it, and in
    ``detail`` the evidence in words (the fault's note, the driver's or the exception's
    message)."""

    ticks: int = 0
    duration_s: float = 0.0
    stop: StopReason | None = None
    stopped_by: Fault | None = None
    detail: str = ""
    faults: dict[Fault, int] = field(default_factory=dict)
    tick_us_median: float = 0.0
    tick_us_p99: float = 0.0
    overruns: int = 0  # ticks whose computation took longer than the control period

    @property
    def reason(self) -> str:
        """Why the run ended, in words: ``duration``, ``done``, ``interrupted``, ``ft_stale``,
        ``ik: …``, ``registration: …``, ``driver: …`` (the console's and meta.json's)."""
        return self.detail or ("" if self.stop is None else str(self.stop))

    def as_json(self) -> dict[str, object]:
        return {**asdict(self), "reason": self.reason}

    def end(self, stop: StopReason, detail: str = "", by: Fault | None = None) -> None:
        """Record why the run ends: the first reason stands, but a driver's error or a crash
        replaces any, and anything replaces "not started"."""
        if self.stop in (None, StopReason.NOT_STARTED) or stop in _OVERRIDING:
            self.stop, self.detail, self.stopped_by = stop, detail, by

    def count(self, fault: Fault) -> None:
        self.faults[fault] = self.faults.get(fault, 0) + 1


#: Called after every tick with the loop time [s], the tick's result and the robot state.
Observer = Callable[[float, TickResult, RobotState], None]
#: Called after every tick: the values of the session's extra log columns, in their order, and
#: the events of this tick to note in the ``fault`` column ("" for none).
Extra = Callable[[], tuple[list[object], str]]


@dataclass(frozen=True)
class Roles:
    """The four objects the loop talks to (hardware drivers, emulators or the plant)."""

    mocap: MocapSource
    wrench_source: WrenchSource
    robot: Robot
    clock: Clock


def run_loop(
    tick: ControlTick,
    roles: Roles,
    log: RunLog,
    duration_s: float,
    done: Callable[[], bool] | None = None,
    extra: Extra | None = None,
    observe: Observer | None = None,
    between_ticks: Callable[[], None] | None = None,
) -> LoopSummary:
    """Run ticks until ``duration_s``, ``done()`` or a stop; always ends with the robot at rest.

    ``observe(t, result, state)`` is called after every tick (e.g. a live view that decimates
    itself); ``extra()`` adds the values of the log's columns beyond LOG_COLUMNS;
    ``between_ticks()`` runs after the command is sent and the row logged, before the wait
    (housekeeping such as a garbage collection, kept out of the tick's computation).

    Ctrl-C and driver errors start a controlled stop; the loop keeps ticking until the safety
    filter reports rest, then ``robot.stop()`` is called on every path.
    """
    mocap, wrench_source, robot, clock = roles.mocap, roles.wrench_source, roles.robot, roles.clock
    summary = LoopSummary()
    tick_us: list[float] = []
    budget_us = tick.dt * 1e6
    elbow_rad: float | None = None
    t_start = clock.now()
    try:
        while True:
            t_clock = clock.now()  # the time base of the streams' arrival stamps
            t = t_clock - t_start  # the log's time, from the loop's start
            try:
                t0 = time.perf_counter()
                sample = mocap.latest()
                reading = wrench_source.latest()
                state = robot.read()
                result = tick.step(sample, reading, state, t_clock)
                robot.command(result.qdot)
                tick_us.append((time.perf_counter() - t0) * 1e6)
                if tick_us[-1] > budget_us:
                    summary.overruns += 1
            except KeyboardInterrupt:
                _interrupted(summary)
                tick.begin_stop()
                continue
            except BalancebotError as err:  # a driver failed: the drivers' own stop follows
                note = Note(Fault.DRIVER, str(err))
                summary.end(StopReason.DRIVER, str(note), Fault.DRIVER)
                summary.count(Fault.DRIVER)
                log.write({"t": t, "mode": Mode.STOP, "fault": str(note)})
                break
            if observe is not None:
                observe(t, result, state)
            if sample is not None and sample.elbow_rad is not None:
                elbow_rad = sample.elbow_rad
            values, events = extra() if extra is not None else ([], "")
            log.write_values(log_row(t, result, state, elbow_rad, tick_us[-1], events) + values, t)
            summary.ticks += 1
            if result.note is not None:
                summary.count(result.note.fault)
                if result.mode is Mode.STOP:
                    refused = result.note.fault is Fault.REGISTRATION
                    stop = StopReason.REFUSED if refused else StopReason.FAULT
                    summary.end(stop, str(result.note), result.note.fault)
            if tick.stopped:
                summary.end(StopReason.STOPPED)
                break
            if not tick.safety.stopping:
                if t >= duration_s:
                    summary.end(StopReason.DURATION)
                    tick.begin_stop()
                elif done is not None and done():
                    summary.end(StopReason.DONE)
                    tick.begin_stop()
            if between_ticks is not None:
                between_ticks()
            try:
                clock.wait()
            except KeyboardInterrupt:
                _interrupted(summary)
                tick.begin_stop()
    finally:
        try:
            robot.stop()
        finally:
            log.close()
    summary.duration_s = clock.now() - t_start
    if tick_us:
        summary.tick_us_median = float(np.median(tick_us))
        summary.tick_us_p99 = float(np.percentile(tick_us, 99))
    return summary


def _interrupted(summary: LoopSummary) -> None:
    summary.count(Fault.INTERRUPTED)
    summary.end(StopReason.INTERRUPTED)
