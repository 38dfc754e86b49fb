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

import numpy as np
import pytest

from balancebot.runtime.recording import LOG_COLUMNS, RunLog, _cell, write_json_atomic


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


def test_cells_are_written_as_cell_formats_them(tmp_path: Path) -> None:
    """Empty for None and NaN, 1/0 for bools, %.10g for floats, text without commas or
    newlines, whatever mix of types a row has (the line format is cached per mix)."""
    columns = ("t", "a", "b", "c", "d")
    rows = [
        {"t": 0.0, "a": 1 / 3, "b": np.float64(-2e-12), "c": True, "d": "run"},
        {"t": 0.002, "a": float("nan"), "b": np.float64("nan"), "c": False, "d": "a,b\nc"},
        {"t": 0.004, "a": -0.0, "b": np.float64(1e16), "c": 2, "d": "nan in the text"},
        {"t": 0.006, "a": float("inf"), "b": np.float32(0.1), "c": np.int64(7), "d": None},
        {"t": 0.008, "a": 123456789.123, "b": np.float64(1 / 7), "c": None},
    ]
    with RunLog(tmp_path / "log.csv", columns) as log:
        for row in rows:
            log.write(row)
    lines = (tmp_path / "log.csv").read_text().splitlines()
    assert lines[1:] == [",".join(_cell(row.get(c)) for c in columns) for row in rows]
    assert lines[2] == "0.002,,,0,a;b c"


def test_a_row_of_values_in_column_order(tmp_path: Path) -> None:
    with RunLog(tmp_path / "log.csv", ("t", "a", "mode")) as log:
        log.write_values([0.0, 0.25, "run"], 0.0)
        with pytest.raises(ValueError, match="2 values for 3 columns"):
            log.write_values([0.002, 0.5], 0.002)
    assert (tmp_path / "log.csv").read_text() == "t,a,mode\n0,0.25,run\n"


def test_sigkill_loses_at_most_the_flush_period(tmp_path: Path) -> None:
    path = tmp_path / "log.csv"
    t_base = time.time()
    script = textwrap.dedent(
        f"""
        import time
        from balancebot.runtime.recording import RunLog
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
