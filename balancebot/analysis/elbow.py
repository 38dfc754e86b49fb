"""How the elbow moves between the simulated person's events
(docs/method.md#elbow-between-the-persons-events).

The simulated person writes their decisions into the log's ``fault`` column: ``exit`` (the loss
of balance: their drive withdrawn), ``arrest``, ``push``, ``resume`` and ``step``
(docs/person.md#decisions). Over each phase of a successful trial the elbow's change is
``elbow_rad`` at the phase's last event minus ``elbow_rad`` at its first, in degrees, + = flexion
(the event's own row: an event is written at a tick):

- ``catch``: exit → arrest;
- ``own_push``: push → resume, the person's own push (forward) or pull (backward);
- ``carried``: arrest → resume in a trial without a push (the robot brought the person back).

A failed trial (a step, or the CoP still out at the loop's stop) gives none. A trial's person
events are the first of each name from the first ``exit`` on, within its *event window*: from the
previous trial's end (the log's start) to the next trial's exit (the loop's stop). The window is
wider than the out period because the person's ``exit`` can come a few ticks before the CoP
leaves the DZ and their ``resume`` (back within their own voluntary limit) after it re-enters.
A campaign log holds one trial (:func:`~balancebot.analysis.trials.log_trials`), so its window is
the whole log up to the stop. A recorded session has no person events and gives no change.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from balancebot.analysis.runlog import RunLogData
from balancebot.analysis.statistics import strategy_order
from balancebot.analysis.trials import (
    DIRECTIONS,
    Direction,
    SegmentParams,
    Trial,
    assisted_rows,
    event_rows,
    log_trials,
)

Phase = Literal["catch", "own_push", "carried"]
PHASES: tuple[Phase, ...] = ("catch", "own_push", "carried")
PHASE_LABELS: dict[Phase, str] = {
    "catch": "catch (exit → arrest)",
    "own_push": "own push (push → resume)",
    "carried": "carried (arrest → resume)",
}
#: The person's events the phases start and end at (``step`` fails the trial instead).
PERSON_EVENTS: tuple[str, ...] = ("exit", "arrest", "push", "resume")


@dataclass(frozen=True)
class ElbowChange:
    """One phase of one trial: the elbow angle at ``t_end_s`` minus that at ``t_start_s`` [deg,
    + = flexion]; times [s] of the phase's first and last event in the log."""

    direction: Direction
    phase: Phase
    t_start_s: float
    t_end_s: float
    change_deg: float


@dataclass(frozen=True)
class ElbowStats:
    """Count, mean, smallest and largest elbow change of a group of phases [deg, + = flexion]."""

    n: int
    mean_deg: float
    min_deg: float
    max_deg: float


def event_windows(log: RunLogData, trials: Sequence[Trial]) -> list[slice]:
    """Per trial (in time order), the rows whose person events belong to it: from the previous
    trial's end (row 0) to the next trial's exit (the loop's stop, :func:`assisted_rows`)."""
    if not trials:
        return []
    starts = [0, *(t.stop for t in trials[:-1])]
    ends = [*(t.start for t in trials[1:]), assisted_rows(log)]
    return [slice(a, b) for a, b in zip(starts, ends, strict=True)]


def person_events(fault: np.ndarray, rows: slice) -> dict[str, int]:
    """The log row of the first of each :data:`PERSON_EVENTS` in ``fault[rows]`` from the first
    ``exit`` on; empty without an exit."""
    start = rows.start or 0
    noted = start + np.flatnonzero(fault[rows] != "")  # parse only the cells that say something
    at = {name: noted[event_rows(fault[noted], name)] for name in PERSON_EVENTS}
    if not at["exit"].size:
        return {}
    exit_row = at["exit"][0]
    return {name: int(r[r >= exit_row][0]) for name, r in at.items() if (r >= exit_row).any()}


