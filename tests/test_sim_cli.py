"""End to end: a short simulated campaign and one simulated session through the real CLI."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest
from click.testing import CliRunner

from balancebot.cli.report import report
from balancebot.runtime.recording import LOG_COLUMNS

TRIAL_COLUMNS = (
    "subject", "sex", "mass_kg", "height_m", "strategy", "direction", "trial", "success",
    "dt_out_s", "dmax_cm", "fmax_x_pct", "fmax_z_pct",
)  # fmt: skip
INDICES = ("dt_out_s", "dmax_cm", "fmax_x_pct", "fmax_z_pct")


def balancebot(*args: str, timeout: float = 300.0) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", "from balancebot.cli.app import main; main()", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.fixture(scope="module")
def campaign(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sim")
    done = balancebot(
        "sim", "--subjects", "2", "--trials", "2", "--strategies", "hwa,fsa,mba", "--out", str(out)
    )
    assert done.returncode == 0, done.stderr
    assert "Balance performance" in done.stdout
    return out


def test_campaign_writes_the_study_files(campaign: Path) -> None:
    rows = list(csv.DictReader((campaign / "trials.csv").read_text().splitlines()))
    assert tuple(rows[0].keys()) == TRIAL_COLUMNS
    assert len(rows) == 2 * 3 * 2  # subjects × strategies × trials, one trial per log
    assert {r["direction"] for r in rows} == {"fwd", "bwd"}
    for r in rows:  # Δt_out is defined exactly for the successful trials
        assert (r["dt_out_s"] != "") == (r["success"] == "1")
    summary = json.loads((campaign / "summary.json").read_text())
    assert set(summary) == {"config", "results", "sign_tests", "elbow"}
    for strategy in ("hwa", "fsa", "mba"):
        for direction in ("fwd", "bwd"):
            group = summary["results"][strategy][direction]
            assert group["n_trials"] == 2
            assert set(INDICES) <= set(group)
    assert (campaign / "table.md").read_text().startswith("#")
    plots = {p.name for p in (campaign / "plots").glob("*.png")}
    assert {"example_hwa.png", "example_fsa.png", "example_mba.png"} <= plots
    assert {f"box_{index}.png" for index in INDICES} <= plots


def test_campaign_logs_carry_the_columns_at_the_control_rate(campaign: Path) -> None:
    logs = sorted((campaign / "runs").glob("*.csv"))
    assert len(logs) == 12
    reader = csv.reader(logs[0].read_text().splitlines())
    header = next(reader)
    assert set(LOG_COLUMNS) <= set(header)
    t = [float(row[0]) for row in reader]
    assert t[1] - t[0] == pytest.approx(0.002, abs=1e-6)
    for log in logs:
        meta = json.loads(log.with_suffix(".meta.json").read_text())
        assert meta["status"] == "finished" and meta["strategy"] in ("hwa", "fsa", "mba")


def test_the_study_pattern_with_margins_for_the_seed(campaign: Path) -> None:
    """The pattern of the study from the physics of two subjects (4 trials per strategy):
    FSA and MBA catch the falls, HWA does not; one trial either way is the seed's margin."""
    rows = list(csv.DictReader((campaign / "trials.csv").read_text().splitlines()))
    success = {
        s: sum(r["success"] == "1" for r in rows if r["strategy"] == s)
        for s in ("hwa", "fsa", "mba")
    }
    assert success["mba"] >= 3 and success["fsa"] >= 3
    assert success["hwa"] <= 1
    forces = [float(r["fmax_x_pct"]) for r in rows if r["strategy"] in ("fsa", "mba")]
    assert max(forces) < 20.0  # a few per cent of body weight


def test_sim_and_report_write_the_same_elbow_table(campaign: Path, tmp_path: Path) -> None:
    """The simulated person's events give every recovered FSA and MBA trial a catch; ``report``
    on the campaign's logs writes what ``sim`` wrote."""
    rows = list(csv.DictReader((campaign / "trials.csv").read_text().splitlines()))
    elbow = json.loads((campaign / "summary.json").read_text())["elbow"]
    recovered = Counter(
        (r["strategy"], r["direction"])
        for r in rows
        if r["success"] == "1" and r["strategy"] != "hwa"
    )
    catches = {
        (strategy, direction): by_phase["catch"]["n"]
        for strategy, by_direction in elbow.items()
        for direction, by_phase in by_direction.items()
        if strategy != "hwa"
    }
    assert catches == recovered
    section = (campaign / "table.md").read_text().split("## Elbow between the person's events")
    assert len(section) == 2 and "| FSA | FWD | catch (exit → arrest) |" in section[1]

    done = CliRunner().invoke(report, [str(campaign), "--out", str(tmp_path)])
    assert done.exit_code == 0, done.output
    assert json.loads((tmp_path / "summary.json").read_text())["elbow"] == elbow
    assert (tmp_path / "table.md").read_text().endswith(section[1])


def test_bad_settings_are_one_line_and_exit_2(tmp_path: Path) -> None:
    for bad in ("population.nope=1", "population.decision_mean_s=x", "robot.strategy.k_p1=-5"):
        done = balancebot("sim", "--subjects", "1", "--set", bad, "--out", str(tmp_path))
        assert done.returncode == 2, bad
        assert len(done.stderr.strip().splitlines()) == 1 and "--set" in done.stderr


def test_run_sim_writes_log_and_meta(tmp_path: Path) -> None:
    out = tmp_path / "run"
    done = balancebot("run", "--sim", "--strategy", "fsa", "--duration", "4", "--out", str(out))
    assert done.returncode == 0, done.stderr
    rows = list(csv.DictReader((out / "log.csv").read_text().splitlines()))
    # 4 s at 500 Hz, then the controlled stop (at least safety.stop_time_s = 0.3 s)
    assert 2000 <= len(rows) <= (4.0 + 1.0) / 0.002
    assert rows[-1]["mode"] == "stop"
    meta = json.loads((out / "meta.json").read_text())
    assert meta["strategy"] == "fsa" and meta["status"] == "finished"
    assert {"placo", "pin", "pybullet"} <= set(meta["versions"])
