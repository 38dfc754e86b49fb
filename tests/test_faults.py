"""Fault injection in the simulation (docs/architecture.md#stop-behaviours): every fault through the
real loop and plant.

One calibrated virtual subject, one forward trial per cell, the cells run once for the module
on two processes; the wrappers themselves are tested on a fake plant.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given
from hypothesis import strategies as st

from balancebot.analysis.runlog import read_run_log
from balancebot.balance.registration import IDENTITY
from balancebot.cli.faults import departures, faults, render_markdown
from balancebot.core.errors import UsageError
from balancebot.core.interfaces import HumanSample
from balancebot.core.profiles import load_robot
from balancebot.experiment.fault_catalogue import ASSIST_DELAY_S, FAULTS, parse_faults
from balancebot.experiment.faults import (
    TRUTH_FORCE_X_COLUMN,
    CellResult,
    first_subject,
    run_cell,
    run_cells,
)
from balancebot.sim.faults import EVENT_PREFIX, Injection, LaggingMocap, RestartingMocap, Window

ROBOT = load_robot()
DT = ROBOT.control.dt
STALE_S = ROBOT.safety.mocap_stale_s
#: The control-core faults (frames, drift, wind-up, the stale mirror line), for FSA and MBA.
SAFETY_FAULTS = (
    "mocap_frame_rotated", "mocap_heading_error", "odometry_drift", "release_after_pull",
    "release_while_assisting", "reexit_other_edge",
)  # fmt: skip
#: After a release the robot rests within a hold's crossfade and a stop's deceleration.
REST_BOUND_S = ROBOT.strategy.stiffness_ramp_s + ROBOT.safety.stop_time_s
#: MBA's push is exactly inward by construction; FSA's spring acts on x_d, whose tracking lag
#: behind the handle (≈ 1 mm at k_p1 = 1500 N/m) is the only outward remainder.
OUTWARD_TOLERANCE_N = {"mba": 1e-6, "fsa": 2.0}
CELLS = [
    ("none", "mba"),
    ("mocap_dropout_short_assist", "mba"),
    ("mocap_dropout_long_assist", "mba"),
    ("mocap_dropout_long_assist", "fsa"),
    ("mocap_dropout_long_quiet", "mba"),
    ("mocap_latency", "mba"),
    ("mocap_restart", "mba"),
    ("ft_dropout", "mba"),
    ("ft_spike", "mba"),
    ("ft_nan", "mba"),
    ("ft_stuck", "mba"),
    ("robot_command_failure", "mba"),
    ("joint_near_limit", "mba"),
    ("ctrl_c", "mba"),
    *((fault, strategy) for fault in SAFETY_FAULTS for strategy in ("fsa", "mba")),
]


@pytest.fixture(scope="module")
def cells(tmp_path_factory) -> dict[tuple[str, str], CellResult]:
    person, subject = first_subject(ROBOT, seed=0)
    logs = tmp_path_factory.mktemp("faults")
    results = run_cells(ROBOT, person, subject, CELLS, logs, seed=0, workers=2)
    return {(r.fault, r.strategy): r for r in results}


def log_of(cell: CellResult):
    return read_run_log(cell.log)


def events(log, name: str) -> np.ndarray:
    """Log times of the rows whose fault column names ``name``."""
    return log["t"][[name in f.split(";") for f in log["fault"]]]


def exit_t(log) -> float:
    return float(events(log, "exit")[0])


def assert_no_fall(log) -> None:
    assert len(events(log, "step")) == 0


# -- the cells -----------------------------------------------------------------------------


def test_baseline_recovers_with_a_complete_log(cells):
    cell = cells["none", "mba"]
    log = log_of(cell)
    assert cell.outcome == "recovered"
    assert cell.reason == "done"
    assert cell.rows_lost == 0
    assert not any(EVENT_PREFIX in f for f in log["fault"])
    assert set(log["mode"][log["t"] < log["t"][-1] - 0.5]) == {"register", "run"}


def test_a_short_mocap_dropout_is_ridden_through(cells):
    cell = cells["mocap_dropout_short_assist", "mba"]
    log = log_of(cell)
    onset = events(log, EVENT_PREFIX + cell.fault)
    end = events(log, f"{EVENT_PREFIX}{cell.fault}:end")
    assert onset[0] == pytest.approx(exit_t(log) + ASSIST_DELAY_S, abs=2 * DT)
    assert end[0] - onset[0] == pytest.approx(0.05, abs=2 * DT)  # the event has its time
    assert cell.hold_s == 0.0  # shorter than mocap_stale_s: no hold
    assert cell.outcome == "recovered"


@pytest.mark.parametrize("strategy", ["mba", "fsa"])
def test_a_long_mocap_dropout_while_assisting_holds_and_the_person_does_not_fall(cells, strategy):
    cell = cells["mocap_dropout_long_assist", strategy]
    log = log_of(cell)
    t0 = events(log, EVENT_PREFIX + cell.fault)[0]
    silent = (log["t"] > t0 + STALE_S + 2 * DT) & (log["t"] < t0 + 1.0)
    assert set(log["mode"][silent]) == {"hold"}
    assert not log["fresh"][silent].any()
    assert_no_fall(log)
    assert cell.outcome == "held"
    assert cell.reason == "done"  # a hold is not a stop
    assert cell.rows_lost == 0


def test_a_long_mocap_dropout_in_quiet_stance_holds_then_runs(cells):
    cell = cells["mocap_dropout_long_quiet", "mba"]
    log = log_of(cell)
    t0 = events(log, EVENT_PREFIX + cell.fault)[0]
    assert t0 < exit_t(log)
    silent = (log["t"] > t0 + STALE_S + 2 * DT) & (log["t"] < t0 + 1.0)
    assert set(log["mode"][silent]) == {"hold"}
    after = (log["t"] > t0 + 1.0 + 2 * DT) & (log["t"] < exit_t(log))
    assert set(log["mode"][after]) == {"run"}
    assert cell.outcome == "held"


def test_mocap_latency_and_jitter_do_not_stop_or_fell_the_person(cells):
    cell = cells["mocap_latency", "mba"]
    log = log_of(cell)
    assert len(events(log, EVENT_PREFIX + cell.fault)) == 1
    assert cell.reason == "done"
    assert cell.outcome in ("recovered", "held")
    assert_no_fall(log)


def test_a_mocap_stream_restart_is_held_then_followed_again(cells):
    cell = cells["mocap_restart", "mba"]
    log = log_of(cell)
    t0 = events(log, EVENT_PREFIX + cell.fault)[0]
    t1 = events(log, f"{EVENT_PREFIX}{cell.fault}:end")[0]
    assert set(log["mode"][(log["t"] > t0 + STALE_S + 2 * DT) & (log["t"] < t1)]) == {"hold"}
    assert log["fresh"][(log["t"] > t1 + 2 * DT) & (log["t"] < t1 + 0.2)].all()  # counter 0 ok
    assert_no_fall(log)
    assert cell.outcome == "held"


@pytest.mark.parametrize(
    ("fault", "reason"),
    [("ft_dropout", "ft_stale"), ("ft_spike", "ft_fault"), ("ft_nan", "ft_stale")],
)
def test_ft_faults_stop_the_robot_with_a_controlled_deceleration(cells, fault, reason):
    cell = cells[fault, "mba"]
    log = log_of(cell)
    t0 = events(log, EVENT_PREFIX + fault)[0]
    assert cell.reason.startswith(reason)
    assert cell.outcome == "stopped"
    assert cell.controlled_stop  # ramped to rest, never faster than the acceleration limits
    assert log["mode"][-1] == "stop"
    assert set(log["mode"][log["t"] < t0]) == {"register", "run"}
    detected = log["t"][[f.startswith(reason) for f in log["fault"]]]
    assert t0 <= detected[0] <= t0 + ROBOT.safety.ft_stale_s + 2 * DT  # the loop's own record
    assert log["t"][-1] <= t0 + ROBOT.safety.ft_stale_s + 1.0
    assert cell.rows_lost == 0


def test_a_stuck_ft_reading_stops_the_robot_with_a_controlled_deceleration(cells):
    cell = cells["ft_stuck", "mba"]
    log = log_of(cell)
    t0 = events(log, EVENT_PREFIX + cell.fault)[0]
    detected = log["t"][[f.startswith("ft_stuck") for f in log["fault"]]]
    assert t0 < detected[0] <= t0 + ROBOT.safety.ft_stuck_s + 2 * DT
    assert cell.reason.startswith("ft_stuck")
    assert cell.outcome == "stopped"
    assert cell.controlled_stop


def test_a_robot_command_failure_ends_the_loop_and_is_logged(cells):
    cell = cells["robot_command_failure", "mba"]
    log = log_of(cell)
    meta = json.loads(Path(cell.log).with_suffix(".meta.json").read_text())
    assert cell.reason.startswith("driver: injected: robot command failed")
    assert log["fault"][-1] == cell.reason and log["mode"][-1] == "stop"
    assert log["t"][-1] == pytest.approx(exit_t(log) + ASSIST_DELAY_S, abs=2 * DT)
    assert cell.outcome == "stopped"
    assert cell.stop_calls >= 1  # the robot's own stop() on the way out
    assert meta["status"] == "finished"
    assert cell.rows_lost == 0
    assert Path(cell.log).read_bytes().endswith(b"\n")


def test_a_joint_started_near_its_limit_never_passes_it(cells):
    cell = cells["joint_near_limit", "mba"]
    log = log_of(cell)
    assert 0.0 <= cell.joint_margin_min_rad <= 0.051  # it starts 0.05 rad inside
    assert not any(f.startswith("ik") for f in log["fault"])
    assert cell.outcome == "recovered"


def test_ctrl_c_stops_under_control_and_the_log_is_complete(cells):
    cell = cells["ctrl_c", "mba"]
    log = log_of(cell)
    t0 = events(log, EVENT_PREFIX + cell.fault)[0]
    assert cell.reason == "interrupted"
    assert cell.outcome == "stopped"
    assert cell.controlled_stop
    assert log["mode"][-1] == "stop"
    assert log["t"][-1] - t0 <= 1.0
    assert cell.rows_lost == 0


# -- the wrappers on a fake plant ----------------------------------------------------------


@dataclass(frozen=True)
class _Event:
    name: str
    t: float


@dataclass
class FakePlant:
    t: float = 0.0
    events: list[_Event] = field(default_factory=list)


class ListMocap:
    """One sample per call, counters from 0, stamped with the plant's time."""

    def __init__(self, plant: FakePlant):
        self.plant, self.counter = plant, 0

    def latest(self) -> HumanSample:
        self.counter += 1
        eye = np.eye(4)
        return HumanSample(self.plant.t, self.counter - 1, np.zeros(3), eye, eye)


