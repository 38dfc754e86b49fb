"""`balancebot tune`: objectives and constraints from a campaign's trials (closed form), the
knee of a front, and end to end: a study that a rerun continues, a killed run that keeps its
finished evaluations, and an overlay that `run --robot` loads."""

from __future__ import annotations

import contextlib
import signal
import sqlite3
import subprocess
import time
from pathlib import Path
from types import SimpleNamespace

import optuna
import pytest
from click.testing import CliRunner

from balancebot.analysis.indices import TrialResult
from balancebot.cli.app import cli
from balancebot.core.errors import UsageError
from balancebot.core.profiles import DEFAULT_SUBJECT, load_robot
from balancebot.experiment.campaign import TRIAL_TIMEOUT_S
from balancebot.experiment.sigkill import balancebot_command
from balancebot.experiment.tune import evaluate, knee, parse_params

ROBOT = load_robot()
SETUP = ["--subjects", "1", "--trials", "1", "--param", "strategy.k_p1=800:3000"]


def _result(success: bool, dt: float | None, dmax: float, fx: float, fz: float) -> TrialResult:
    return TrialResult("S01", "f", 60.0, 1.7, "mba", "fwd", 1, success, dt, dmax, fx, fz)


def test_objectives_and_constraints_of_a_campaign() -> None:
    results = [_result(True, 1.0, 2.0, 5.0, 7.0), _result(False, None, 4.0, 9.0, 1.0)]
    ev = evaluate(results, ROBOT)
    assert ev.objectives == (1.0, 3.0, 8.0)  # Δt_out of the success; mean D_max; mean peak
    cap = 100.0 * ROBOT.safety.force_cap_body_weight
    assert ev.constraints == pytest.approx((0.9 - 0.5, 9.0 - cap))
    failed = evaluate([_result(False, None, 4.0, 1.0, 1.0)], ROBOT)
    assert failed.objectives[0] == TRIAL_TIMEOUT_S and failed.constraints[0] > 0


def test_the_knee_balances_the_objectives() -> None:
    front = [SimpleNamespace(values=v) for v in ((0.5, 1.0, 9.0), (0.8, 1.5, 6.0), (1.5, 3, 5))]
    assert knee(front) is front[1]


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("strategy.k_p1=3000:200", "LOW < HIGH"),
        ("strategy.k_p1=0:300:log", "LOW > 0"),
        ("strategy.k_p1=100", "LOW:HIGH"),
        ("person.grip_stiffness_N_m=1:2", "no simulated person"),
        ("strategy.nope=1:2", "unknown field 'nope'"),
    ],
)
def test_bad_ranges_are_named(spec: str, message: str) -> None:
    with pytest.raises(UsageError, match=message):
        parse_params([spec], ROBOT)


def _study(out: Path) -> optuna.Study | None:
    """The one study in ``out/study.db`` (None before the run has created it)."""
    storage = f"sqlite:///{out / 'study.db'}"
    summaries = optuna.get_all_study_summaries(storage) if (out / "study.db").exists() else []
    if not summaries:
        return None
    (summary,) = summaries
    return optuna.load_study(study_name=summary.study_name, storage=storage)


def _complete(out: Path) -> list[optuna.trial.FrozenTrial]:
    study = _study(out)
    trials = study.trials if study is not None else []
    return [t for t in trials if t.state == optuna.trial.TrialState.COMPLETE]


def test_a_rerun_continues_the_study_and_the_overlay_loads(tmp_path: Path) -> None:
    runner = CliRunner()
    first = runner.invoke(cli, ["tune", *SETUP, "--budget", "2", "--out", str(tmp_path)])
    assert first.exit_code == 0, first.output
    before = [(t.number, t.params) for t in _complete(tmp_path)]
    again = runner.invoke(cli, ["tune", *SETUP, "--budget", "1", "--out", str(tmp_path)])
    assert again.exit_code == 0, again.output
    after = [(t.number, t.params) for t in _complete(tmp_path)]
    assert len(before) == 2 and after[:2] == before and len(after) == 3
    assert len((tmp_path / "evaluations.csv").read_text().splitlines()) == 1 + 3
    assert (tmp_path / "pareto.png").exists() and "Pareto" in (tmp_path / "pareto.md").read_text()
    overlay = tmp_path / "robot_overlay.toml"
    tuned = load_robot(overlay)
    assert 800.0 <= tuned.strategy.k_p1 <= 3000.0
    chosen = {t.params["strategy.k_p1"] for t in _study(tmp_path).best_trials}
    assert tuned.strategy.k_p1 in chosen
    assert tuned.model_copy(update={"strategy": ROBOT.strategy}) == ROBOT  # nothing else moved
    run = runner.invoke(
        cli, ["run", "--sim", "--strategy", "mba", "--robot", str(overlay), "--duration", "0.5",
              "--out", str(tmp_path / "run")],
    )  # fmt: skip
    assert run.exit_code == 0, run.output


def _completed_while_running(out: Path) -> int:
    """Finished evaluations in a study another process is writing, read with plain SQL: opening
    it through Optuna would race the run's own schema creation."""
    path = out / "study.db"
    if not path.exists():
        return 0
    try:
        with contextlib.closing(sqlite3.connect(f"file:{path}?mode=ro", uri=True)) as db:
            return db.execute("SELECT COUNT(*) FROM trials WHERE state = 'COMPLETE'").fetchone()[0]
    except sqlite3.Error:  # the schema is not there yet, or the file is being written
        return 0


def _wait_until_gone(marker: str, timeout_s: float = 5.0) -> bool:
    """True once no process's command line names ``marker`` (the run's pool workers, forked
    with its command line, die with it)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        alive = []
        for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
            try:
                if marker.encode() in cmdline.read_bytes():
                    alive.append(cmdline)
            except OSError:
                continue
        if not alive:
            return True
        time.sleep(0.1)
    return False


def test_a_killed_run_keeps_its_finished_evaluations(tmp_path: Path) -> None:
    args = ["tune", *SETUP, "--budget", "20", "--workers", "1", "--out", str(tmp_path)]
    stderr = tmp_path / "stderr.txt"
    with open(stderr, "w") as err:
        proc = subprocess.Popen(balancebot_command(*args), stdout=subprocess.DEVNULL, stderr=err)
    deadline = time.monotonic() + 400.0
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if _completed_while_running(tmp_path):
                break
            time.sleep(2.0)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert _wait_until_gone(str(tmp_path)), "a pool worker outlived the killed run"
    kept = [(t.number, t.params) for t in _complete(tmp_path)]
    assert kept, f"no evaluation finished before the kill: {stderr.read_text()[-2000:]}"
    assert len(kept) < 20
    again = CliRunner().invoke(cli, ["tune", *SETUP, "--budget", "1", "--out", str(tmp_path)])
    assert again.exit_code == 0, f"{again.output} {again.exception!r}"
    now = [(t.number, t.params) for t in _complete(tmp_path)]
    assert now[: len(kept)] == kept and len(now) == len(kept) + 1


def test_one_persons_profile_is_tuned_without_calibration(tmp_path: Path) -> None:
    args = ["tune", "--subject", str(DEFAULT_SUBJECT), "--trials", "1", "--budget", "1",
            "--param", "strategy.k_p1=800:3000", "--out", str(tmp_path)]  # fmt: skip
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    assert "calibration" not in result.output
    rows = (tmp_path / "evaluations.csv").read_text().splitlines()
    assert len(rows) == 2 and rows[1].split(",")[1] == "complete"
