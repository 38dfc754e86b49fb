"""Likert questionnaires: read and validate the answers, paired sign tests between strategies.

The CSV holds one answer per row with the columns ``subject``, ``strategy``, ``statement`` and
``score`` (an integer 1…``points``); other columns are ignored, lines starting with ``#`` are
comments. Every subject must score every strategy on every statement. Per statement and pair
of strategies (a, b), the subjects' paired scores are compared with the same exact two-sided
sign test as the performance indices (:func:`balancebot.analysis.statistics.sign_test`).
"""

from __future__ import annotations

import csv
import itertools
import math
import textwrap
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from rich.markup import escape
from rich.table import Table

from balancebot.analysis.plots import draw_bracket, save_figure
from balancebot.analysis.report import format_p, markdown_table
from balancebot.analysis.statistics import SignTest, sign_test, stars, strategy_order
from balancebot.core.errors import BalancebotError
from balancebot.runtime.recording import write_json_atomic

COLUMNS: tuple[str, ...] = ("subject", "strategy", "statement", "score")


class QuestionnaireError(BalancebotError):
    """A questionnaire file is unreadable or invalid (names the line and column)."""

    def __init__(self, path: Path | str, where: str, problem: str):
        self.path, self.where, self.problem = str(path), where, problem
        super().__init__(f"{self.path}: {where}: {problem}" if where else f"{self.path}: {problem}")


@dataclass(frozen=True)
class Questionnaire:
    """Validated answers: ``scores[statement, strategy, subject]`` on a 1…``points`` scale."""

    path: Path
    points: int
    statements: tuple[str, ...]  # in the order of the file
    strategies: tuple[str, ...]  # display order (statistics.strategy_order)
    subjects: tuple[str, ...]  # in the order of the file
    scores: Mapping[tuple[str, str, str], int]

    def column(self, statement: str, strategy: str) -> list[int]:
        """The scores of ``strategy`` on ``statement``, one per subject in :attr:`subjects`."""
        return [self.scores[statement, strategy, s] for s in self.subjects]


@dataclass(frozen=True)
class StatementTest:
    """The sign test of one statement between strategies ``a`` and ``b`` (n_plus: a > b)."""

    statement: str
    a: str
    b: str
    test: SignTest


def _rows(path: Path) -> list[tuple[int, list[str]]]:
    """(line number, cells) of the non-empty, non-comment lines."""
    try:
        lines = path.read_text(encoding="utf-8-sig").splitlines()
    except (OSError, UnicodeDecodeError) as err:
        raise QuestionnaireError(path, "", f"cannot read: {err}") from None
    return [
        (k, [c.strip() for c in row])
        for k, row in enumerate(csv.reader(lines), start=1)
        if row and any(c.strip() for c in row) and not row[0].lstrip().startswith("#")
    ]


def _score(path: Path, line: int, cell: str, points: int) -> int:
    where = f"line {line}, column 'score'"
    try:
        value = float(cell)
    except ValueError:
        raise QuestionnaireError(path, where, f"{cell!r} is not an integer") from None
    if not (math.isfinite(value) and value == int(value)):
        raise QuestionnaireError(path, where, f"{cell!r} is not an integer")
    if not 1 <= value <= points:
        raise QuestionnaireError(path, where, f"{int(value)} is outside the scale 1–{points}")
    return int(value)


def _check_complete(q: Questionnaire) -> None:
    missing = [
        (subject, strategy, statement)
        for statement in q.statements
        for subject in q.subjects
        for strategy in q.strategies
        if (statement, strategy, subject) not in q.scores
    ]
    if missing:
        subject, strategy, statement = missing[0]
        more = f" (and {len(missing) - 1} more missing answers)" if len(missing) > 1 else ""
        raise QuestionnaireError(
            q.path,
            f"subject {subject!r}",
            f"no score for strategy {strategy!r} on statement {statement!r}{more}",
        )