def test_injection_waits_for_the_exit_event_and_logs_onset_and_end():
    plant = FakePlant()
    injection = Injection("x", plant, Window("exit", 0.1, 0.2))
    seen = []
    for k in range(250):
        plant.t = k * DT
        if k == 50:
            plant.events.append(_Event("exit", plant.t))
        seen.append((plant.t, injection.active(), injection.pop_events()))
    active = [t for t, on, _ in seen if on]
    assert active[0] == pytest.approx(0.2) and active[-1] == pytest.approx(0.4 - DT)
    logged = {text: t for t, _, text in seen if text}
    assert logged == {"inject:x": pytest.approx(0.2), "inject:x:end": pytest.approx(0.4)}


@given(st.lists(st.floats(0.0, 0.2), min_size=5, max_size=60), st.integers(0, 2**31))
def test_lagging_mocap_delivers_newer_samples_only_stamped_on_arrival(waits, seed):
    plant = FakePlant()
    mocap = LaggingMocap(ListMocap(plant), Injection("lag", plant, Window("start", 0.0)),
                         0.06, 0.03, seed)  # fmt: skip
    last = -1
    for wait in waits:
        plant.t += wait
        sample = mocap.latest()
        if sample is not None:
            assert sample.counter > last
            assert sample.t == plant.t
            last = sample.counter


