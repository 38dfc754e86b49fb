"""Summaries and the paired sign test, against scipy and against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.stats import binomtest

from balancebot.analysis.indices import TrialResult
from balancebot.analysis.statistics import (
    paired_sign_tests,
    sign_test,
    stars,
    strategy_order,
    subject_means,
    summarize,
    summarize_results,
)


def _result(
    subject: str, strategy: str, direction: str, trial: int, **indices: object
) -> TrialResult:
    values = {"dt_out_s": 1.0, "dmax_cm": 2.0, "fmax_x_pct": 5.0, "fmax_z_pct": 3.0} | indices
    return TrialResult(
        subject, "f", 60.0, 1.65, strategy, direction, trial,
        success=values["dt_out_s"] is not None, **values,
    )  # fmt: skip


def test_ten_of_twelve_positive_is_p_0_0386() -> None:
    a = [2.0] * 10 + [0.0] * 2
    b = [1.0] * 12
    test = sign_test(a, b)
    assert (test.n, test.n_plus, test.n_minus) == (12, 10, 2)
    # P(X ≤ 2 or X ≥ 10), X ~ B(12, 1/2) = 2 (1 + 12 + 66) / 4096
    assert test.p_value == pytest.approx(158 / 4096) and round(test.p_value, 4) == 0.0386


def test_sign_test_matches_scipy_on_known_data() -> None:
    a = [3.1, 2.4, 5.0, 1.2, 4.4, 2.2, 3.3, 2.9, 4.1, 3.0]
    b = [2.0, 2.5, 3.1, 1.2, 3.9, 2.0, 1.1, 3.0, 2.2, 1.0]  # one tie (1.2), two a < b
    test = sign_test(a, b)
    assert (test.n, test.n_plus, test.n_minus) == (9, 7, 2)
    assert test.p_value == pytest.approx(binomtest(7, 9, 0.5).pvalue)


def test_undefined_pairs_and_ties_are_dropped() -> None:
    test = sign_test([1.0, None, 2.0, math.nan, 5.0], [0.0, 1.0, 2.0, 1.0, 4.0])
    assert (test.n, test.n_plus, test.n_minus) == (2, 2, 0) and test.p_value == pytest.approx(0.5)
    assert sign_test([1.0, 2.0], [1.0, 2.0]).p_value is None
    with pytest.raises(ValueError, match="length"):
        sign_test([1.0], [1.0, 2.0])


@given(st.lists(st.tuples(st.integers(-5, 5), st.integers(-5, 5)), max_size=30))
def test_sign_test_is_symmetric_and_exact(pairs: list[tuple[int, int]]) -> None:
    a, b = [float(x) for x, _ in pairs], [float(y) for _, y in pairs]
    ab, ba = sign_test(a, b), sign_test(b, a)
    assert (ab.n, ab.n_plus, ab.n_minus) == (ba.n, ba.n_minus, ba.n_plus)
    assert ab.p_value == ba.p_value
    if ab.n:
        assert ab.p_value == pytest.approx(binomtest(ab.n_plus, ab.n).pvalue)


def test_stars() -> None:
    assert [stars(p) for p in (0.2, 0.05, 0.049, 0.0099, 0.0009, None)] == [
        "", "", "*", "**", "***", "",
    ]  # fmt: skip


def test_summaries_ignore_undefined_values() -> None:
    s = summarize([1.0, None, 3.0, math.nan])
    assert (s.mean, s.n) == (2.0, 2) and s.std == pytest.approx(np.std([1.0, 3.0], ddof=1))
    assert summarize([4.0]).std is None and summarize([]).mean is None


def test_summaries_per_strategy_and_direction() -> None:
    results = [
        _result("S1", "hwa", "fwd", 1, dt_out_s=None, dmax_cm=9.0),
        _result("S1", "hwa", "fwd", 2, dt_out_s=None, dmax_cm=7.0),
        _result("S1", "fsa", "fwd", 1, dt_out_s=2.0),
        _result("S1", "fsa", "bwd", 2, dt_out_s=4.0),
    ]
    table = summarize_results(results)
    assert list(table) == ["fsa", "hwa"] and list(table["hwa"]) == ["fwd", "bwd"]
    hwa = table["hwa"]["fwd"]
    assert (hwa.n_trials, hwa.n_success) == (2, 0)
    assert hwa.indices["dt_out_s"].mean is None and hwa.indices["dmax_cm"].mean == 8.0
    assert table["hwa"]["bwd"].n_trials == 0
    assert table["fsa"]["bwd"].indices["dt_out_s"].mean == 4.0


def test_strategy_order_puts_the_study_first() -> None:
    assert strategy_order(["hwa", "zzz", "MBA", "fsa", "hwa"]) == ["fsa", "MBA", "hwa", "zzz"]


def test_paired_tests_use_per_subject_means() -> None:
    # 12 subjects, two trials each: MBA's D_max is below FSA's for 11 of them, tied for one.
    results = []
    for k in range(12):
        s = f"S{k:02d}"
        fsa = 3.0 if k else 2.0
        results += [_result(s, "fsa", "fwd", n, dmax_cm=fsa + d) for n, d in ((1, 0.5), (2, -0.5))]
        results += [_result(s, "mba", "fwd", n, dmax_cm=2.0) for n in (1, 2)]
    assert subject_means(results, "dmax_cm", "fsa", "fwd")["S05"] == 3.0
    tests = {(t.index, t.direction): t for t in paired_sign_tests(results)}
    assert len(tests) == 4 * 2  # every index and direction, one pair
    dmax = tests["dmax_cm", "fwd"]
    assert (dmax.a, dmax.b) == ("fsa", "mba")
    assert (dmax.test.n, dmax.test.n_plus) == (11, 11)
    assert dmax.test.p_value == pytest.approx(2 / 2**11) and stars(dmax.test.p_value) == "***"
    assert tests["dt_out_s", "fwd"].test.p_value is None  # all tied
    assert tests["dmax_cm", "bwd"].test.n == 0  # no backward trials
