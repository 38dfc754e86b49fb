"""``balancebot sweep``: a grid over robot-profile and person parameters, one campaign per
point with common random numbers (see :mod:`balancebot.experiment.cohort`).

Writes ``sweep.csv`` (one row per point × strategy × direction: trials, successes, success
rate, mean and std of every index), ``sweep.json`` (the grid and the campaign),
``table.md`` and ``plots/sweep_<index>.png`` (each index against each swept parameter).
"""

from __future__ import annotations

import csv
import itertools
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from matplotlib.figure import Figure
from rich.table import Table

from balancebot.analysis.indices import INDEX_LABELS, INDEX_NAMES
from balancebot.analysis.plots import save_figure
from balancebot.analysis.report import markdown_table
from balancebot.analysis.statistics import GroupSummary, summarize_results
from balancebot.analysis.trials import DIRECTIONS
from balancebot.core.errors import UsageError
from balancebot.core.profiles import RobotProfile
from balancebot.experiment.campaign import (
    CampaignConfig,
    number_results,
    plan_trials,
    run_trial_jobs,
)
from balancebot.experiment.cohort import People, Progress, calibrated_profiles, trial_jobs
from balancebot.experiment.executor import Executor
from balancebot.sim.params import (
    ParamPath,
    Values,
    current,
    parse_path,
    parse_values,
    split_assignment,
    with_person_values,
    with_robot_values,
)


@dataclass(frozen=True)
class Axis:
    """One swept parameter and the values it takes."""

    path: ParamPath
    values: Values

    @property
    def label(self) -> str:
        return f"{self.path.text} [×]" if self.values.relative else self.path.text


def parse_axes(specs: Sequence[str], robot: RobotProfile, people: People) -> tuple[Axis, ...]:
    """``--set PATH=VALUES`` options as checked axes (see :mod:`balancebot.sim.params`); each
    value set on a robot path is validated against the profile's schema here, before any
    simulation."""
    if not specs:
        raise UsageError("give at least one --set PATH=VALUES")
    axes = []
    for spec in specs:
        text, values_spec = split_assignment(spec, "--set")
        path = parse_path(text, robot, people.persons[0])
        values = parse_values(text, values_spec)
        if path.target == "robot":
            axis = Axis(path, values)
            for number in values.numbers:
                with_robot_values(robot, _values_at(robot, "robot", [axis], [number]))
        axes.append(Axis(path, values))
    texts = [a.path.text for a in axes]
    if len(set(texts)) < len(texts):
        raise UsageError(f"--set names {max(texts, key=texts.count)} twice")
    return tuple(axes)


@dataclass(frozen=True)
class SweepRow:
    point: int
    numbers: tuple[float, ...]  # one per axis, as given (factors for per-cent axes)
    strategy: str
    direction: str
    group: GroupSummary


def _values_at(
    root: object, target: str, axes: Sequence[Axis], numbers: Sequence[float]
) -> list[tuple[ParamPath, float]]:
    """The ``target`` axes' values at a grid point, per-cent ones of ``root``'s own value."""
    return [
        (a.path, n * current(root, a.path) if a.values.relative else n)
        for a, n in zip(axes, numbers, strict=True)
        if a.path.target == target
    ]


def run_sweep(
    axes: Sequence[Axis],
    config: CampaignConfig,
    robot: RobotProfile,
    people: People,
    executor: Executor,
    progress: Progress,
) -> list[SweepRow]:
    """Every grid point's campaign on ``executor``: the same people and trial plan at every
    point; all points' trials are submitted together (the workers stay busy)."""
    grid = list(itertools.product(*(a.values.numbers for a in axes)))
    robots = [with_robot_values(robot, _values_at(robot, "robot", axes, n)) for n in grid]
    variants = [
        tuple(with_person_values(p, _values_at(p, "person", axes, n)) for p in people.persons)
        for n in grid
    ]
    profiles = calibrated_profiles(people, variants, robot, config.seed, executor, progress)
    tasks = plan_trials(config)
    jobs = [
        job
        for k in range(len(grid))
        for job in trial_jobs(tasks, robots[k], variants[k], profiles[k])
    ]
    outputs = run_trial_jobs(jobs, executor, None, progress)
    rows = []
    for k, numbers in enumerate(grid):
        results = number_results(outputs[k * len(tasks) : (k + 1) * len(tasks)])
        for strategy, by_direction in summarize_results(results).items():
            for direction in DIRECTIONS:
                if by_direction[direction].n_trials:
                    rows.append(SweepRow(k, numbers, strategy, direction, by_direction[direction]))
    return rows


# -- outputs ----------------------------------------------------------------------------------

STAT_COLUMNS = ("n_trials", "n_success", "success_rate") + tuple(
    f"{name}_{stat}" for name in INDEX_NAMES for stat in ("mean", "std")
)