def test_restarting_mocap_is_silent_then_counts_from_zero():
    plant = FakePlant()
    mocap = RestartingMocap(ListMocap(plant), Injection("r", plant, Window("start", 0.01, 0.02)))
    counters = []
    for k in range(40):
        plant.t = k * 0.001
        sample = mocap.latest()
        counters.append(None if sample is None else sample.counter)
    assert counters[:10] == list(range(10))
    assert counters[10:30] == [None] * 20
    assert counters[30:] == list(range(10))


# -- names and the command -----------------------------------------------------------------


def test_fault_names_are_checked():
    assert parse_faults(None) == tuple(FAULTS)
    assert parse_faults("ft_nan, ctrl_c") == ("ft_nan", "ctrl_c")
    with pytest.raises(UsageError, match="unknown fault 'bogus'.*ft_nan"):
        parse_faults("ft_nan,bogus")


@pytest.mark.parametrize(
    ("args", "complaint"),
    [
        (["--faults", "bogus"], "unknown fault"),
        (["--strategies", "fsa,bogus"], "unknown strategy"),
        (["--workers", "0"], "--workers"),
    ],
)
def test_the_faults_command_refuses_bad_arguments(tmp_path, args, complaint):
    with pytest.raises(UsageError, match=complaint):
        faults.main([*args, "--out", str(tmp_path)], standalone_mode=False)
    assert not (tmp_path / "faults.json").exists()


