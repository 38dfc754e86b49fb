"""Elbow changes between the simulated person's events on constructed logs, whose elbow angle is
known at every tick (``elbow_rad`` = 1.4 − 2 ``cop_x``), and in the report."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from test_report_cli import write_log
from test_trials import BWD_KNOTS, FWD_KNOTS, FWD_X, synthetic_log

from balancebot.analysis.elbow import ElbowChange, log_elbow_changes
from balancebot.analysis.report import analyse_logs
from balancebot.analysis.runlog import read_run_log
from balancebot.cli.report import report

#: Forward: the person's exit 0.11 s before the CoP leaves the DZ (4.01 s), arrested 4 cm out,
#: their push, and the resume 0.49 s after the CoP is back in (5.51 s).
FWD_EVENTS = [(3.9, "exit"), (4.5, "arrest"), (5.0, "push"), (6.0, "resume")]
#: Backward, carried back (no push): CoP out 2.01 … 3.01 s.
BWD_EVENTS = [(1.95, "exit"), (2.5, "arrest"), (3.2, "resume")]
#: A recorded session's forward excursion, 5 cm beyond the border (test_report_cli's DZ).
RECORDED_KNOTS = [(0.0, 0.0), (1.0, 0.0), (2.0, 0.13), (3.0, 0.0)]
META = {"subject": "S01", "sex": "f", "mass_kg": 60.0, "height_m": 1.62}
CAMPAIGN_META = {**META, "trial": 1}


def change_deg(knots: Sequence[tuple[float, float]], t_start: float, t_end: float) -> float:
    """The synthetic log's elbow change [deg]: −2 × the CoP's move [m], in radians."""
    x = np.interp([t_start, t_end], *zip(*knots, strict=True))
    return math.degrees(-2.0 * float(x[1] - x[0]))


def summary(changes: Sequence[ElbowChange]) -> list[tuple[str, str, float, float]]:
    return [(c.direction, c.phase, c.t_start_s, c.t_end_s) for c in changes]


def test_catch_and_own_push_in_closed_form(tmp_path: Path) -> None:
    log = read_run_log(synthetic_log(tmp_path / "fwd.csv", FWD_KNOTS, events=FWD_EVENTS))
    changes = log_elbow_changes(log, CAMPAIGN_META)
    assert summary(changes) == [
        ("fwd", "catch", pytest.approx(3.9), pytest.approx(4.5)),
        ("fwd", "own_push", pytest.approx(5.0), pytest.approx(6.0)),
    ]
    catch, push = changes
    # CoP 0.08 × 1.9 / 2.005 m at the exit, 0.12 m at the arrest: −2 × 4.42 cm = −5.06°
    assert catch.change_deg == pytest.approx(math.degrees(-2 * (0.12 - 0.08 * 1.9 / 2.005)))
    assert catch.change_deg == pytest.approx(-5.06, abs=0.01)
    # back from 0.12 m (5.0 s: 0.12 − 0.04 × 0.5 / 1.005) to 0.08 / 1.495 m (6.0 s): flexion
    assert push.change_deg == pytest.approx(change_deg(FWD_KNOTS, 5.0, 6.0))
    assert push.change_deg == pytest.approx(math.degrees(2 * (0.12 - 0.02 / 1.005 - 0.08 / 1.495)))


def test_carried_back_without_a_push(tmp_path: Path) -> None:
    log = read_run_log(synthetic_log(tmp_path / "bwd.csv", BWD_KNOTS, events=BWD_EVENTS))
    catch, carried = log_elbow_changes(log, CAMPAIGN_META)
    assert (catch.direction, catch.phase, carried.phase) == ("bwd", "catch", "carried")
    assert (
        catch.change_deg == pytest.approx(change_deg(BWD_KNOTS, 1.95, 2.5)) and catch.change_deg > 0
    )
    assert carried.change_deg == pytest.approx(change_deg(BWD_KNOTS, 2.5, 3.2))
    assert (carried.t_start_s, carried.t_end_s) == pytest.approx((2.5, 3.2))


def test_each_trial_of_a_session_keeps_its_own_events(tmp_path: Path) -> None:
    """Two trials in one session log: the first's resume (after its re-entry) is not the
    second's, the second's exit (before its out period) not the first's."""
    knots = [*FWD_KNOTS, *((t + 7.0, x) for t, x in BWD_KNOTS[1:])]
    events = [*FWD_EVENTS, *((t + 7.0, name) for t, name in BWD_EVENTS)]
    log = read_run_log(synthetic_log(tmp_path / "session.csv", knots, events=events))
    changes = log_elbow_changes(log, META)
    assert summary(changes) == [
        ("fwd", "catch", pytest.approx(3.9), pytest.approx(4.5)),
        ("fwd", "own_push", pytest.approx(5.0), pytest.approx(6.0)),
        ("bwd", "catch", pytest.approx(8.95), pytest.approx(9.5)),
        ("bwd", "carried", pytest.approx(9.5), pytest.approx(10.2)),
    ]
    assert changes[3].change_deg == pytest.approx(change_deg(knots, 9.5, 10.2))


def test_a_failed_trial_gives_nothing(tmp_path: Path) -> None:
    knots = [(0.0, 0.0), (1.0, 0.0), (2.005, FWD_X), (3.0, FWD_X + 0.06), (3.5, 0.0), (5.0, 0.0)]
    events = [(1.9, "exit"), (2.3, "arrest"), (2.4, "push"), (3.4, "resume")]
    path = synthetic_log(tmp_path / "step.csv", knots, steps_s=[2.5], events=events)
    assert log_elbow_changes(read_run_log(path), CAMPAIGN_META) == []


