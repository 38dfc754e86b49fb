"""One exception hierarchy; the loop maps each branch to a defined stop behaviour.

- ``ProfileError``, ``UsageError``: bad input before the loop starts -> clear message, exit 2.
- ``StaleInput``: a stream stopped delivering -> hold (mocap) or controlled stop (F/T).
- ``DriverError``: hardware or network failure -> controlled stop, log closed.
- ``SafetyStop``: a watchdog or limit fired -> controlled stop.
"""

from __future__ import annotations

from pathlib import Path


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


class StaleInput(BalancebotError):
    """An input stream delivered nothing new for longer than allowed."""


class SafetyStop(BalancebotError):
    """A safety watchdog or limit demanded a controlled stop."""


class IKError(BalancebotError):
    """The whole-body QP had no solution."""