def read_questionnaire(path: Path | str, points: int = 7) -> Questionnaire:
    """Read and validate ``path`` (module docstring); :class:`QuestionnaireError` otherwise."""
    path = Path(path)
    rows = _rows(path)
    if not rows:
        raise QuestionnaireError(path, "", "empty file (no header)")
    (header_line, header), body = rows[0], rows[1:]
    names = [h.lower() for h in header]
    absent = [c for c in COLUMNS if c not in names]
    if absent:
        raise QuestionnaireError(
            path,
            f"line {header_line}",
            f"column {absent[0]!r} missing (needs {', '.join(COLUMNS)})",
        )
    index = {c: names.index(c) for c in COLUMNS}
    scores: dict[tuple[str, str, str], int] = {}
    first_line: dict[tuple[str, str, str], int] = {}
    for line, row in body:
        if len(row) != len(header):
            raise QuestionnaireError(
                path, f"line {line}", f"{len(row)} cells, the header has {len(header)}"
            )
        for column in COLUMNS:
            if not row[index[column]]:
                raise QuestionnaireError(path, f"line {line}, column {column!r}", "empty cell")
        subject, statement = row[index["subject"]], row[index["statement"]]
        key = (statement, row[index["strategy"]].lower(), subject)
        if key in scores:
            raise QuestionnaireError(
                path, f"line {line}", f"second answer of {subject!r} for {key[1]!r} on "
                f"{statement!r} (first on line {first_line[key]})",
            )  # fmt: skip
        scores[key] = _score(path, line, row[index["score"]], points)
        first_line[key] = line
    if not scores:
        raise QuestionnaireError(path, "", "no answers below the header")
    strategies = tuple(strategy_order(k[1] for k in scores))
    if len(strategies) < 2:
        raise QuestionnaireError(path, "column 'strategy'", "needs two strategies to compare")
    q = Questionnaire(
        path=path,
        points=points,
        statements=tuple(dict.fromkeys(k[0] for k in scores)),
        strategies=strategies,
        subjects=tuple(dict.fromkeys(k[2] for k in scores)),
        scores=scores,
    )
    _check_complete(q)
    return q


def statement_tests(q: Questionnaire) -> list[StatementTest]:
    """A sign test per statement and pair of strategies, in file × display order."""
    return [
        StatementTest(statement, a, b, sign_test(q.column(statement, a), q.column(statement, b)))
        for statement in q.statements
        for a, b in itertools.combinations(q.strategies, 2)
    ]


def _quartiles(scores: Sequence[int]) -> dict[str, float]:
    q1, median, q3 = np.percentile(scores, (25, 50, 75))
    return {
        "median": float(median),
        "q1": float(q1),
        "q3": float(q3),
        "mean": float(np.mean(scores)),
    }


def summary_dict(q: Questionnaire, tests: Sequence[StatementTest]) -> dict[str, object]:
    """The content of ``questionnaire.json``: per statement and strategy the median, quartiles
    and mean; the sign tests (p None when every pair is tied)."""
    return {
        "source": str(q.path),
        "scale": [1, q.points],
        "n_subjects": len(q.subjects),
        "scores": {
            statement: {s: _quartiles(q.column(statement, s)) for s in q.strategies}
            for statement in q.statements
        },
        "sign_tests": [
            {
                "statement": t.statement,
                "a": t.a,
                "b": t.b,
                "n": t.test.n,
                "n_plus": t.test.n_plus,
                "n_minus": t.test.n_minus,
                "p_value": t.test.p_value,
            }
            for t in tests
        ],  # fmt: skip
    }


def _fmt(score: float) -> str:
    return f"{score:g}"


def _score_rows(q: Questionnaire) -> list[list[str]]:
    rows = []
    for statement in q.statements:
        cells = []
        for strategy in q.strategies:
            s = _quartiles(q.column(statement, strategy))
            cells.append(f"{_fmt(s['median'])} [{_fmt(s['q1'])}–{_fmt(s['q3'])}]")
        rows.append([statement, *cells])
    return rows


def _test_rows(tests: Sequence[StatementTest]) -> list[list[str]]:
    return [
        [t.statement, f"{t.a.upper()} vs {t.b.upper()}", str(t.test.n), str(t.test.n_plus),
         str(t.test.n_minus), format_p(t.test.p_value)]
        for t in tests
    ]  # fmt: skip


def _md_row(row: list[str]) -> list[str]:
    return [cell.replace("|", "\\|") for cell in row]


TEST_HEADER = ("Statement", "Strategies", "n", "n+", "n−", "p (sign test)")


