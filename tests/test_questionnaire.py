"""Likert questionnaires: the sign test against scipy on known answers, the files ``stats``
writes, and a message naming the line and column for each kind of bad CSV."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner
from scipy.stats import binomtest

from balancebot.analysis.questionnaire import (
    QuestionnaireError,
    read_questionnaire,
    statement_tests,
)
from balancebot.cli.report import stats

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "questionnaire.csv"
HEADER = "subject,strategy,statement,score"
#: Per subject: (MBA, FSA) scores on "helped". MBA higher for 7, lower for 1, tied for 2.
HELPED = [(6, 4), (7, 5), (5, 3), (6, 6), (7, 2), (5, 4), (4, 5), (6, 3), (7, 7), (6, 5)]


def write_csv(path: Path, lines: list[str]) -> Path:
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def known_answers(path: Path) -> Path:
    """Ten subjects, two strategies, two statements ("safe": everyone scores MBA 6, FSA 5)."""
    lines = ["# made-up answers for the test", HEADER]
    for k, (mba, fsa) in enumerate(HELPED, start=1):
        lines += [f"P{k},mba,helped,{mba}", f"P{k},fsa,helped,{fsa}"]
        lines += [f"P{k},MBA,safe,6", f"P{k},fsa,safe,5"]
    return write_csv(path, lines)


def test_sign_test_matches_scipy(tmp_path: Path) -> None:
    q = read_questionnaire(known_answers(tmp_path / "q.csv"))
    assert q.strategies == ("fsa", "mba") and q.statements == ("helped", "safe")
    assert q.subjects == tuple(f"P{k}" for k in range(1, 11))
    tests = {t.statement: t for t in statement_tests(q)}
    helped = tests["helped"]
    assert (helped.a, helped.b) == ("fsa", "mba")
    # fsa − mba: 1 positive, 7 negative, 2 ties dropped
    assert (helped.test.n, helped.test.n_plus, helped.test.n_minus) == (8, 1, 7)
    assert helped.test.p_value == pytest.approx(binomtest(1, 8, 0.5).pvalue)
    assert helped.test.p_value == pytest.approx(18 / 256)  # 2 · (1 + 8) / 2⁸
    safe = tests["safe"]
    assert (safe.test.n, safe.test.n_minus) == (10, 10)
    assert safe.test.p_value == pytest.approx(binomtest(0, 10, 0.5).pvalue)
    assert safe.test.p_value == pytest.approx(2 / 1024)


def test_stats_writes_table_json_and_plot(tmp_path: Path) -> None:
    out = tmp_path / "out"
    result = CliRunner().invoke(stats, [str(known_answers(tmp_path / "q.csv")), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "paired sign tests" in result.output and "10 subjects × 2 strategies" in result.output
    table = (out / "questionnaire.md").read_text()
    assert "| helped | 4.5 [3.25–5] | 6 [5.25–6.75] |" in table
    assert "| safe | FSA vs MBA | 10 | 0 | 10 | 0.0020 ** |" in table
    summary = json.loads((out / "questionnaire.json").read_text())
    assert summary["scores"]["safe"]["mba"]["median"] == 6.0
    assert summary["sign_tests"][0]["p_value"] == pytest.approx(18 / 256)
    assert (out / "plots" / "questionnaire.png").stat().st_size > 10_000


def test_the_example_file_is_valid() -> None:
    q = read_questionnaire(EXAMPLE)
    assert (len(q.subjects), q.strategies, len(q.statements)) == (12, ("fsa", "mba", "hwa"), 4)
    assert len(statement_tests(q)) == 12


@pytest.mark.parametrize(
    ("lines", "message"),
    [
        ([], "empty file"),
        (["subject,strategy,score", "P1,fsa,5"],
         "line 1: column 'statement' missing (needs subject, strategy, statement, score)"),
        ([HEADER, "P1,fsa,helped,5", "P1,mba,helped,4.5"],
         "line 3, column 'score': '4.5' is not an integer"),
        ([HEADER, "P1,fsa,helped,five"], "line 2, column 'score': 'five' is not an integer"),
        ([HEADER, "P1,fsa,helped,5", "P1,mba,helped,8"],
         "line 3, column 'score': 8 is outside the scale 1–7"),
        ([HEADER, "P1,fsa,helped,0"], "line 2, column 'score': 0 is outside the scale 1–7"),
        ([HEADER, "P1,fsa,helped,5", ",mba,helped,4"], "line 3, column 'subject': empty cell"),
        ([HEADER, "P1,fsa,helped,5", "P1,mba,helped"], "line 3: 3 cells, the header has 4"),
        ([HEADER, "P1,fsa,helped,5", "P1,FSA,helped,6"],
         "line 3: second answer of 'P1' for 'fsa' on 'helped' (first on line 2)"),
        ([HEADER, "P1,fsa,helped,5", "P2,fsa,helped,6"],
         "column 'strategy': needs two strategies to compare"),
        ([HEADER, "P1,fsa,helped,5", "P1,mba,helped,6", "P2,fsa,helped,6"],
         "subject 'P2': no score for strategy 'mba' on statement 'helped'"),
        ([HEADER, "P1,fsa,a,5", "P1,mba,a,6", "P2,fsa,b,6"],
         "subject 'P2': no score for strategy 'fsa' on statement 'a' (and 4 more missing"),
    ],
)  # fmt: skip
def test_bad_csv_names_the_problem(tmp_path: Path, lines: list[str], message: str) -> None:
    path = write_csv(tmp_path / "bad.csv", lines)
    with pytest.raises(QuestionnaireError) as err:
        read_questionnaire(path)
    assert str(err.value).startswith(f"{path}: ")
    assert message in str(err.value)


def test_stats_reports_a_bad_csv_without_a_traceback(tmp_path: Path) -> None:
    path = write_csv(tmp_path / "bad.csv", [HEADER, "P1,fsa,helped,9"])
    result = CliRunner().invoke(stats, [str(path)])
    assert result.exit_code != 0 and isinstance(result.exception, QuestionnaireError)
    assert "line 2, column 'score': 9 is outside the scale 1–7" in str(result.exception)
    assert not (tmp_path / "bad_stats").exists()
