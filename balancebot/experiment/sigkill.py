"""A ``balancebot run --sim`` subprocess SIGKILLed mid-run: what the crash-safe run log kept."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from balancebot.core.errors import DriverError


@dataclass(frozen=True)
class KillMeasurement:
    """What a SIGKILLed ``run --sim`` left behind, and how its log was being flushed."""

    rows_logged: int
    complete_lines: bool  # every terminated line has the header's number of cells
    contiguous: bool  # no tick missing between the first and the last row
    last_t_s: float  # loop time of the last row kept
    flush_step_max_s: float  # largest loop-time step between two flushes seen before the kill
    flush_wall_max_s: float  # largest wall-time gap between two flushes seen before the kill
    tick_s: float  # loop period seen in the log [s]
    rtf: float  # loop time / wall time while it ran
    rows_lost_est: int  # ticks computed after the last flush, from the kill instant × rtf
    meta_status: str  # meta.json's status after the kill
    torn_tail_bytes: int = 0  # an unterminated last line: a write the kill cut at a page


def _last_t(path: Path) -> float | None:
    """Loop time of the last complete row of a growing log (None before the first row)."""
    with open(path, "rb") as f:
        size = f.seek(0, os.SEEK_END)
        f.seek(max(0, size - 8192))
        lines = f.read().split(b"\n")[:-1]  # the text after the last \n is incomplete
    if len(lines) < 2 or lines[-1].startswith(b"t,"):
        return None
    return float(lines[-1].split(b",", 1)[0])


def balancebot_command(*args: str) -> list[str]:
    """The ``balancebot`` console entry point run by this interpreter."""
    return [sys.executable, "-c", "from balancebot.cli.app import main; main()", *args]


def sigkill_run(
    out_dir: Path,
    strategy: str,
    kill_at_s: float = 3.0,
    kill_delay_frac: float = 0.5,
    seed: int = 0,
    timeout_s: float = 120.0,
) -> KillMeasurement:
    """Start ``balancebot run --sim --duration 20``, watch its log's flushes, SIGKILL it
    ``kill_delay_frac`` of the median wall time between flushes after the first flush past
    ``kill_at_s`` of loop time (mid-way between two flushes, whatever the machine's speed)."""
    out_dir = Path(out_dir)
    log_path = out_dir / "log.csv"
    args = ("run", "--sim", "--strategy", strategy, "--duration", "20", "--seed", str(seed))
    proc = subprocess.Popen(
        balancebot_command(*args, "--out", str(out_dir)),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    stderr = proc.stderr
    assert stderr is not None  # a pipe: stderr=PIPE
    flushes: list[tuple[float, float]] = []  # (wall, loop time of the last row)
    size = -1
    deadline = time.monotonic() + timeout_s
    try:
        while True:
            if proc.poll() is not None:
                raise DriverError(
                    f"balancebot run --sim ended before the kill: {stderr.read().decode()}"
                )
            if time.monotonic() > deadline:
                raise DriverError(f"no log past {kill_at_s} s within {timeout_s} s")
            if log_path.exists() and log_path.stat().st_size != size:
                size = log_path.stat().st_size
                t = _last_t(log_path)
                if t is not None:
                    flushes.append((time.monotonic(), t))
                    if t >= kill_at_s:
                        break
            time.sleep(0.0005)
        wall = [w for w, _ in flushes]
        time.sleep(kill_delay_frac * float(np.median(np.diff(wall))) if len(wall) > 2 else 0.0)
        kill_wall = time.monotonic()
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        stderr.close()
    return _measure_kill(out_dir, flushes, kill_wall)


def _measure_kill(
    out_dir: Path, flushes: list[tuple[float, float]], kill_wall: float
) -> KillMeasurement:
    lines = (out_dir / "log.csv").read_bytes()
    rows = lines.split(b"\n")
    torn_tail_bytes = len(rows[-1])  # a write the kill interrupted (the reader leaves it out)
    rows = rows[:-1]
    width = rows[0].count(b",")
    complete = all(r.count(b",") == width for r in rows)
    ts = np.array([float(r.split(b",", 1)[0]) for r in rows[1:]])
    dt_s = float(np.median(np.diff(ts)))
    contiguous = bool(np.allclose(np.diff(ts), dt_s, atol=1e-6))
    wall, loop = np.array(flushes).T
    rtf = float((loop[-1] - loop[0]) / (wall[-1] - wall[0]))
    lost_s = max(0.0, loop[-1] + (kill_wall - wall[-1]) * rtf - ts[-1])
    meta = json.loads((out_dir / "meta.json").read_text(encoding="utf-8"))
    return KillMeasurement(
        rows_logged=len(ts),
        complete_lines=complete,
        contiguous=contiguous,
        last_t_s=float(ts[-1]),
        flush_step_max_s=float(np.max(np.diff(loop))),
        flush_wall_max_s=float(np.max(np.diff(wall))),
        tick_s=dt_s,
        rtf=rtf,
        rows_lost_est=round(lost_s / dt_s),
        meta_status=str(meta.get("status")),
        torn_tail_bytes=torn_tail_bytes,
    )
