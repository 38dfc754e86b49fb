"""Cohorts of any size, down to one subject, are valid subjects."""

from __future__ import annotations

import pytest

from balancebot.sim.population import PopulationParams, draw_population


@pytest.mark.parametrize(("n_women", "n_men"), [(1, 0), (0, 1), (1, 1), (2, 1)])
def test_small_cohorts_are_valid(n_women: int, n_men: int) -> None:
    params = PopulationParams(n_women=n_women, n_men=n_men)
    cohort = draw_population(3, params)
    assert [vs.profile.sex for vs in cohort] == ["f"] * n_women + ["m"] * n_men
    if n_women + n_men == 1:  # one draw: the sex-offset mean of the study's population
        sign = 1.0 if n_men else -1.0
        assert cohort[0].profile.mass == pytest.approx(
            params.mass_kg[0] + sign * params.sex_mass_offset_kg, abs=0.1
        )
