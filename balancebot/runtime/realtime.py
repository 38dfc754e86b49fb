"""Real-time hygiene of the loop process on the robot (Linux).

- Scheduling: ``SCHED_FIFO`` at realtime.priority where the process may (root, CAP_SYS_NICE or
  an ``rtprio`` limit in /etc/security/limits.conf); otherwise it stays on the normal scheduler
  and the report says why, for ``check`` and the run log.
- Memory: ``mlockall(MCL_CURRENT | MCL_FUTURE)`` where allowed, so no page fault stalls a tick.
- Garbage collection: everything allocated at start-up is collected and frozen (``gc.freeze``),
  the automatic collector is disabled for the loop, and :meth:`Realtime.between_ticks` runs a
  young-generation collection every realtime.gc_every_ticks ticks, after the tick's command is
  sent and its row logged, never inside a tick's computation.

Leaving restores the collector and the normal scheduler.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
import signal
import sys
from dataclasses import dataclass

from balancebot.core.profiles import RealtimeSection

_MCL_CURRENT, _MCL_FUTURE = 1, 2


@dataclass(frozen=True)
class RealtimeReport:
    """What the process got: for ``check``, the console and meta.json."""

    scheduler: str  # "SCHED_FIFO 80" or "normal: <why not>"
    memory_locked: str  # "locked" or "not locked: <why>"
    gc: str  # how the collector runs

    @property
    def realtime(self) -> bool:
        return self.scheduler.startswith("SCHED_FIFO")


def _fifo(priority: int) -> str:
    if priority == 0:
        return "normal: realtime.priority = 0"
    if not hasattr(os, "sched_setscheduler"):
        return "normal: this system has no sched_setscheduler"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as err:
        return (
            f"normal: SCHED_FIFO {priority} refused ({err.strerror or err}); run as root or "
            "grant rtprio in /etc/security/limits.conf"
        )
    return f"SCHED_FIFO {priority}"


def _lock_memory() -> str:
    name = ctypes.util.find_library("c")
    if name is None:
        return "not locked: no C library found"
    libc = ctypes.CDLL(name, use_errno=True)
    if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
        return f"not locked: {os.strerror(ctypes.get_errno())} (raise the memlock limit)"
    return "locked"


class Realtime:
    """``with Realtime(profile.realtime) as rt:`` around the loop; ``rt.between_ticks`` for it."""

    def __init__(self, section: RealtimeSection):
        self._section = section
        self._ticks = 0
        self.report = RealtimeReport("normal: not entered", "not locked: not entered", "automatic")

    def __enter__(self) -> Realtime:
        scheduler = _fifo(self._section.priority)
        memory = _lock_memory()
        gc.collect()
        gc.freeze()
        gc.disable()
        every = self._section.gc_every_ticks
        self.report = RealtimeReport(
            scheduler, memory, f"start-up frozen; young generation every {every} ticks"
        )
        return self

    def between_ticks(self) -> None:
        """A young-generation collection every realtime.gc_every_ticks ticks."""
        self._ticks += 1
        if self._ticks % self._section.gc_every_ticks == 0:
            gc.collect(0)

    def __exit__(self, *exc: object) -> None:
        gc.enable()
        gc.unfreeze()
        if self.report.realtime:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def die_with_parent() -> None:
    """This (child) process gets SIGKILL when the process that started it dies (Linux
    ``prctl(PR_SET_PDEATHSIG)``): a killed ``sim``, ``sweep``, ``tune`` or dry run leaves no
    worker or emulator behind. Elsewhere a no-op."""
    name = ctypes.util.find_library("c")
    if sys.platform.startswith("linux") and name is not None:
        ctypes.CDLL(name, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
