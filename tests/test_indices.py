"""The study's indices on constructed trials with known duration, depth and forces."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from test_trials import BWD_KNOTS, FORCE_GAIN, FWD_KNOTS, FWD_X, synthetic_log

from balancebot.analysis.indices import (
    GRAVITY_M_S2,
    SubjectInfo,
    TrialResult,
    dmax_cm,
    trial_result,
)
from balancebot.analysis.runlog import read_run_log
from balancebot.analysis.trials import find_trials
from balancebot.runtime.recording import RunLog

SUBJECT = SubjectInfo("S01", "f", 65.0, 1.70)
BODY_WEIGHT_N = 65.0 * GRAVITY_M_S2


def _result(path: Path) -> TrialResult:
    log = read_run_log(path)
    (trial,) = find_trials(log)
    return trial_result(log, trial, SUBJECT, "fsa", number=3)


def test_forward_trial_indices(tmp_path: Path) -> None:
    r = _result(synthetic_log(tmp_path / "fwd.csv", FWD_KNOTS))
    assert (r.subject, r.sex, r.mass_kg, r.height_m) == ("S01", "f", 65.0, 1.70)
    assert (r.strategy, r.direction, r.trial, r.success) == ("fsa", "fwd", 3, True)
    assert r.dt_out_s == pytest.approx(1.5)
    assert r.dmax_cm == pytest.approx(4.0)
    assert r.fmax_x_pct == pytest.approx(100 * FORCE_GAIN * 0.04 / BODY_WEIGHT_N)
    assert r.fmax_z_pct == pytest.approx(0.4 * r.fmax_x_pct)


def test_backward_trial_indices(tmp_path: Path) -> None:
    r = _result(synthetic_log(tmp_path / "bwd.csv", BWD_KNOTS))
    assert r.direction == "bwd" and r.success
    assert r.dt_out_s == pytest.approx(1.0)
    assert r.dmax_cm == pytest.approx(3.0)
    assert r.fmax_x_pct == pytest.approx(100 * FORCE_GAIN * r.dmax_cm / 100 / BODY_WEIGHT_N)


def test_failed_trial_counts_only_until_the_step(tmp_path: Path) -> None:
    # 6 cm deep at 3.0 s, but the person steps at 2.5 s (3 cm deep): later rows do not count.
    knots = [(0.0, 0.0), (1.0, 0.0), (2.0, FWD_X), (3.0, FWD_X + 0.06), (3.5, 0.0), (5.0, 0.0)]
    r = _result(synthetic_log(tmp_path / "step.csv", knots, steps_s=[2.5]))
    assert not r.success and r.dt_out_s is None
    assert r.dmax_cm == pytest.approx(3.0)
    assert r.fmax_x_pct == pytest.approx(100 * FORCE_GAIN * 0.03 / BODY_WEIGHT_N)


def test_unrecorded_force_and_depth_are_undefined(tmp_path: Path) -> None:
    path = tmp_path / "bare.csv"
    with RunLog(path) as log:
        for k in range(40):
            out = 10 <= k < 30
            log.write({"t": 0.01 * k, "cop_x": 0.0, "dz_state": 2 if out else 0, "fault": ""})
    r = _result(path)
    assert r.success and r.dt_out_s == pytest.approx(0.2)
    assert (r.dmax_cm, r.fmax_x_pct, r.fmax_z_pct) == (None, None, None)


def test_dmax_is_zero_for_a_step_inside_the_dz(tmp_path: Path) -> None:
    path = synthetic_log(tmp_path / "inside.csv", [(0.0, 0.0), (2.0, 0.0)], steps_s=[1.0])
    log = read_run_log(path)
    (trial,) = find_trials(log)
    assert trial.outcome == "step" and dmax_cm(log, trial) == 0.0


def test_trial_result_has_exactly_the_study_fields() -> None:
    assert [f.name for f in dataclasses.fields(TrialResult)] == [
        "subject", "sex", "mass_kg", "height_m", "strategy", "direction", "trial", "success",
        "dt_out_s", "dmax_cm", "fmax_x_pct", "fmax_z_pct",
    ]  # fmt: skip
    with pytest.raises(dataclasses.FrozenInstanceError):
        TrialResult(*(["x"] * 12)).dmax_cm = 1.0  # type: ignore[misc]


@pytest.mark.parametrize("mass_kg", [0.0, -60.0, np.nan])
def test_subject_needs_a_body_mass(mass_kg: float) -> None:
    with pytest.raises(ValueError, match="body mass"):
        SubjectInfo("S02", "m", mass_kg, 1.80)
