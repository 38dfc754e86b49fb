"""Campaign and session reports: ``trials.csv``, ``summary.json``, ``table.md``, ``plots/``.

The same code serves simulated campaigns (results in memory) and recorded sessions
(:func:`analyse_logs` on run logs with a meta file beside each), and so do the elbow changes
between the simulated person's events (:mod:`balancebot.analysis.elbow`; a recorded session has
none).
"""

from __future__ import annotations

import csv
import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

from rich.markup import escape
from rich.table import Table

from balancebot.analysis.elbow import (
    PHASE_LABELS,
    ElbowChange,
    by_strategy,
    elbow_stats,
    log_elbow_changes,
)
from balancebot.analysis.indices import (
    INDEX_LABELS,
    INDEX_NAMES,
    SubjectInfo,
    TrialResult,
    trial_result,
)
from balancebot.analysis.plots import dz_limits_x, plot_index_boxes, plot_trial
from balancebot.analysis.runlog import RunLogError, read_run_log
from balancebot.analysis.statistics import (
    PairedSignTest,
    paired_sign_tests,
    stars,
    summarize_results,
)
from balancebot.analysis.trials import DIRECTIONS, SegmentParams, find_trials, log_trials
from balancebot.runtime.recording import write_json_atomic

TRIAL_COLUMNS: tuple[str, ...] = tuple(f.name for f in fields(TrialResult))
META_KEYS: tuple[str, ...] = ("subject", "sex", "mass_kg", "height_m", "strategy")


# --- reading recordings --------------------------------------------------------------------


def meta_path(log_path: Path | str) -> Path:
    """The meta file of a log: ``<stem>.meta.json`` beside it, else the directory's
    ``meta.json`` (a run directory holding one log)."""
    log_path = Path(log_path)
    own = log_path.with_suffix(".meta.json")
    return own if own.exists() else log_path.with_name("meta.json")


def read_meta(log_path: Path | str) -> dict[str, object]:
    """The meta file of ``log_path`` as a dict; :class:`RunLogError` if missing or malformed."""
    path = meta_path(log_path)
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise RunLogError(path, "", "no meta file beside the log") from None
    except (OSError, json.JSONDecodeError) as err:
        raise RunLogError(path, "", f"cannot read the meta file: {err}") from None
    if not isinstance(meta, dict):
        raise RunLogError(path, "", "the meta file must hold a JSON object")
    return meta


def _require(meta: Mapping[str, object], keys: Sequence[str], path: Path) -> None:
    missing = [k for k in keys if k not in meta]
    if missing:
        raise RunLogError(path, "", f"meta key {missing[0]!r} missing (needs {', '.join(keys)})")


def _subject_from_meta(meta: Mapping[str, Any], path: Path) -> SubjectInfo:
    _require(meta, META_KEYS, path)
    try:
        return SubjectInfo(
            str(meta["subject"]), str(meta["sex"]), float(meta["mass_kg"]), float(meta["height_m"])
        )
    except (TypeError, ValueError) as err:
        raise RunLogError(path, "", f"bad subject data in the meta file: {err}") from None


def example_logs(logs: Sequence[Path]) -> dict[str, Path]:
    """Per strategy, the first log holding a trial (for ``plots/example_<strategy>.png``)."""
    found: dict[str, Path] = {}
    for log in logs:
        strategy = str(read_meta(log)["strategy"])
        if strategy not in found and find_trials(read_run_log(log)):
            found[strategy] = log
    return found


@dataclass(frozen=True)
class LogAnalysis:
    """What the analysis finds in a set of run logs: every trial's indices and, per strategy,
    the elbow's changes between the simulated person's events (none for recorded sessions)."""

    results: list[TrialResult]
    elbow: dict[str, list[ElbowChange]]


