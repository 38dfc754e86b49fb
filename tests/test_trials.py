"""Trial segmentation on constructed logs with known exits, re-entries, steps and chatter.

``synthetic_log`` is shared with the other analysis tests.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pytest

from balancebot.analysis.runlog import RunLogError, read_run_log
from balancebot.analysis.trials import SegmentParams, event_rows, find_trials, log_trials
from balancebot.runtime.recording import LOG_COLUMNS, RunLog

DT = 0.01  # s, 100 Hz keeps the logs small
FWD_X, BWD_X = 0.08, -0.05  # m, DZ limits along x
FORCE_GAIN = 2000.0  # N/m: |f_x| = gain × depth beyond the border, f_z = 0.4 |f_x|
SIM_COLUMNS = (*LOG_COLUMNS, "true_cop_x", "person")


def synthetic_log(
    path: Path,
    knots: Sequence[tuple[float, float]],
    steps_s: Sequence[float] = (),
    wiggle: Callable[[np.ndarray], np.ndarray] | None = None,
    stop_s: float = np.inf,
    events: Sequence[tuple[float, str]] = (),
) -> Path:
    """A simulation-like log whose CoP x follows the (t [s], x [m]) ``knots`` (+ ``wiggle``).

    The DZ is [BWD_X, FWD_X]; dz_state, dist_out, the human force, the hand and an elbow
    angle (``elbow_rad`` = 1.4 − 2 x) follow from the CoP; ``step`` events at ``steps_s``;
    exit/reentry events at the DZ's border; the person's ``events`` (t [s], name) at their
    ticks; the loop's mode is ``stop`` from ``stop_s`` on.
    """
    t = np.arange(0.0, knots[-1][0] + DT / 2, DT)
    x = np.interp(t, *zip(*knots, strict=True)) + (wiggle(t) if wiggle else 0.0)
    dist = np.maximum(x - FWD_X, BWD_X - x)
    out = dist > 0
    step_rows = {int(round(s / DT)) for s in steps_s}
    person_events: dict[int, list[str]] = {}
    for s, name in events:
        person_events.setdefault(int(round(s / DT)), []).append(name)
    with RunLog(path, columns=SIM_COLUMNS) as log:
        for k in range(len(t)):
            state = 0 if not out[k] else (1 if k == 0 or not out[k - 1] else 2)
            f_x = -np.sign(x[k]) * FORCE_GAIN * max(dist[k], 0.0)
            border = (
                ["exit"] if state == 1 else ["reentry"] if k and out[k - 1] and not out[k] else []
            )
            noted = border + person_events.get(k, []) + (["step"] if k in step_rows else [])
            log.write(
                {
                    "t": t[k], "cop_x": x[k], "cop_y": 0.0, "dz_state": state,
                    "dist_out": dist[k], "fresh": 1, "f_x": f_x, "f_y": 0.5, "f_z": 0.4 * abs(f_x),
                    "ee_x": 0.35 + 0.5 * x[k], "ee_y": 0.0, "ee_z": 1.0 - 0.2 * x[k],
                    "ref_x": 0.35, "ref_y": 0.0, "ref_z": 1.0, "elbow_rad": 1.4 - 2.0 * x[k],
                    "mode": "stop" if t[k] >= stop_s else "run", "true_cop_x": 1.1 * x[k],
                    "person": "fall" if out[k] else "quiet",
                    "fault": ";".join(noted),
                }
            )  # fmt: skip
    return path


#: Forward exit at 4.0 s, 4 cm deep at 4.5 s, re-entry at 5.5 s (exit and re-entry fall
#: half a tick off the grid, so the first tick out is 4.01 s and the first back in 5.51 s).
FWD_KNOTS = [
    (0.0, 0.0),
    (2.0, 0.0),
    (4.005, FWD_X),
    (4.5, FWD_X + 0.04),
    (5.505, FWD_X),
    (7.0, 0.0),
]
#: Backward exit at 2.0 s, 3 cm deep, re-entry at 3.0 s.
BWD_KNOTS = [
    (0.0, 0.0),
    (1.0, 0.0),
    (2.005, BWD_X),
    (2.5, BWD_X - 0.03),
    (3.005, BWD_X),
    (4.0, 0.0),
]


def test_forward_exit_has_known_times_and_direction(tmp_path: Path) -> None:
    log = read_run_log(synthetic_log(tmp_path / "fwd.csv", FWD_KNOTS))
    (trial,) = find_trials(log)
    assert trial.direction == "fwd" and trial.success and trial.outcome == "reentry"
    assert trial.t_exit_s == pytest.approx(4.01) and trial.t_end_s == pytest.approx(5.51)
    assert trial.dt_out_s == pytest.approx(1.5)
    assert (log["dz_state"][trial.rows] != 0).all()  # the out period only


def test_backward_exit(tmp_path: Path) -> None:
    (trial,) = find_trials(read_run_log(synthetic_log(tmp_path / "bwd.csv", BWD_KNOTS)))
    assert trial.direction == "bwd" and trial.success
    assert trial.dt_out_s == pytest.approx(1.0)


def test_a_session_alternating_directions(tmp_path: Path) -> None:
    knots = [*FWD_KNOTS, *((t + 7.0, x) for t, x in BWD_KNOTS[1:])]
    trials = find_trials(read_run_log(synthetic_log(tmp_path / "session.csv", knots)))
    assert [(tr.number, tr.direction) for tr in trials] == [(1, "fwd"), (2, "bwd")]
    assert [tr.dt_out_s for tr in trials] == pytest.approx([1.5, 1.0])


def test_a_step_fails_the_trial_and_ends_it(tmp_path: Path) -> None:
    knots = [(0.0, 0.0), (1.0, 0.0), (2.005, FWD_X), (3.0, FWD_X + 0.06), (3.5, 0.0), (5.0, 0.0)]
    log = read_run_log(synthetic_log(tmp_path / "step.csv", knots, steps_s=[2.5]))
    (trial,) = find_trials(log)
    assert trial.outcome == "step" and not trial.success and trial.dt_out_s is None
    assert trial.t_end_s == pytest.approx(2.5)
    assert log["fault"][trial.stop - 1] == "step"  # the step tick closes the period


def test_a_step_just_after_a_reentry_still_fails(tmp_path: Path) -> None:
    log = read_run_log(synthetic_log(tmp_path / "late.csv", FWD_KNOTS, steps_s=[5.55]))
    (trial,) = find_trials(log)
    assert trial.outcome == "step" and trial.t_end_s == pytest.approx(5.55)


def test_a_log_ending_outside_is_a_failed_trial(tmp_path: Path) -> None:
    log = read_run_log(synthetic_log(tmp_path / "cut.csv", FWD_KNOTS[:4]))
    (trial,) = find_trials(log)
    assert trial.outcome == "log_end" and not trial.success and trial.stop == len(log)


def _chatter(t: np.ndarray) -> np.ndarray:
    """±3 mm at 5 Hz for 1 s: out of the DZ for 0.08 s per cycle, at most 2 mm deep."""
    return np.where((t > 1.0) & (t < 2.0), 0.003 * np.sin(2 * np.pi * 5 * t), 0.0)


def test_border_chatter_and_glitches_are_ignored(tmp_path: Path) -> None:
    knots = [(0.0, 0.0), (0.5, FWD_X - 0.001), (2.5, FWD_X - 0.001), (3.0, 0.0), (4.0, 0.0)]
    glitch = lambda t: _chatter(t) + np.where(np.isclose(t, 3.5), 0.2, 0.0)  # noqa: E731
    log = read_run_log(synthetic_log(tmp_path / "chatter.csv", knots, wiggle=glitch))
    assert (log["dz_state"] != 0).sum() > 20  # the raw log does leave the DZ
    assert find_trials(log) == []
    every_exit = SegmentParams(merge_gap_s=0.0, min_out_s=0.0, min_depth_m=0.0)
    assert len(find_trials(log, every_exit)) == 6  # five chatter cycles and the glitch


def test_chatter_at_reentry_merges_into_one_trial(tmp_path: Path) -> None:
    knots = [*FWD_KNOTS[:5], (6.5, FWD_X - 0.0005), (7.0, 0.0)]

    def wiggle(t: np.ndarray) -> np.ndarray:  # ±1 mm at 20 Hz after the re-entry
        return np.where((t > 5.52) & (t < 6.2), 0.001 * np.sin(2 * np.pi * 20 * t), 0.0)

    (trial,) = find_trials(read_run_log(synthetic_log(tmp_path / "m.csv", knots, wiggle=wiggle)))
    assert trial.success and 2.0 < trial.dt_out_s <= 2.2  # up to the last chatter exit


def test_event_rows_reads_combined_cells() -> None:
    fault = np.array(["", "step", "exit;step", "reentry", "ft_stale: 0.03 s", "footstep"])
    assert event_rows(fault, "step").tolist() == [False, True, True, False, False, False]
    assert event_rows(fault, "ft_stale").tolist() == [False] * 4 + [True, False]
    assert event_rows(fault[:0], "step").dtype == bool  # a mask even of no rows


def test_run_log_columns_and_empty_cells(tmp_path: Path) -> None:
    path = tmp_path / "log.csv"
    with RunLog(path, columns=SIM_COLUMNS) as log:
        log.write({"t": 0.0, "cop_x": 0.01, "dz_state": 0, "mode": "run", "person": "quiet"})
        log.write({"t": 0.01, "cop_x": None, "dz_state": 2, "fault": "step"})
    data = read_run_log(path, required=("t", "cop_x"))
    assert np.isnan(data["cop_x"][1]) and np.isnan(data["elbow_rad"]).all()
    assert data["fault"].tolist() == ["", "step"] and data["person"].tolist() == ["quiet", ""]
    assert len(data) == 2 and "true_cop_x" in data
    with pytest.raises(ValueError):
        data["t"][0] = 1.0  # columns are read-only


def test_run_log_errors_name_the_file_and_the_column(tmp_path: Path) -> None:
    path = tmp_path / "short.csv"
    path.write_text("t,cop_x,mode\n0.0,0.1,run\n")
    with pytest.raises(RunLogError, match=r"short\.csv: column 'dz_state'"):
        read_run_log(path)
    path.write_text("t,cop_x\n0.0,abc\n")
    with pytest.raises(RunLogError, match=r"column 'cop_x': expected numbers"):
        read_run_log(path, required=("t", "cop_x"))
    with pytest.raises(RunLogError, match="missing.csv"):
        read_run_log(tmp_path / "missing.csv")


def test_a_fall_again_within_the_settle_time_fails_the_trial(tmp_path: Path) -> None:
    """Re-entry at 5.51 s, out again at 6.0 s and a step at 6.3 s: one failed trial; a second
    exit that the person recovers from, or that comes after the settle time, stays a trial."""
    again = [*FWD_KNOTS[:5], (5.8, FWD_X - 0.005), (6.0, FWD_X + 0.002), (6.3, FWD_X + 0.03)]
    log = read_run_log(synthetic_log(tmp_path / "again.csv", again, steps_s=[6.3]))
    (trial,) = find_trials(log)
    assert trial.outcome == "step" and trial.t_exit_s == pytest.approx(4.01)
    assert trial.t_end_s == pytest.approx(6.3)
    late = [(t + 1.0, x) if t > 5.6 else (t, x) for t, x in again]
    log = read_run_log(synthetic_log(tmp_path / "late.csv", late, steps_s=[7.3]))
    assert [tr.outcome for tr in find_trials(log)] == ["reentry", "step"]
    recovered = [*again[:-1], (6.3, FWD_X + 0.01), (6.8, 0.0)]
    log = read_run_log(synthetic_log(tmp_path / "twice.csv", recovered))
    assert [tr.outcome for tr in find_trials(log)] == ["reentry", "reentry"]


def test_the_loops_stop_ends_the_trials(tmp_path: Path) -> None:
    """A step while the robot brakes at the session's end (after a re-entry) is no trial; a
    trial still outside when the stop begins fails there, at the stop's first row."""
    stepped = [*FWD_KNOTS, (7.5, FWD_X + 0.03)]
    path = synthetic_log(tmp_path / "end.csv", stepped, steps_s=[7.5], stop_s=7.2)
    (trial,) = find_trials(read_run_log(path))
    assert trial.outcome == "reentry" and trial.t_end_s == pytest.approx(5.51)
    path = synthetic_log(tmp_path / "cut.csv", FWD_KNOTS, stop_s=5.0)
    (trial,) = find_trials(read_run_log(path))
    assert trial.outcome == "log_end" and trial.t_end_s == pytest.approx(4.99)


def test_a_campaign_log_holds_one_trial(tmp_path: Path) -> None:
    """Out, back, out again and back: two trials in a session's log, one in a campaign trial's
    (its meta names the trial), the first."""
    twice = [*FWD_KNOTS[:5], (6.0, FWD_X - 0.01), (6.5, FWD_X + 0.02), (7.0, FWD_X - 0.02)]
    log = read_run_log(synthetic_log(tmp_path / "twice.csv", twice))
    assert len(log_trials(log, {"subject": "S01"})) == 2
    (trial,) = log_trials(log, {"subject": "S01", "trial": 3})
    assert trial == find_trials(log)[0]
