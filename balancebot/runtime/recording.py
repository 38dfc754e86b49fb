"""Crash-safe run logs: one CSV row per control tick, and a ``meta.json`` beside it.

Rows are buffered in memory and written with one ``os.write`` of whole lines at least every
``flush_period_s`` of loop time, so a crash or SIGKILL loses at most that much. Every line the
file terminates is whole; a SIGKILL that lands while the kernel copies a write can cut it at a
page boundary (Linux ends a write early on a fatal signal), leaving one unterminated last line,
which :func:`balancebot.analysis.runlog.read_run_log` leaves out. ``meta.json`` is written
before the loop starts and replaced atomically at the end.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from balancebot.core.closing import Closing

#: Columns every run log carries (the analysis reads these); drivers and the plant may add more.
LOG_COLUMNS: tuple[str, ...] = (
    "t",  # s, loop clock
    "cop_x", "cop_y",  # m, CoP estimate in the feet frame F (x the way the person faces)
    "dz_state",  # 0 stable, 1 border {1}, 2 outside {2}
    "dist_out",  # m, signed distance of the CoP to the DZ border (> 0 outside)
    "fresh",  # 1 when the mocap sample is fresh
    "f_x", "f_y", "f_z",  # N, human force on the handle, along F's axes
    "tau_x", "tau_y", "tau_z",  # N·m, along F's axes
    "ee_x", "ee_y", "ee_z",  # m, measured handle position in F
    "ref_x", "ref_y", "ref_z",  # m, admittance reference x_ref in F
    "xd_x", "xd_y", "xd_z",  # m, admittance output x_d in F
    "k_p1",  # N/m, stiffness along p1 on the admittance state
    "f_assist",  # N, the setpoint's force along the DZ's inward normal (> 0 inward), outside
    "base_x", "base_y", "base_yaw",  # m, m, rad, in the robot world W (odometry)
    "q1", "q2", "q3", "q4", "q5", "q6",  # rad, arm joints
    "reg_x", "reg_y", "reg_yaw",  # m, m, rad: the mocap world M in W (registration)
    "reg_residual",  # m RMS of the registration's hand/handle pairs
    "feet_x", "feet_y", "feet_yaw",  # m, m, rad: the feet frame F in the robot world W
    "elbow_rad",  # rad, the person's elbow flexion (mocap), empty when unknown
    "mode",  # loop mode: register, run, hold, stop
    "fault",  # fault or event name at this tick, empty otherwise
    "tick_us",  # µs spent computing this tick
)  # fmt: skip


def _cell(value: object) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.10g}"
    if isinstance(value, bool):
        return "1" if value else "0"
    return str(value).replace(",", ";").replace("\n", " ")


#: ``%`` conversions that format a value of these types as ``_cell`` does (a NaN aside).
_CONVERSIONS: dict[type, str] = {float: "%.10g", np.float64: "%.10g", int: "%d", bool: "%d"}
_FLOATS = frozenset((float, np.float64))  # the types among them that may hold a NaN


class RunLog(Closing):
    """Append-only CSV log with whole-line, periodic writes (``with RunLog(...) as log:``)."""

    def __init__(
        self, path: Path | str, columns: Iterable[str] = LOG_COLUMNS, flush_period_s: float = 0.1
    ):
        self.path = Path(path)
        self.columns = tuple(columns)
        self.flush_period_s = flush_period_s
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self._pending: list[str] = []
        #: per tuple of the row's value types: the line's ``%`` format, the cells ``_cell``
        #: makes, the float cells
        self._formats: dict[tuple[type, ...], tuple[str, list[int], list[int]]] = {}
        self._last_flush_t = -math.inf
        self.rows_written = 0
        self._emit(",".join(self.columns) + "\n")

    def _emit(self, text: str) -> None:
        data = text.encode()
        while data:
            n = os.write(self._fd, data)
            data = data[n:]

    def write(self, row: Mapping[str, Any]) -> None:
        """Queue one row (missing columns stay empty); flush when the period has passed."""
        self.write_values(map(row.get, self.columns), float(row.get("t", 0.0)))

    def write_values(self, values: Iterable[object], t: float) -> None:
        """Queue one row given as the values of ``columns`` in order, at loop time ``t`` [s];
        flush when the period has passed."""
        self._pending.append(self._line(list(values)))
        if t - self._last_flush_t >= self.flush_period_s:
            self.flush()
            self._last_flush_t = t

    def _line(self, values: list[object]) -> str:
        """The CSV line of ``values`` (modified), the same text as ``_cell`` of each, joined:
        numbers go through one ``%`` format per combination of value types (cached), other
        values through ``_cell``. ``%`` would write a NaN as "nan": NaN floats become None
        first (an empty cell, as ``_cell`` writes them)."""
        if len(values) != len(self.columns):
            raise ValueError(f"{len(values)} values for {len(self.columns)} columns")
        kinds = tuple(map(type, values))
        if kinds not in self._formats:
            self._formats[kinds] = (
                ",".join(_CONVERSIONS.get(k, "%s") for k in kinds) + "\n",
                [i for i, k in enumerate(kinds) if k not in _CONVERSIONS],
                [i for i, k in enumerate(kinds) if k in _FLOATS],
            )
        fmt, text_cells, float_cells = self._formats[kinds]
        nans = [i for i in float_cells if values[i] != values[i]]  # only NaN differs from itself
        if nans:
            for i in nans:
                values[i] = None
            return self._line(values)
        for i in text_cells:
            values[i] = _cell(values[i])
        return fmt % tuple(values)

    def flush(self) -> None:
        if self._pending and self._fd >= 0:
            self._emit("".join(self._pending))
            self.rows_written += len(self._pending)
            self._pending.clear()

    def close(self) -> None:
        if self._fd >= 0:
            self.flush()
            os.fsync(self._fd)
            os.close(self._fd)
            self._fd = -1


def write_json_atomic(path: Path | str, data: Mapping[str, object]) -> Path:
    """Write JSON through a temporary file and a rename, so readers never see half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(data, f, indent=2, default=_json_default)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return path


def _json_default(value: object) -> object:
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
