"""Summaries per strategy × direction and the paired sign test between strategies.

The sign test is the study's: per subject, the mean of an index over their trials with each
strategy; the signs of the paired differences a − b, ties dropped, are tested with an exact
two-sided binomial test (p = 1/2).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.stats import binomtest

from balancebot.analysis.indices import INDEX_NAMES, TrialResult
from balancebot.analysis.trials import DIRECTIONS

#: Display order of the known strategies; others follow alphabetically.
STRATEGY_ORDER: tuple[str, ...] = ("transparent", "fsa", "mba", "hwa")


@dataclass(frozen=True)
class Summary:
    """Mean and sample standard deviation (ddof = 1) of the defined values; None if too few."""

    mean: float | None
    std: float | None
    n: int


@dataclass(frozen=True)
class GroupSummary:
    """One strategy × direction: trial counts and a :class:`Summary` per index."""

    n_trials: int
    n_success: int
    indices: Mapping[str, Summary]


@dataclass(frozen=True)
class SignTest:
    """Paired sign test: untied pairs, how many a > b and a < b, exact two-sided p."""

    n: int
    n_plus: int
    n_minus: int
    p_value: float | None  # None when every pair is tied or undefined


@dataclass(frozen=True)
class PairedSignTest:
    """A sign test of one index in one direction between strategies ``a`` and ``b``."""

    index: str
    direction: str
    a: str
    b: str
    test: SignTest


def _defined(values: Iterable[float | None]) -> np.ndarray:
    array = np.array([math.nan if v is None else v for v in values], dtype=float)
    return array[np.isfinite(array)]


def summarize(values: Iterable[float | None]) -> Summary:
    """Mean, std and count of ``values``, ignoring None and NaN."""
    v = _defined(values)
    return Summary(
        mean=float(v.mean()) if v.size else None,
        std=float(v.std(ddof=1)) if v.size >= 2 else None,
        n=int(v.size),
    )


def strategy_order(names: Iterable[str]) -> list[str]:
    """Distinct strategy names: the known ones in :data:`STRATEGY_ORDER`, then the rest."""
    distinct = set(names)

    def key(name: str) -> tuple[int, str]:
        low = name.lower()
        return (STRATEGY_ORDER.index(low) if low in STRATEGY_ORDER else len(STRATEGY_ORDER), low)

    return sorted(distinct, key=key)


def summarize_results(results: Sequence[TrialResult]) -> dict[str, dict[str, GroupSummary]]:
    """``{strategy: {direction: GroupSummary}}`` for every strategy present, both directions."""
    table: dict[str, dict[str, GroupSummary]] = {}
    for strategy in strategy_order(r.strategy for r in results):
        table[strategy] = {}
        for direction in DIRECTIONS:
            group = [r for r in results if r.strategy == strategy and r.direction == direction]
            table[strategy][direction] = GroupSummary(
                n_trials=len(group),
                n_success=sum(r.success for r in group),
                indices={i: summarize(getattr(r, i) for r in group) for i in INDEX_NAMES},
            )
    return table


def subject_means(
    results: Sequence[TrialResult], index: str, strategy: str, direction: str
) -> dict[str, float]:
    """Per subject, the mean of ``index`` over their trials (subjects with no defined value
    are left out)."""
    means: dict[str, float] = {}
    for subject in dict.fromkeys(r.subject for r in results):
        values = _defined(
            getattr(r, index)
            for r in results
            if r.subject == subject and r.strategy == strategy and r.direction == direction
        )
        if values.size:
            means[subject] = float(values.mean())
    return means


def sign_test(a: Sequence[float | None], b: Sequence[float | None]) -> SignTest:
    """Exact two-sided sign test on the paired differences ``a[i] − b[i]``.

    Pairs with an undefined member (None, NaN) and ties are dropped.
    """
    if len(a) != len(b):
        raise ValueError(f"paired samples differ in length: {len(a)} vs {len(b)}")
    pairs = [
        (x, y)
        for x, y in zip(a, b, strict=True)
        if x is not None and y is not None and _defined((x, y)).size == 2
    ]
    n_plus = sum(x > y for x, y in pairs)
    n_minus = sum(x < y for x, y in pairs)
    n = n_plus + n_minus
    p = binomtest(n_plus, n, 0.5, alternative="two-sided").pvalue if n else None
    return SignTest(n=n, n_plus=n_plus, n_minus=n_minus, p_value=None if p is None else float(p))


def paired_sign_tests(results: Sequence[TrialResult]) -> list[PairedSignTest]:
    """Sign tests for every index, direction and pair of strategies present in ``results``."""
    tests: list[PairedSignTest] = []
    pairs = list(itertools.combinations(strategy_order(r.strategy for r in results), 2))
    for index in INDEX_NAMES:
        for direction in DIRECTIONS:
            for a, b in pairs:
                mean_a = subject_means(results, index, a, direction)
                mean_b = subject_means(results, index, b, direction)
                both = [s for s in mean_a if s in mean_b]
                test = sign_test([mean_a[s] for s in both], [mean_b[s] for s in both])
                tests.append(PairedSignTest(index, direction, a, b, test))
    return tests


def stars(p_value: float | None) -> str:
    """``***`` p < 0.001, ``**`` p < 0.01, ``*`` p < 0.05, else ``""``."""
    if p_value is None:
        return ""
    return next(
        (s for s, level in (("***", 1e-3), ("**", 1e-2), ("*", 0.05)) if p_value < level), ""
    )