def render_markdown(q: Questionnaire, tests: Sequence[StatementTest]) -> str:
    """``questionnaire.md``: median [quartiles] per statement and strategy, then the tests."""
    lines = [f"# Questionnaire ({q.path.name})", ""]
    header = ("Statement", *(s.upper() for s in q.strategies))
    lines += markdown_table(header, [_md_row(row) for row in _score_rows(q)])
    lines += [
        "",
        f"Median [first–third quartile] of the scores (1–{q.points}) of {len(q.subjects)} "
        "subjects.",
        "",
        "## Paired sign tests",
        "",
        "Per statement: the subjects' paired scores, exact two-sided sign test, ties dropped;",
        "n = untied pairs, n+ = subjects who scored the first strategy higher, n− lower.",
        "No correction for multiple comparisons.",
        "\\* p < 0.05, \\*\\* p < 0.01, \\*\\*\\* p < 0.001.",
        "",
    ]
    lines += markdown_table(TEST_HEADER, [_md_row(row) for row in _test_rows(tests)])
    return "\n".join(lines) + "\n"


def render_table(tests: Sequence[StatementTest]) -> Table:
    """The sign tests for the terminal (``rich.console.Console().print(...)``)."""
    table = Table(title="Questionnaire: paired sign tests")
    for k, name in enumerate(TEST_HEADER):
        table.add_column(escape(name), justify="left" if k < 2 else "right")
    for row in _test_rows(tests):
        table.add_row(*(escape(cell) for cell in row))
    return table


def plot_statements(q: Questionnaire, tests: Sequence[StatementTest], out_path: Path | str) -> Path:
    """Box plots of the scores per strategy, one panel per statement, with each answer, the
    mean, and brackets with stars over the significant sign tests (p < 0.05), to a PNG."""
    n_cols = min(4, len(q.statements))
    n_rows = math.ceil(len(q.statements) / n_cols)
    fig = Figure(figsize=(1.2 + n_cols * (0.9 + 0.8 * len(q.strategies)), 0.6 + 3.6 * n_rows),
                 layout="constrained")  # fmt: skip
    axes = fig.subplots(n_rows, n_cols, sharey=True, squeeze=False).ravel()
    rng = np.random.default_rng(0)  # jitter of the answer markers only
    positions = range(1, len(q.strategies) + 1)
    handles = []
    for ax, statement in zip(axes, q.statements, strict=False):
        data = [q.column(statement, s) for s in q.strategies]
        boxes = ax.boxplot(data, showmeans=True, showfliers=False, widths=0.5)
        for x, scores in zip(positions, data, strict=True):
            jitter = x + rng.uniform(-0.12, 0.12, len(scores))
            dots = ax.scatter(jitter, scores, s=10, color="tab:gray", alpha=0.5, zorder=3)
        handles = [boxes["medians"][0], boxes["means"][0], dots]
        level = q.points + 0.1
        for t in tests:
            mark = stars(t.test.p_value)
            if t.statement == statement and mark:
                level += 0.6
                x_a, x_b = q.strategies.index(t.a) + 1, q.strategies.index(t.b) + 1
                draw_bracket(ax, x_a, x_b, level, 0.15, mark)
        ax.set_xticks(positions, [s.upper() for s in q.strategies])
        ax.set_title("\n".join(textwrap.wrap(statement, 32)), fontsize="medium")
        ax.grid(axis="y", alpha=0.3)
    for ax in axes[len(q.statements) :]:
        ax.set_visible(False)
    top = q.points + 0.6 + 0.6 * len(list(itertools.combinations(q.strategies, 2)))
    axes[0].set_ylim(0.5, top)
    axes[0].set_yticks(range(1, q.points + 1))
    for ax in axes[::n_cols]:
        ax.set_ylabel(f"score [points, 1–{q.points}]")
    for ax in axes[(n_rows - 1) * n_cols :]:
        ax.set_xlabel("strategy")
    fig.legend(handles, ["median", "mean", "answer"], loc="outside lower center", ncols=3)
    return save_figure(fig, out_path)


def write_questionnaire_report(q: Questionnaire, out_dir: Path | str) -> list[StatementTest]:
    """Write ``questionnaire.md``, ``questionnaire.json`` and ``plots/questionnaire.png``."""
    out_dir = Path(out_dir)
    tests = statement_tests(q)
    write_json_atomic(out_dir / "questionnaire.json", summary_dict(q, tests))
    (out_dir / "questionnaire.md").write_text(render_markdown(q, tests), encoding="utf-8")
    plot_statements(q, tests, out_dir / "plots" / "questionnaire.png")
    return tests
