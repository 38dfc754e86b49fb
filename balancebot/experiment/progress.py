"""A progress bar per stage of long simulation work (calibrations, trials, evaluations), with
the rate and the time left, the same on the local pool and on a cluster."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    ProgressColumn,
    Task,
    TaskID,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.text import Text

StageProgress = Callable[[str, int, int], None]  # (stage, done, total)
RATE_WINDOW_S = 600.0  # s of completions the rate is estimated over (a trial takes seconds)


class RateColumn(ProgressColumn):
    """Completed items per second (rich's estimate over the last RATE_WINDOW_S)."""

    def render(self, task: Task) -> Text:
        speed = task.finished_speed or task.speed
        return Text("—/s" if speed is None else f"{speed:.2f}/s", style="progress.data.speed")


@contextmanager
def stage_bars(console: Console) -> Iterator[StageProgress]:
    """A callback ``(stage, done, total)`` that draws one bar per stage while the block runs."""
    columns = (
        "{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        RateColumn(),
        TimeElapsedColumn(),
        "left",
        TimeRemainingColumn(),
    )
    with Progress(*columns, console=console, speed_estimate_period=RATE_WINDOW_S) as progress:
        bars: dict[str, TaskID] = {}

        def update(stage: str, done: int, total: int) -> None:
            if stage not in bars:
                bars[stage] = progress.add_task(stage, total=total)
            progress.update(bars[stage], completed=done, total=total)

        yield update
