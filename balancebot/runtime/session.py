"""One recorded session: bias, start-up, the loop, and a run directory that is never lost.

``meta.json`` (or ``<stem>.meta.json``) is written before the loop starts with status
``running`` and replaced at the end with the outcome, so a crash leaves a readable record; the
log itself is flushed at least every 0.1 s (see :mod:`balancebot.runtime.recording`).
"""

from __future__ import annotations

import functools
import platform
from collections.abc import Callable, Mapping
from importlib.metadata import version
from pathlib import Path

import numpy as np

from balancebot import __version__
from balancebot.core.errors import DriverError
from balancebot.core.interfaces import WrenchReading
from balancebot.core.outcomes import StopReason
from balancebot.robot.model import N_JOINTS
from balancebot.runtime.loop import ControlTick
from balancebot.runtime.recording import LOG_COLUMNS, RunLog, write_json_atomic
from balancebot.runtime.runner import Extra, LoopSummary, Observer, Roles, run_loop


@functools.cache
def versions() -> dict[str, str]:
    """Versions of what shapes a run's behaviour, for its meta file (once per process: the
    first lookup takes about 0.5 s, which must not fall between the arm's watchdog kicks)."""
    return {
        "balancebot": __version__,
        "python": platform.python_version(),
        **{name: version(name) for name in ("numpy", "placo", "pin", "pybullet")},
    }


def collect_rest_readings(roles: Roles, n: int, timeout_s: float) -> list[WrenchReading]:
    """``n`` F/T readings with the robot still (the handle unloaded), for the bias."""
    readings: list[WrenchReading] = []
    t0 = roles.clock.now()
    while len(readings) < n:
        roles.robot.command(np.zeros(N_JOINTS))
        reading = roles.wrench_source.latest()
        if reading is not None:
            readings.append(reading)
        if roles.clock.now() - t0 > timeout_s:
            raise DriverError(
                f"F/T sensor: only {len(readings)} of {n} readings in {timeout_s:.1f} s "
                "while biasing; is it streaming?"
            )
        roles.clock.wait()
    return readings


def run_session(
    tick: ControlTick,
    roles: Roles,
    log_path: Path,
    meta: Mapping[str, object],
    duration_s: float,
    done: Callable[[], bool] | None = None,
    extra: Extra | None = None,
    extra_columns: tuple[str, ...] = (),
    observe: Observer | None = None,
    between_ticks: Callable[[], None] | None = None,
) -> LoopSummary:
    """Bias, reset every stage at the measured pose, run the loop, finalise the meta file."""
    log_path = Path(log_path)
    meta_path = (
        log_path.with_name("meta.json")
        if log_path.name == "log.csv"
        else log_path.with_suffix(".meta.json")
    )
    record = {**meta, "versions": versions(), "status": "running", "log": log_path.name}
    write_json_atomic(meta_path, record)
    summary = LoopSummary(stop=StopReason.NOT_STARTED)
    try:
        rest = collect_rest_readings(roles, tick.robot.wrench.bias_samples, timeout_s=2.0)
        tick.start(roles.robot.read(), rest, roles.clock.now())
        log = RunLog(log_path, LOG_COLUMNS + extra_columns)
        summary = run_loop(
            tick, roles, log, duration_s, done=done, extra=extra, observe=observe,
            between_ticks=between_ticks,
        )  # fmt: skip
    except BaseException as err:
        summary.end(StopReason.CRASHED, f"{type(err).__name__}: {err}")
        roles.robot.stop()
        raise
    finally:
        write_json_atomic(meta_path, {**record, "status": "finished", "summary": summary.as_json()})
    return summary
