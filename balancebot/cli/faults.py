"""``balancebot faults``: the fault × strategy matrix in simulation, as a table, JSON and Markdown.

One subject, one forward trial per cell (see :mod:`balancebot.sim.faults`); ``--out`` receives
``faults.json``, ``faults.md`` and every cell's run log under ``logs/``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

import click
from rich.console import Console
from rich.table import Table

from balancebot.cli.options import (
    default_out,
    out_option,
    robot_option,
    seed_option,
    workers_option,
)
from balancebot.core.profiles import load_robot
from balancebot.experiment.fault_catalogue import DEFAULT_STRATEGIES, FAULTS, parse_faults
from balancebot.experiment.faults import CellResult, MatrixConfig, run_matrix
from balancebot.runtime.recording import write_json_atomic

HEADER = (
    "fault", "strategy", "expected", "outcome", "peak force [% bw]", "outward [N]",
    "rest after release [s]", "rows lost", "ended",
)  # fmt: skip


def _rows_lost(cell: CellResult) -> str:
    if cell.fault == "sigkill":
        return f"{cell.rows_lost} (bound {cell.flush_bound_rows})"
    return f"{cell.rows_lost} of {cell.rows_expected}"


def matrix_rows(cells: Sequence[CellResult]) -> list[tuple[str, ...]]:
    """The table's rows as text, in the order of :data:`HEADER`."""
    return [
        (
            c.fault,
            c.strategy,
            c.expected,
            c.outcome,
            "" if math.isnan(c.peak_force_pct_bw) else f"{c.peak_force_pct_bw:.1f}",
            f"{c.outward_N:.1f}",
            "" if c.rest_after_release_s is None else f"{c.rest_after_release_s:.2f}",
            _rows_lost(c),
            c.ended,
        )
        for c in cells
    ]


def departures(cells: Sequence[CellResult]) -> list[bool]:
    """Per cell: the outcome is not the expected one. Where the person should simply come
    through (recovered, held), the strategy's own outcome without a fault also counts as
    expected: a strategy that lets the person fall anyway is not the fault's doing (its
    ``none`` row shows it)."""
    baseline = {c.strategy: c.outcome for c in cells if c.fault == "none"}
    return [
        c.outcome != c.expected
        and not (
            c.fault != "none"
            and c.expected in ("recovered", "held")
            and c.outcome == baseline.get(c.strategy)
        )
        for c in cells
    ]


def render_table(cells: Sequence[CellResult]) -> Table:
    """The matrix for the terminal; departures from docs/architecture.md#stop-behaviours in red."""
    table = Table(title="Fault matrix (one subject, forward trial)")
    for k, name in enumerate(HEADER):
        table.add_column(name, justify="right" if 4 <= k <= 7 else "left")
    for row, departs in zip(matrix_rows(cells), departures(cells), strict=True):
        table.add_row(*row, style="bold red" if departs else "")
    return table


def render_markdown(cells: Sequence[CellResult]) -> str:
    """The matrix as a Markdown table; departures from docs/architecture.md#stop-behaviours in
    bold."""
    lines = ["| " + " | ".join(HEADER) + " |", "|" + "---|" * len(HEADER)]
    for row, departs in zip(matrix_rows(cells), departures(cells), strict=True):
        if departs:
            row = (*row[:3], f"**{row[3]}**", *row[4:])
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def write_matrix(out_dir: Path, cells: Sequence[CellResult], config: dict) -> None:
    write_json_atomic(out_dir / "faults.json", {**config, "cells": [asdict(c) for c in cells]})
    (out_dir / "faults.md").write_text(render_markdown(cells), encoding="utf-8")


@click.command("faults")
@robot_option
@click.option(
    "--faults", "fault_names", default="all", show_default=True,
    help=f"Comma-separated, from: {', '.join(FAULTS)}.",
)  # fmt: skip
@click.option(
    "--strategies", default=",".join(DEFAULT_STRATEGIES), show_default=True,
    help="Comma-separated.",
)  # fmt: skip
@seed_option
@workers_option
@out_option("faults")
def faults(
    robot_path: Path,
    fault_names: str,
    strategies: str,
    seed: int,
    workers: int,
    out_dir: Path | None,
) -> None:
    """Inject faults into the simulated session and tabulate what the loop did
    (docs/architecture.md#stop-behaviours)."""
    robot = load_robot(robot_path)
    names = tuple(s.strip().lower() for s in strategies.split(",") if s.strip())
    config = MatrixConfig(parse_faults(fault_names), names, seed, workers)
    out_dir = out_dir or default_out("faults")
    console = Console()
    total = len(config.faults) * len(config.strategies)
    console.print(f"balancebot faults: {total} cells ({workers} workers) → {out_dir}")
    t0 = time.monotonic()
    cells = run_matrix(
        config, robot, out_dir, lambda done, n: console.print(f"  {done}/{n}", end="\r")
    )
    wall_s = time.monotonic() - t0
    write_matrix(
        out_dir,
        cells,
        {**asdict(config), "robot": robot.name, "wall_s": wall_s},
    )
    console.print(render_table(cells))
    console.print(f"{len(cells)} cells in {wall_s:.0f} s; faults.json and faults.md in {out_dir}")