def _cell(value: float | None) -> str:
    return "" if value is None else f"{value:.6g}"


def write_sweep_csv(path: Path, axes: Sequence[Axis], rows: Sequence[SweepRow]) -> Path:
    """``sweep.csv``: point, one column per axis, strategy, direction, :data:`STAT_COLUMNS`."""
    with open(path, "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(("point", *(a.label for a in axes), "strategy", "direction", *STAT_COLUMNS))
        for r in rows:
            g = r.group
            rate = g.n_success / g.n_trials if g.n_trials else None
            stats = [_cell(v) for name in INDEX_NAMES for v in _mean_std(g, name)]
            writer.writerow(
                (r.point, *map(_cell, r.numbers), r.strategy, r.direction, g.n_trials,
                 g.n_success, _cell(rate), *stats)
            )  # fmt: skip
    return path


def _mean_std(group: GroupSummary, name: str) -> tuple[float | None, float | None]:
    summary = group.indices[name]
    return summary.mean, summary.std


def _text(group: GroupSummary, name: str) -> str:
    mean, std = _mean_std(group, name)
    if mean is None:
        return "—"
    return f"{mean:.2f}" if std is None else f"{mean:.2f} ± {std:.2f}"


def table_rows(axes: Sequence[Axis], rows: Sequence[SweepRow]) -> tuple[list[str], list[list]]:
    header = [
        "Point", *(a.label for a in axes), "Strategy", "Direction", "Success",
        *(INDEX_LABELS[n] for n in INDEX_NAMES),
    ]  # fmt: skip
    body = [
        [
            str(r.point),
            *(f"{n:g}" for n in r.numbers),
            r.strategy.upper(),
            r.direction.upper(),
            f"{r.group.n_success}/{r.group.n_trials}",
            *(_text(r.group, n) for n in INDEX_NAMES),
        ]  # fmt: skip
        for r in rows
    ]
    return header, body


def render_table(axes: Sequence[Axis], rows: Sequence[SweepRow]) -> Table:
    header, body = table_rows(axes, rows)
    table = Table(title="Sweep (mean ± std per point, strategy and direction)")
    for name in header:
        table.add_column(name)
    for row in body:
        table.add_row(*row)
    return table


def plot_sweep(axes: Sequence[Axis], rows: Sequence[SweepRow], index: str, path: Path) -> Path:
    """``index`` (mean ± std) against each swept parameter, one panel per parameter; a line
    per strategy and direction and per combination of the other parameters' values."""
    fig = Figure(figsize=(4.2 * len(axes), 3.4), layout="constrained")
    panels = fig.subplots(1, len(axes), squeeze=False)[0]
    for k, (axis, ax) in enumerate(zip(axes, panels, strict=True)):
        lines: dict[tuple, list[SweepRow]] = {}
        for r in rows:
            others = tuple(n for j, n in enumerate(r.numbers) if j != k)
            lines.setdefault((r.strategy, r.direction, others), []).append(r)
        for (strategy, direction, _), line in lines.items():
            points = [(r.numbers[k], *_mean_std(r.group, index)) for r in line]
            points = [(x, m, s or 0.0) for x, m, s in points if m is not None]
            if not points:
                continue
            xs, means, stds = zip(*sorted(points), strict=True)
            named = zip(axes, line[0].numbers, strict=True)
            rest = ", ".join(f"{a.label}={n:g}" for j, (a, n) in enumerate(named) if j != k)
            label = f"{strategy.upper()} {direction.upper()}" + (f" ({rest})" if rest else "")
            ax.errorbar(xs, means, yerr=stds, marker="o", capsize=3, label=label)
        ax.set_xlabel(axis.label)
        ax.set_ylabel(INDEX_LABELS[index])
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6)
    return save_figure(fig, path)


def write_sweep(
    out_dir: Path,
    axes: Sequence[Axis],
    rows: Sequence[SweepRow],
    config: dict,
) -> None:
    """``sweep.csv``, ``sweep.json``, ``table.md`` and ``plots/sweep_<index>.png``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    write_sweep_csv(out_dir / "sweep.csv", axes, rows)
    grid = {a.label: list(a.values.numbers) for a in axes}
    (out_dir / "sweep.json").write_text(
        json.dumps({"grid": grid, **config}, indent=2), encoding="utf-8"
    )
    header, body = table_rows(axes, rows)
    lines = ["# Sweep", "", *markdown_table(header, body), ""]
    lines.append("Mean ± std over the trials with a defined value; [×] = factor of the value.")
    (out_dir / "table.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    for index in INDEX_NAMES:
        plot_sweep(axes, rows, index, out_dir / "plots" / f"sweep_{index}.png")