def analyse_logs(
    log_paths: Iterable[Path | str],
    subjects: Mapping[str, SubjectInfo] | None = None,
    params: SegmentParams | None = None,
) -> LogAnalysis:
    """Segment every log (read once) and compute each trial's indices and elbow changes.

    Each log's meta file (see :func:`meta_path`) names ``subject`` and ``strategy``; the
    subject's ``sex``, ``mass_kg`` and ``height_m`` come from ``subjects[subject]`` when given
    there, else from the meta file. Trials are numbered 1, 2, … per subject and strategy in the
    order of the logs, then of time. The elbow changes are grouped by strategy here, from the
    meta file (:func:`~balancebot.analysis.elbow.log_elbow_changes` does not know it).
    """
    results: list[TrialResult] = []
    elbow: list[tuple[str, list[ElbowChange]]] = []
    counts: dict[tuple[str, str], int] = {}
    for log_path in log_paths:
        meta = read_meta(log_path)
        where = meta_path(log_path)
        _require(meta, ("subject", "strategy"), where)
        subject_id, strategy = str(meta["subject"]), str(meta["strategy"])
        if subjects is not None and subject_id in subjects:
            subject = subjects[subject_id]
        else:
            subject = _subject_from_meta(meta, where)
        log = read_run_log(log_path)
        for trial in log_trials(log, meta, params):
            number = counts[subject_id, strategy] = counts.get((subject_id, strategy), 0) + 1
            results.append(trial_result(log, trial, subject, strategy, number))
        elbow.append((strategy, log_elbow_changes(log, meta, params)))
    return LogAnalysis(results, by_strategy(elbow))


# --- summary ---------------------------------------------------------------------------------


def summary_dict(
    results: Sequence[TrialResult],
    config: Mapping[str, object],
    tests: Sequence[PairedSignTest] | None = None,
    elbow: Mapping[str, Sequence[ElbowChange]] | None = None,
) -> dict[str, object]:
    """The content of ``summary.json`` (None where a value is undefined); ``elbow`` holds
    ``{strategy: {direction: {phase: {n, mean_deg, min_deg, max_deg}}}}`` of ``elbow``'s
    changes (empty without)."""
    tests = paired_sign_tests(results) if tests is None else tests
    table = summarize_results(results)
    return {
        "config": dict(config),
        "results": {
            strategy: {
                direction: {
                    "n_trials": group.n_trials,
                    "n_success": group.n_success,
                    **{
                        name: {"mean": group.indices[name].mean, "std": group.indices[name].std}
                        for name in INDEX_NAMES
                    },
                }
                for direction, group in by_direction.items()
            }
            for strategy, by_direction in table.items()
        },
        "sign_tests": [
            {
                "index": t.index,
                "direction": t.direction,
                "a": t.a,
                "b": t.b,
                "n": t.test.n,
                "p_value": t.test.p_value,
            }
            for t in tests
        ],
        "elbow": {
            strategy: {
                direction: {phase: asdict(stats) for phase, stats in by_phase.items()}
                for direction, by_phase in elbow_stats(changes).items()
            }
            for strategy, changes in (elbow or {}).items()
        },
    }


def _mean_std(stat: Mapping[str, float | None]) -> str:
    mean, std = stat["mean"], stat["std"]
    if mean is None:
        return "—"
    return f"{mean:.2f}" if std is None else f"{mean:.2f} ± {std:.2f}"


def format_p(p_value: float | None) -> str:
    return "—" if p_value is None else f"{p_value:.4f} {stars(p_value)}".rstrip()


def _index_rows(summary: Mapping[str, Any]) -> list[list[str]]:
    rows = []
    for strategy, by_direction in summary["results"].items():
        for direction in DIRECTIONS:
            group = by_direction[direction]
            success = f"{group['n_success']}/{group['n_trials']}"
            indices = [_mean_std(group[name]) for name in INDEX_NAMES]
            rows.append([strategy.upper(), direction.upper(), success, *indices])
    return rows


def _test_rows(summary: Mapping[str, Any]) -> list[list[str]]:
    return [
        [
            INDEX_LABELS[t["index"]],
            t["direction"].upper(),
            f"{t['a'].upper()} vs {t['b'].upper()}",
            str(t["n"]),
            format_p(t["p_value"]),
        ]
        for t in summary["sign_tests"]
    ]


INDEX_HEADER = ("Strategy", "Direction", "Success", *(INDEX_LABELS[n] for n in INDEX_NAMES))
TEST_HEADER = ("Index", "Direction", "Strategies", "n", "p (sign test)")
ELBOW_HEADER = ("Strategy", "Direction", "Phase", "n", "Mean [°]", "Min – max [°]")


def _elbow_rows(summary: Mapping[str, Any]) -> list[list[str]]:
    return [
        [
            strategy.upper(),
            direction.upper(),
            PHASE_LABELS[phase],
            str(s["n"]),
            f"{s['mean_deg']:+.1f}",
            f"{s['min_deg']:+.1f} – {s['max_deg']:+.1f}",
        ]
        for strategy, by_direction in summary.get("elbow", {}).items()
        for direction, by_phase in by_direction.items()
        for phase, s in by_phase.items()
    ]


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return lines + ["| " + " | ".join(row) + " |" for row in rows]


