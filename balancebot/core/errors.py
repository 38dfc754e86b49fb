"""One exception hierarchy, one type per kind of failure; what the program does with each.

- ``ProfileError``: a bad profile file → one line naming the file and the field, exit 2.
- ``UsageError``: a bad command-line argument or combination → one line, exit 2.
- ``DriverError`` (and its parse errors): a device, its connection or its data failed → in
  the loop, the drivers' own stop (the loop ends at once, the log closed complete); before it,
  one line and exit 2.
- ``IKError``: the whole-body QP had no solution → controlled stop (``Fault.IK``), with the
  configuration, the target and the solver's word as evidence.
The loop's other faults (stale or stuck F/T, stale mocap, force cap, …) are not exceptions:
the tick notes them (:mod:`balancebot.core.outcomes`) and holds or stops. A programming error
(a stage called with dt ≤ 0, an array of the wrong shape) is a ``ValueError``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


class BalancebotError(Exception):
    """Root of every error balancebot raises on purpose."""


class ProfileError(BalancebotError):
    """A profile file is missing, malformed or out of range (names the file and field)."""

    def __init__(self, path: str | Path, field: str, problem: str):
        self.path, self.field, self.problem = str(path), field, problem
        where = f"{self.path}: {field}" if field else self.path
        super().__init__(f"{where}: {problem}")


class UsageError(BalancebotError):
    """A command-line argument or combination that cannot be honoured."""


class DriverError(BalancebotError):
    """A sensor or robot driver failed (connection, protocol, hardware fault)."""


class IKError(BalancebotError):
    """The whole-body QP had no solution for the target from the configuration.

    ``q`` (9,): the configuration solved from; ``T_W_target``: the handle target (4×4, W);
    ``status``: what the solver said ("" when the inputs were rejected before solving).
    """

    def __init__(self, problem: str, q: np.ndarray, T_W_target: np.ndarray, status: str = ""):
        self.q, self.T_W_target, self.status = np.array(q), np.array(T_W_target), status
        super().__init__(problem)
