"""Find the trials in a run log: one trial = one loss of balance
(docs/method.md#performance-indices).

A trial starts at the exit, the first tick with ``dz_state`` ≠ 0 (border {1} or outside {2}),
and ends at the re-entry (the next tick with ``dz_state`` = 0, a success) or at a ``step``
event in the ``fault`` column (a failure). A re-entry that a new exit ending in a step follows
within ``settle_s`` is no recovery: both out periods are one failed trial. A log that ends with
the CoP still outside ends a failed trial too (no re-entry was observed). The rows from the
loop's stop on (``mode`` = ``stop``: the end of the session, or a fault that ends it) belong to
no trial: the robot is braking to rest, not assisting, and what the person does then is not an
outcome of the strategy; a trial still open when the stop begins ends there, failed. The
direction is
``fwd`` when the CoP left across the +x side of the DZ: over the approach and the out period,
``dist_out`` grows with ``cop_x``.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

import numpy as np

from balancebot.analysis.runlog import RunLogData
from balancebot.core.outcomes import Mode

Direction = Literal["fwd", "bwd"]
Outcome = Literal["reentry", "step", "log_end"]
DIRECTIONS: tuple[Direction, Direction] = ("fwd", "bwd")
STEP_EVENT = "step"


@dataclass(frozen=True)
class SegmentParams:
    """What counts as border noise rather than a loss of balance.

    Defaults: an inside stay shorter than ``merge_gap_s`` = 0.1 s between two out periods is
    chatter (the two periods merge into one trial); an out period shorter than
    ``min_out_s`` = 0.05 s or never deeper than ``min_depth_m`` = 3 mm beyond the border is
    ignored, unless it ends in a step. A re-entry followed within ``settle_s`` = 1 s by an out
    period that ends in a step is no recovery (the person fell again at once): the two periods
    merge into one failed trial. ``lookback_s`` = 0.5 s of approach before the exit is used
    with the out period to find the direction.
    """

    merge_gap_s: float = 0.1
    min_out_s: float = 0.05
    min_depth_m: float = 0.003
    settle_s: float = 1.0
    lookback_s: float = 0.5


@dataclass(frozen=True)
class Trial:
    """One loss of balance; rows ``start`` (the exit) to ``stop`` (exclusive) of the log."""

    number: int  # 1-based within the log
    start: int
    stop: int
    t_exit_s: float
    t_end_s: float  # re-entry, step, or the last row
    direction: Direction
    outcome: Outcome

    @property
    def rows(self) -> slice:
        return slice(self.start, self.stop)

    @property
    def success(self) -> bool:
        return self.outcome == "reentry"

    @property
    def dt_out_s(self) -> float | None:
        """Time outside the DZ, exit → re-entry; None for a failed trial."""
        return self.t_end_s - self.t_exit_s if self.success else None


def event_rows(fault: np.ndarray, name: str) -> np.ndarray:
    """Boolean mask of the rows whose ``fault`` cell names the event ``name``.

    A cell may hold several names separated by ``;`` or spaces, each optionally followed by
    ``:detail`` (``"exit;step"``, ``"ft_stale: 0.03 s"``).
    """
    named = (name in (tok.split(":")[0] for tok in re.split(r"[;\s]+", c)) for c in fault)
    return np.fromiter(named, dtype=bool, count=len(fault))


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Half-open ``(start, end)`` row ranges where ``mask`` is True."""
    edges = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True))


def _merge(
    runs: list[tuple[int, int]], t: np.ndarray, gap_s: float, joins: np.ndarray | None = None
) -> list[tuple[int, int]]:
    """Join each run to the previous one when the inside stay between them is shorter than
    ``gap_s``; with ``joins``, only runs that contain a True row of it."""
    merged: list[tuple[int, int]] = []
    for start, end in runs:
        close = merged and t[start] - t[merged[-1][1]] < gap_s
        if close and (joins is None or joins[start:end].any()):
            merged[-1] = (merged[-1][0], end)
        else:
            merged.append((start, end))
    return merged


def _direction(log: RunLogData, start: int, stop: int, lookback_s: float) -> Direction:
    t, cop_x, dist = log["t"], log["cop_x"], log["dist_out"]
    first = int(np.searchsorted(t, t[start] - lookback_s))
    x, d = cop_x[first:stop], dist[first:stop]
    ok = np.isfinite(x) & np.isfinite(d)
    if np.count_nonzero(ok) >= 2:
        cov = float(np.mean((x[ok] - x[ok].mean()) * (d[ok] - d[ok].mean())))
        if cov != 0.0:
            return "fwd" if cov > 0 else "bwd"
    # Degenerate window (constant CoP): compare with where the CoP sits while stable.
    inside = log["dz_state"] == 0
    return "fwd" if cop_x[start] > np.nanmedian(cop_x[inside]) else "bwd"


def assisted_rows(log: RunLogData) -> int:
    """Rows before the loop's stop (the first ``mode`` = ``stop`` row; all rows without one)."""
    if "mode" not in log:
        return len(log)
    stop = np.flatnonzero(log["mode"] == Mode.STOP)
    return int(stop[0]) if stop.size else len(log)


def find_trials(log: RunLogData, params: SegmentParams | None = None) -> list[Trial]:
    """The trials in ``log``, in time order (see the module docstring and :class:`SegmentParams`).

    Rows with an empty ``dz_state`` count as inside; a period without any ``dist_out`` is
    judged by its duration only. A step tick counts as outside, so a step
    that comes within ``merge_gap_s`` of a re-entry still fails that trial.
    """
    params = params or SegmentParams()
    n = assisted_rows(log)
    t, dz, dist = log["t"][:n], log["dz_state"][:n], log["dist_out"][:n]
    steps = event_rows(log["fault"][:n], STEP_EVENT)
    out = (np.isfinite(dz) & (dz != 0)) | steps
    trials: list[Trial] = []
    outcome: Outcome
    periods = _merge(_merge(_runs(out), t, params.merge_gap_s), t, params.settle_s, steps)
    for start, end in periods:
        step_at = np.flatnonzero(steps[start:end])
        if step_at.size:
            last, outcome = start + int(step_at[0]), "step"
        elif end < n:
            last, outcome = end, "reentry"
        else:
            last, outcome = end - 1, "log_end"
        stop = last + 1 if outcome == "step" else end
        depth = dist[start:stop][np.isfinite(dist[start:stop])]
        shallow = depth.size > 0 and depth.max() < params.min_depth_m
        noise = t[last] - t[start] < params.min_out_s or shallow
        if noise and outcome != "step":
            continue
        trials.append(
            Trial(
                number=len(trials) + 1,
                start=int(start),
                stop=int(stop),
                t_exit_s=float(t[start]),
                t_end_s=float(t[last]),
                direction=_direction(log, start, stop, params.lookback_s),
                outcome=outcome,
            )
        )
    return trials


def log_trials(
    log: RunLogData, meta: Mapping[str, object], params: SegmentParams | None = None
) -> list[Trial]:
    """The trials of a recorded session. A log of one provoked loss of balance (a campaign
    trial: its meta names the ``trial``) holds that one, its first; a later out period is the
    aftermath of the same loss of balance (a sway back across the border after the return),
    not a new trial."""
    trials = find_trials(log, params)
    return trials[:1] if "trial" in meta else trials
