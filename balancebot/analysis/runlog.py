"""Read a run-log CSV into frozen numpy columns (empty cells → NaN, text columns kept as str)."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

import numpy as np

from balancebot.core.errors import BalancebotError

#: Columns that hold names, never numbers (``person`` only in simulation logs).
TEXT_COLUMNS: frozenset[str] = frozenset({"mode", "fault", "person"})

#: Columns segmentation and the indices need.
REQUIRED_COLUMNS: tuple[str, ...] = ("t", "cop_x", "dz_state", "dist_out", "f_x", "f_z", "fault")


class RunLogError(BalancebotError):
    """A run log (or its meta file) is missing, malformed or lacks a column or key."""

    def __init__(self, path: Path | str, column: str, problem: str):
        self.path, self.column, self.problem = str(path), column, problem
        where = f"{self.path}: column {column!r}" if column else self.path
        super().__init__(f"{where}: {problem}")


@dataclass(frozen=True)
class RunLogData:
    """One run log: ``columns[name]`` is a read-only float array (or str array for text)."""

    path: Path
    columns: Mapping[str, np.ndarray]

    def __len__(self) -> int:
        return len(self.columns["t"]) if "t" in self.columns else 0

    def __contains__(self, name: object) -> bool:
        return name in self.columns

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.columns[name]
        except KeyError:
            raise RunLogError(self.path, name, "no such column in the log") from None


def _float(cell: str) -> float:
    return float(cell) if cell.strip() else math.nan


def _column(name: str, cells: list[str]) -> np.ndarray:
    if name in TEXT_COLUMNS:
        array = np.asarray(cells, dtype=str)
    else:
        try:
            array = np.asarray([_float(c) for c in cells], dtype=float)
        except ValueError:
            array = np.asarray(cells, dtype=str)
    array.setflags(write=False)
    return array


def read_run_log(path: Path | str, required: Iterable[str] = REQUIRED_COLUMNS) -> RunLogData:
    """Read ``path``; raise :class:`RunLogError` naming the file and column on any problem.

    Numeric columns become float arrays with NaN for empty cells; :data:`TEXT_COLUMNS` and any
    column with a non-numeric cell stay str arrays. A row with the wrong number of cells is an
    error (:class:`balancebot.runtime.recording.RunLog` writes whole lines only). A last line
    without its newline is a write the process did not finish (killed while the kernel copied
    it: Linux stops a write at a page boundary on a fatal signal) and is left out.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as err:
        raise RunLogError(path, "", f"cannot read: {err}") from None
    if not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]  # the unfinished last write
    rows = list(csv.reader(io.StringIO(text, newline="")))
    if not rows:
        raise RunLogError(path, "", "empty file (no header)")
    header, body = rows[0], rows[1:]
    for k, row in enumerate(body, start=2):
        if len(row) != len(header):
            raise RunLogError(path, "", f"line {k} has {len(row)} cells, header {len(header)}")
    cells = {name: [row[j] for row in body] for j, name in enumerate(header)}
    data = RunLogData(path, MappingProxyType({n: _column(n, c) for n, c in cells.items()}))
    for name in required:
        column = data[name]
        if name not in TEXT_COLUMNS and column.dtype.kind != "f":
            raise RunLogError(path, name, "expected numbers, found text")
    return data
