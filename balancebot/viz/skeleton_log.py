"""The suit's skeleton in a run log, for the replay: one text column ``segments_F``.

MVN's 23 segment positions in the feet frame F [m], ``x;y;z`` per segment in MVN's order (69
numbers joined by ``;``), written at most every ``period_s`` of loop time when a new sample came,
empty in the other rows (one cell per row: a run at 500 Hz writes ≈ 16 kB/s more at 30 Hz).
"""

from __future__ import annotations

import numpy as np

from balancebot.core.interfaces import RobotState
from balancebot.runtime.loop import TickResult

SKELETON_COLUMN = "segments_F"
SKELETON_PERIOD_S = 1.0 / 30.0


class SkeletonColumn:
    """``observe`` (after every tick) and ``extra`` (the log's extra cell) for a session."""

    def __init__(self, period_s: float = SKELETON_PERIOD_S):
        self.period_s = period_s
        self._t = 0.0
        self._last_t = -np.inf
        self._cell = ""

    def observe(self, t: float, tick: TickResult, state: RobotState) -> None:
        """Keep the tick's segments in F when a new sample came and the period has passed."""
        self._t, self._cell = t, ""
        sample = tick.sample_W
        if sample is None or sample.segments_W is None or t - self._last_t < self.period_s:
            return
        fx, fy, c, s = tick.balance.T_W_F
        d = sample.segments_W - (fx, fy, 0.0)
        F = np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]])
        self._cell = ";".join(f"{v:.4f}" for v in F.ravel().tolist())
        self._last_t = t

    def extra(self) -> tuple[list[object], str]:
        return [self._cell], ""


def parse_segments(cell: str) -> np.ndarray:
    """The (23, 3) positions of one ``segments_F`` cell [m]."""
    return np.array([float(v) for v in cell.split(";")]).reshape(23, 3)
