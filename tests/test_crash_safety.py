"""Crash-safe logs end to end: ``balancebot run --sim`` as a subprocess, SIGKILLed mid-run or
left to finish (tests/test_recording.py covers RunLog itself)."""

from __future__ import annotations

import json
import subprocess

import pytest

from balancebot.core.profiles import load_robot
from balancebot.experiment.faults import FLUSH_PERIOD_S
from balancebot.experiment.sigkill import balancebot_command, sigkill_run

DT = load_robot().control.dt


def test_sigkill_mid_run_keeps_every_row_up_to_the_last_flush(tmp_path):
    m = sigkill_run(tmp_path, "mba", kill_at_s=2.0)
    print(
        f"flushes every ≤ {m.flush_step_max_s:.3f} s of loop time = ≤ {m.flush_wall_max_s:.3f} s"
        f" of wall time (loop at {m.rtf:.2f} × real time); {m.rows_logged} rows kept, "
        f"≈ {m.rows_lost_est} lost"
    )
    assert m.meta_status == "running"  # meta.json was written before the loop
    assert m.complete_lines  # every terminated line whole (a cut last write is dropped)
    assert m.contiguous  # no tick missing before the last one kept
    assert m.last_t_s >= 2.0
    assert m.rows_logged == round(m.last_t_s / DT) + 1  # from t = 0 on
    # at any instant at most one flush period (plus the tick that triggers it) is unwritten
    assert m.flush_step_max_s <= FLUSH_PERIOD_S + 1.5 * DT
    assert m.rows_lost_est <= round(FLUSH_PERIOD_S / DT) + 5  # the estimate's slack: the rtf


def test_a_normal_end_finalises_meta_json(tmp_path):
    args = ["run", "--sim", "--strategy", "fsa", "--duration", "0.5", "--out", str(tmp_path)]
    done = subprocess.run(balancebot_command(*args), capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    meta = json.loads((tmp_path / "meta.json").read_text())
    assert meta["status"] == "finished"
    assert meta["summary"]["reason"] == "duration"
    lines = (tmp_path / "log.csv").read_text().splitlines()
    assert len(lines) - 1 == meta["summary"]["ticks"]
    assert float(lines[-1].split(",")[0]) == pytest.approx(0.5, abs=1.0)  # + the stop ramp


def test_the_reader_leaves_out_a_last_write_the_kill_cut(tmp_path):
    """Linux ends a write early when SIGKILL arrives during the copy: the file may end in an
    unterminated line; every terminated line is read, the cut one is not."""
    from balancebot.analysis.runlog import read_run_log
    from balancebot.runtime.recording import LOG_COLUMNS, RunLog

    path = tmp_path / "log.csv"
    with RunLog(path, LOG_COLUMNS) as log:
        for k in range(5):
            log.write({"t": k * DT, "cop_x": 0.0, "dz_state": 0, "dist_out": -0.01, "f_x": 1.0,
                       "f_z": 0.0, "fault": ""})  # fmt: skip
    whole = path.read_bytes()
    path.write_bytes(whole[: whole.rfind(b"\n", 0, len(whole) - 1) + 30])  # mid last line
    assert len(read_run_log(path)) == 4
