"""Wall-clock pacing for hardware and dry runs: one monotonic clock per run, in seconds."""

from __future__ import annotations

import time


class RealTimeClock:
    """Sleeps to the next tick of a fixed period, without drift.

    Ticks are scheduled at ``t0 + k·dt``; a late tick is counted in ``overruns`` and the schedule
    skips ahead instead of bursting to catch up.
    """

    def __init__(self, dt: float):
        self.dt = dt
        self._t0 = time.monotonic()
        self._next = self.dt
        self.overruns = 0

    def now(self) -> float:
        return time.monotonic() - self._t0

    def wait(self) -> None:
        remaining = self._next - self.now()
        if remaining > 0:
            time.sleep(remaining)
            self._next += self.dt
        else:
            self.overruns += 1
            self._next = self.now() + self.dt