def test_a_step_while_the_robot_brakes_does_not_fail_a_recovery(tmp_path: Path) -> None:
    """As for the indices (trials.find_trials): the rows from the loop's stop on are no trial."""
    knots = [*FWD_KNOTS, (7.5, FWD_X + 0.03)]
    path = synthetic_log(tmp_path / "end.csv", knots, [7.5], stop_s=7.2, events=FWD_EVENTS)
    changes = log_elbow_changes(read_run_log(path), CAMPAIGN_META)
    assert [c.phase for c in changes] == ["catch", "own_push"]


def test_a_log_without_person_events_gives_nothing(tmp_path: Path) -> None:
    """A recorded session (no person events, the elbow column empty) and a simulation-like log
    with only the DZ border's events: no change and no error."""
    recorded = write_log(tmp_path / "recorded.csv", RECORDED_KNOTS)
    assert np.isnan(read_run_log(recorded)["elbow_rad"]).all()
    assert log_elbow_changes(read_run_log(recorded), META) == []
    borders = synthetic_log(tmp_path / "borders.csv", FWD_KNOTS)
    assert log_elbow_changes(read_run_log(borders), CAMPAIGN_META) == []
    for log in (recorded, borders):
        log.with_suffix(".meta.json").write_text(json.dumps(META | {"strategy": "fsa"}))
    assert analyse_logs([recorded, borders]).elbow == {}


def test_a_log_without_a_trial_gives_nothing(tmp_path: Path) -> None:
    """The CoP never leaves the DZ: no trial, so no event window and no change (a report over
    sessions of which one has no trial must not fail on it)."""
    quiet = write_log(tmp_path / "quiet.csv", [(0.0, 0.0), (2.0, 0.01)])
    assert log_elbow_changes(read_run_log(quiet), META) == []
    campaign = synthetic_log(tmp_path / "fwd.csv", FWD_KNOTS, events=FWD_EVENTS)
    for log in (quiet, campaign):
        log.with_suffix(".meta.json").write_text(json.dumps(META | {"strategy": "fsa"}))
    assert [c.phase for c in analyse_logs([quiet, campaign]).elbow["fsa"]] == ["catch", "own_push"]


def _campaign(root: Path) -> Path:
    """``runs/`` of a tiny campaign: per subject an FSA forward trial with a push, an MBA
    backward one carried back, and an HWA one that steps; and a recorded session."""
    runs = root / "runs"
    runs.mkdir(parents=True)
    step_knots = [(0.0, 0.0), (1.0, 0.0), (2.005, FWD_X), (3.0, FWD_X + 0.06), (3.5, 0.0)]
    kinds = {
        "fsa_1_fwd": (FWD_KNOTS, (), FWD_EVENTS),
        "mba_1_bwd": (BWD_KNOTS, (), BWD_EVENTS),
        "hwa_1_fwd": (step_knots, [2.5], [(1.9, "exit")]),
    }
    for subject in ("S01", "S02"):
        for name, (knots, steps, events) in kinds.items():
            log = synthetic_log(runs / f"{subject}_{name}.csv", knots, steps, events=events)
            meta = CAMPAIGN_META | {"subject": subject, "strategy": name.split("_")[0]}
            log.with_suffix(".meta.json").write_text(json.dumps(meta))
    session = write_log(root / "session" / "log.csv", RECORDED_KNOTS)
    (session.parent / "meta.json").write_text(json.dumps(META | {"strategy": "fsa"}))
    return root


def test_report_writes_the_elbow_table(tmp_path: Path) -> None:
    root = _campaign(tmp_path / "campaign")
    out = tmp_path / "report"
    result = CliRunner().invoke(report, [str(root), str(root / "session"), "--out", str(out)])
    assert result.exit_code == 0, result.output

    elbow = json.loads((out / "summary.json").read_text())["elbow"]
    assert list(elbow) == ["fsa", "mba"]  # HWA stepped, the session has no events
    assert list(elbow["fsa"]) == ["fwd"] and list(elbow["fsa"]["fwd"]) == ["catch", "own_push"]
    assert list(elbow["mba"]["bwd"]) == ["catch", "carried"]
    catch = elbow["fsa"]["fwd"]["catch"]
    assert catch["n"] == 2 and catch["mean_deg"] == pytest.approx(change_deg(FWD_KNOTS, 3.9, 4.5))
    assert catch["min_deg"] == pytest.approx(catch["max_deg"])

    table = (out / "table.md").read_text()
    section = table.split("## Elbow between the person's events")[1]
    rows = [line for line in section.splitlines() if line.startswith("| ") and "°" not in line]
    assert rows[0] == "| FSA | FWD | catch (exit → arrest) | 2 | -5.1 | -5.1 – -5.1 |"
    expected = [
        ("FSA", "FWD", "catch (exit → arrest)", change_deg(FWD_KNOTS, 3.9, 4.5)),
        ("FSA", "FWD", "own push (push → resume)", change_deg(FWD_KNOTS, 5.0, 6.0)),
        ("MBA", "BWD", "catch (exit → arrest)", change_deg(BWD_KNOTS, 1.95, 2.5)),
        ("MBA", "BWD", "carried (arrest → resume)", change_deg(BWD_KNOTS, 2.5, 3.2)),
    ]
    assert rows == [
        f"| {s} | {d} | {p} | 2 | {v:+.1f} | {v:+.1f} – {v:+.1f} |" for s, d, p, v in expected
    ]
