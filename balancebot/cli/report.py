"""``balancebot report`` (indices of recorded or simulated sessions) and ``balancebot stats``
(a Likert questionnaire).

``report`` accepts run directories (``log.csv`` + ``meta.json``), campaign directories
(``runs/*.csv``, each with ``<stem>.meta.json``), folders of run directories or of logs, and
log files; it writes the same ``trials.csv``, ``summary.json``, ``table.md`` and ``plots/`` as
``balancebot sim`` (:func:`balancebot.analysis.report.write_report`).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

import click

from balancebot.analysis.report import analyse_logs, example_logs, meta_path
from balancebot.analysis.runlog import REQUIRED_COLUMNS, RunLogError
from balancebot.analysis.trials import SegmentParams
from balancebot.core.errors import UsageError

#: Where a directory's logs may be, relative to it, in search order.
LOG_PATTERNS: tuple[str, ...] = ("log.csv", "runs/*.csv", "*.csv", "*/log.csv")


def _natural_key(path: Path) -> list[object]:
    """Sort key with numbers compared as numbers (``S2_…`` before ``S10_…``)."""
    return [int(p) if p.isdigit() else p for p in re.split(r"(\d+)", str(path))]


def is_run_log(path: Path) -> bool:
    """True when the CSV header holds every column the analysis needs."""
    try:
        with open(path, encoding="utf-8") as f:
            header = f.readline().strip().split(",")
    except (OSError, UnicodeDecodeError):
        return False
    return all(c in header for c in REQUIRED_COLUMNS)


def find_logs(inputs: Sequence[Path]) -> list[Path]:
    """The run logs in ``inputs`` (directories searched with :data:`LOG_PATTERNS`, files taken
    as they are), without duplicates, each with its meta file checked to exist.

    Raises :class:`UsageError` for a directory without logs, :class:`RunLogError` for a file
    that is not a run log or a log without a meta file.
    """
    logs: dict[Path, Path] = {}
    for item in inputs:
        if item.is_dir():
            found = [
                p
                for pattern in LOG_PATTERNS
                for p in sorted(item.glob(pattern), key=_natural_key)
                if is_run_log(p)
            ]
            if not found:
                raise UsageError(
                    f"{item}: no run logs here (searched {', '.join(LOG_PATTERNS)} for CSV files "
                    f"with the columns {', '.join(REQUIRED_COLUMNS)})"
                )
        elif is_run_log(item):
            found = [item]
        else:
            raise RunLogError(item, "", f"not a run log (needs {', '.join(REQUIRED_COLUMNS)})")
        for log in found:
            logs.setdefault(log.resolve(), log)
    for log in logs.values():
        if not meta_path(log).exists():
            raise RunLogError(
                log, "", f"no meta file: expected {log.stem}.meta.json or meta.json beside it"
            )
    return list(logs.values())


def _out_dir(inputs: Sequence[Path], out_dir: Path | None) -> Path:
    if out_dir is not None:
        return out_dir
    if len(inputs) == 1 and inputs[0].is_dir():
        return inputs[0]
    raise UsageError("several inputs or a log file: choose the report directory with --out")


@click.command()
@click.argument("inputs", nargs=-1, required=True, type=click.Path(exists=True, path_type=Path))
@click.option(
    "--out",
    "out_dir",
    type=click.Path(path_type=Path, file_okay=False),
    default=None,
    help="Report directory [default: the input directory, when there is one].",
)
def report(inputs: tuple[Path, ...], out_dir: Path | None) -> None:
    """Indices, statistics, table and plots of recorded or simulated sessions.

    INPUTS: run directories, campaign directories (runs/*.csv), folders of them, or log files;
    each log needs a meta file (subject, sex, mass_kg, height_m, strategy).
    """
    from rich.console import Console

    from balancebot.analysis.report import render_table, write_report

    logs = find_logs(inputs)
    out_dir = _out_dir(inputs, out_dir)
    analysis = analyse_logs(logs)
    results = analysis.results
    if not results:
        raise UsageError(f"no trial (exit from the DZ) in the {len(logs)} logs")
    config = {
        "inputs": [str(p) for p in inputs],
        "n_logs": len(logs),
        "segmentation": asdict(SegmentParams()),
    }
    summary = write_report(out_dir, results, config, example_logs(logs), analysis.elbow)
    console = Console()
    console.print(render_table(summary))
    subjects = len({r.subject for r in results})
    console.print(
        f"{len(results)} trials of {subjects} subjects from {len(logs)} logs; report in {out_dir}"
    )


@click.command()
@click.argument("questionnaire", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option(
    "--out",
    "out_dir",
    type=click.Path(path_type=Path, file_okay=False),
    default=None,
    help="Output directory [default: <QUESTIONNAIRE stem>_stats beside it].",
)
@click.option("--points", default=7, show_default=True, help="Likert scale: scores 1…POINTS.")
def stats(questionnaire: Path, out_dir: Path | None, points: int) -> None:
    """Paired sign tests of a Likert questionnaire between strategies, with box plots.

    QUESTIONNAIRE: a CSV with the columns subject, strategy, statement, score.
    """
    from rich.console import Console

    from balancebot.analysis.questionnaire import (
        read_questionnaire,
        render_table,
        write_questionnaire_report,
    )

    if points < 2:
        raise UsageError(f"--points {points}: a scale needs at least 2 points")
    q = read_questionnaire(questionnaire, points)
    out_dir = out_dir or questionnaire.with_name(f"{questionnaire.stem}_stats")
    tests = write_questionnaire_report(q, out_dir)
    console = Console()
    console.print(render_table(tests))
    console.print(
        f"{len(q.subjects)} subjects × {len(q.strategies)} strategies × {len(q.statements)} "
        f"statements; results in {out_dir}"
    )