def _phase_rows(events: Mapping[str, int]) -> list[tuple[Phase, int, int]]:
    """(phase, first row, last row) of the phases that ``events`` delimit, in time order."""
    spans: list[tuple[Phase, int, int]] = []
    if "arrest" not in events:
        return spans
    spans.append(("catch", events["exit"], events["arrest"]))
    if "resume" in events:
        if "push" in events:
            spans.append(("own_push", events["push"], events["resume"]))
        else:
            spans.append(("carried", events["arrest"], events["resume"]))
    return [(phase, a, b) for phase, a, b in spans if a <= b]


def trial_elbow_changes(log: RunLogData, trial: Trial, window: slice) -> list[ElbowChange]:
    """The elbow changes of ``trial`` from the person events in ``window`` (see the module
    docstring); none for a failed trial, a log without ``elbow_rad`` or without a person
    ``exit`` before the trial's end, and none for a phase whose angle is not logged."""
    if not trial.success or "elbow_rad" not in log:
        return []
    events = person_events(log["fault"], window)
    if events.get("exit", trial.stop) >= trial.stop:
        return []
    t, elbow_deg = log["t"], np.degrees(log["elbow_rad"])
    return [
        ElbowChange(trial.direction, phase, float(t[a]), float(t[b]), change)
        for phase, a, b in _phase_rows(events)
        if math.isfinite(change := float(elbow_deg[b] - elbow_deg[a]))
    ]


def log_elbow_changes(
    log: RunLogData, meta: Mapping[str, object], params: SegmentParams | None = None
) -> list[ElbowChange]:
    """The elbow changes of the trials :func:`log_trials` finds in ``log``, in time order."""
    trials = log_trials(log, meta, params)
    return [
        change
        for trial, window in zip(trials, event_windows(log, trials), strict=True)
        for change in trial_elbow_changes(log, trial, window)
    ]


def elbow_stats(changes: Sequence[ElbowChange]) -> dict[Direction, dict[Phase, ElbowStats]]:
    """``{direction: {phase: ElbowStats}}`` of ``changes``, groups without a change left out.

    >>> changes = [ElbowChange("fwd", "catch", 4.0, 5.0, d) for d in (8.0, 9.0, 10.0)]
    >>> elbow_stats(changes)
    {'fwd': {'catch': ElbowStats(n=3, mean_deg=9.0, min_deg=8.0, max_deg=10.0)}}
    >>> elbow_stats([])
    {}
    """
    table: dict[Direction, dict[Phase, ElbowStats]] = {}
    for direction in DIRECTIONS:
        for phase in PHASES:
            values = [c.change_deg for c in changes if (c.direction, c.phase) == (direction, phase)]
            if values:
                table.setdefault(direction, {})[phase] = ElbowStats(
                    len(values), float(np.mean(values)), min(values), max(values)
                )
    return table


def by_strategy(
    changes: Iterable[tuple[str, Sequence[ElbowChange]]],
) -> dict[str, list[ElbowChange]]:
    """``{strategy: changes}`` of ``(strategy, changes)`` pairs (one per log or trial task),
    strategies in display order and without a change left out.

    >>> catch = ElbowChange("fwd", "catch", 4.0, 5.0, 9.0)
    >>> by_strategy([("mba", [catch]), ("fsa", [catch, catch]), ("hwa", [])])
    ... # doctest: +NORMALIZE_WHITESPACE
    {'fsa': [ElbowChange(direction='fwd', phase='catch', t_start_s=4.0, t_end_s=5.0,
    change_deg=9.0), ElbowChange(direction='fwd', phase='catch', t_start_s=4.0, t_end_s=5.0,
    change_deg=9.0)], 'mba': [ElbowChange(direction='fwd', phase='catch', t_start_s=4.0,
    t_end_s=5.0, change_deg=9.0)]}
    """
    found: dict[str, list[ElbowChange]] = {}
    for strategy, some in changes:
        found.setdefault(strategy, []).extend(some)
    return {s: found[s] for s in strategy_order(found) if found[s]}