def render_markdown(summary: Mapping[str, object]) -> str:
    """``table.md``: indices as mean ± std per strategy and direction, the sign tests, then
    (when the logs hold the simulated person's events) the elbow changes between them."""
    lines = ["# Balance performance per strategy", ""]
    lines += markdown_table(INDEX_HEADER, _index_rows(summary))
    lines += [
        "",
        "Mean ± standard deviation over the trials with a defined value; Δt_out only for",
        "successful trials. Success = re-entered the DZ without a step. BW = body weight m·g.",
        "",
        "## Paired sign tests",
        "",
        "Per-subject means, exact two-sided sign test, ties dropped; n = untied pairs.",
        "\\* p < 0.05, \\*\\* p < 0.01, \\*\\*\\* p < 0.001.",
        "",
    ]
    lines += markdown_table(TEST_HEADER, _test_rows(summary))
    elbow = _elbow_rows(summary)
    if elbow:
        lines += [
            "",
            "## Elbow between the person's events",
            "",
            "Change of the elbow angle over each phase of the successful trials, in degrees",
            "(+ = flexion): n, mean and range. Simulated logs only (the simulated person writes",
            "the events); carried = back without a push of their own.",
            "",
        ]
        lines += markdown_table(ELBOW_HEADER, elbow)
    return "\n".join(lines) + "\n"


def render_table(summary: Mapping[str, object]) -> Table:
    """The indices table for the terminal (``rich.console.Console().print(...)``)."""
    table = Table(title="Balance performance (mean ± std)")
    for k, name in enumerate(INDEX_HEADER):
        table.add_column(escape(name), justify="left" if k < 2 else "right")
    for row in _index_rows(summary):
        table.add_row(*row)
    return table


# --- files -----------------------------------------------------------------------------------


def _cell(value: object) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "1" if value else "0"
    return f"{value:.6g}" if isinstance(value, float) else str(value)


def write_trials_csv(path: Path | str, results: Sequence[TrialResult]) -> Path:
    """One row per trial, columns :data:`TRIAL_COLUMNS`, empty cells where undefined,
    ``success`` as 1/0, numbers to 6 significant digits."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(TRIAL_COLUMNS)
        for r in results:
            writer.writerow([_cell(getattr(r, c)) for c in TRIAL_COLUMNS])
    return path


def plot_example(log_path: Path | str, strategy: str, out_path: Path | str) -> Path:
    """Four-panel figure of one trial of ``log_path`` (of those :func:`log_trials` finds): its
    first success, else its first trial."""
    log = read_run_log(log_path)
    meta = read_meta(log_path) if meta_path(log_path).exists() else {}
    trials = log_trials(log, meta)
    if not trials:
        raise RunLogError(log_path, "dz_state", "no trial in this log to plot")
    trial = next((t for t in trials if t.success), trials[0])
    subject = meta.get("subject", Path(log_path).stem)
    title = (
        f"{subject} · {strategy.upper()} · {trial.direction.upper()} · trial "
        f"{meta.get('trial', trial.number)}"
        f" ({'success' if trial.success else 'failed: ' + trial.outcome})"
    )
    return plot_trial(log, trial, out_path, title, dz_x=dz_limits_x(log, trials))


def write_report(
    out_dir: Path | str,
    results: list[TrialResult],
    config: dict,
    example_logs: dict[str, Path] | None = None,
    elbow: Mapping[str, Sequence[ElbowChange]] | None = None,
) -> dict[str, object]:
    """Write ``trials.csv``, ``summary.json``, ``table.md`` and ``plots/``; return the summary.

    ``example_logs`` maps a strategy to a run log whose example trial is plotted as
    ``plots/example_<strategy>.png``; every index gets ``plots/box_<index>.png``. ``elbow``
    (:attr:`LogAnalysis.elbow`) adds the elbow changes per strategy to the summary and the table.
    """
    out_dir = Path(out_dir)
    tests = paired_sign_tests(results)
    summary = summary_dict(results, config, tests, elbow)
    write_trials_csv(out_dir / "trials.csv", results)
    write_json_atomic(out_dir / "summary.json", summary)
    (out_dir / "table.md").write_text(render_markdown(summary), encoding="utf-8")
    for strategy, log_path in (example_logs or {}).items():
        plot_example(log_path, strategy, out_dir / "plots" / f"example_{strategy}.png")
    for index in INDEX_NAMES:
        plot_index_boxes(results, index, out_dir / "plots" / f"box_{index}.png", tests)
    return summary