def test_the_matrix_renders_one_markdown_row_per_cell(cells):
    text = render_markdown(list(cells.values()))
    rows = [line for line in text.splitlines() if line.startswith("| ")]
    assert len(rows) == 1 + len(cells)
    assert all(row.count("|") == rows[0].count("|") for row in rows)
    assert "| none | mba | recovered | recovered |" in text
    peak = cells["none", "mba"].peak_force_pct_bw
    assert math.isfinite(peak) and 0.0 < peak < 50.0


def test_departures_from_the_policy_are_flagged_unless_the_strategy_fails_anyway(cells):
    base, held, stop = (cells[f, "mba"] for f in ("none", "mocap_dropout_long_assist", "ft_nan"))
    assert departures([base, held, stop]) == [False, False, False]
    fell = [replace(c, outcome="fell") for c in (base, held, stop)]
    assert departures(fell) == [True, False, True]  # a hold cannot be blamed for the baseline
    assert "| ft_nan | mba | stopped | **fell** |" in render_markdown(fell)


def test_the_faults_command_writes_the_matrix(tmp_path):
    result = CliRunner().invoke(
        faults,
        ["--faults", "none", "--strategies", "mba", "--workers", "1", "--out", str(tmp_path)],
    )
    assert result.exit_code == 0, result.output
    assert "Fault matrix" in result.output
    report = json.loads((tmp_path / "faults.json").read_text())
    (cell,) = report["cells"]
    assert (cell["fault"], cell["strategy"], cell["outcome"]) == ("none", "mba", "recovered")
    assert Path(cell["log"]).parent == tmp_path / "logs"
    assert "| none | mba | recovered | recovered |" in (tmp_path / "faults.md").read_text()


@pytest.mark.parametrize("strategy", ["fsa", "mba"])
@pytest.mark.parametrize("fault", SAFETY_FAULTS)
def test_control_core_faults_give_their_expected_outcome(cells, fault: str, strategy: str):
    """No fall caused by a covered fault, no force pushing outward at any tick, the robot at
    rest within a hold's crossfade and the stop time after a release."""
    cell = cells[fault, strategy]
    assert cell.outcome == cell.expected, (cell.outcome, cell.reason, cell.rest_after_release_s)
    assert cell.outward_N <= OUTWARD_TOLERANCE_N[strategy]
    if cell.expected == "at_rest":
        assert cell.rest_after_release_s <= REST_BOUND_S
    else:
        assert_no_fall(log_of(cell))


def test_without_the_grip_check_mba_pushes_the_empty_handle_on(cells, tmp_path):
    """The hand lets go while MBA pushes. With the grip check the loop holds within
    grip_lost_s of the force vanishing and the robot is at rest within the bound; with the
    check off (a field threshold no push reaches) MBA pushes the empty handle on until the
    registration residual brings a hold, and the robot is still moving past the bound."""
    checked = cells["release_while_assisting", "mba"]
    log = log_of(checked)
    assert len(events(log, "grip")) > 0
    unchecked_robot = ROBOT.model_copy(
        update={"safety": ROBOT.safety.model_copy(update={"grip_field_min_N": 1e9})}
    )
    person, subject = first_subject(ROBOT, seed=0)
    unchecked = run_cell(
        unchecked_robot, person, subject, "mba", "release_while_assisting", tmp_path / "mba.csv"
    )
    assert len(events(log_of(unchecked), "grip")) == 0
    assert unchecked.outcome == "moving" and unchecked.rest_after_release_s > REST_BOUND_S
    assert checked.rest_after_release_s < unchecked.rest_after_release_s


@pytest.mark.parametrize("known", [IDENTITY, None], ids=["one world", "registered"])
def test_without_registration_mba_pushes_the_person_the_wrong_way(tmp_path, known):
    """The two worlds assumed one (the code before registration): the robot's odometry faces
    the person, so MBA's push, inward in the loop's view, pulls them forward, the way they fall
    (the plant's truth), and they fall; registered, it pushes them back and they recover."""
    person, subject = first_subject(ROBOT, seed=0)
    cell = run_cell(ROBOT, person, subject, "mba", "none", tmp_path / "mba.csv", T_W_M=known)
    log = log_of(cell)
    outside = log["dz_state"] == 2  # while the loop assists
    pull_forward_N = float(np.max(log[TRUTH_FORCE_X_COLUMN][outside]))
    if known is IDENTITY:
        assert cell.outcome == "fell" and pull_forward_N > 10.0
    else:
        assert cell.outcome == "recovered" and pull_forward_N < 1.0
