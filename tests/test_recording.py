"""Run logs: whole lines only, flushed at the period, complete after close and after SIGKILL."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

from balancebot.recording import LOG_COLUMNS, RunLog, write_json_atomic


def test_rows_are_flushed_at_the_period(tmp_path: Path) -> None:
    log = RunLog(tmp_path / "log.csv", flush_period_s=0.1)
    for k in range(30):  # 0.058 s of rows at 500 Hz
        log.write({"t": k * 0.002, "cop_x": 0.01 * k})
    on_disk = (tmp_path / "log.csv").read_text().splitlines()
    assert len(on_disk) == 2  # header + the first row (flushed at t = 0)
    for k in range(30, 60):
        log.write({"t": k * 0.002, "cop_x": 0.01 * k})
    assert len((tmp_path / "log.csv").read_text().splitlines()) >= 51
    log.close()
    rows = list(csv.DictReader((tmp_path / "log.csv").read_text().splitlines()))
    assert len(rows) == 60
    assert tuple(rows[0].keys()) == LOG_COLUMNS
    assert rows[0]["fault"] == "" and float(rows[59]["cop_x"]) == 0.59


def test_sigkill_loses_at_most_the_flush_period(tmp_path: Path) -> None:
    path = tmp_path / "log.csv"
    t_base = time.time()
    script = textwrap.dedent(
        f"""
        import time
        from balancebot.recording import RunLog
        log = RunLog({str(path)!r})
        while True:
            log.write({{"t": time.time() - {t_base!r}, "cop_x": 1.0, "mode": "run"}})
            time.sleep(0.002)
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", script])
    time.sleep(1.5)
    proc.send_signal(signal.SIGKILL)
    t_kill = time.time()
    proc.wait()
    text = path.read_text()
    assert text.endswith("\n")  # no half line
    rows = list(csv.DictReader(text.splitlines()))
    assert len(rows) > 10
    assert all(len(r) == len(LOG_COLUMNS) and r["mode"] == "run" for r in rows)
    # t is wall time here: the newest row on disk is at most one flush period (0.1 s) older
    # than the kill, plus a tick and scheduling slack.
    ts = [float(r["t"]) for r in rows]
    assert ts == sorted(ts)
    assert (t_kill - t_base) - ts[-1] < 0.1 + 0.05


def test_json_written_atomically(tmp_path: Path) -> None:
    path = write_json_atomic(tmp_path / "meta.json", {"a": 1, "p": tmp_path})
    assert path.read_text().startswith("{")
    assert not (tmp_path / "meta.json.tmp").exists()
    assert os.path.getsize(path) > 0
