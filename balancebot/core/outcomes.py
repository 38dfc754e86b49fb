"""What the loop decides, as types: its mode, the faults it notes, why a run ended.

The values are the words the run log and ``meta.json`` carry (``StrEnum``: a member is its
string), so the log, the fault matrix and the analysis share one vocabulary. See
docs/architecture.md#stop-behaviours for which fault leads to which behaviour.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum


class Mode(StrEnum):
    """The loop's mode at a tick (the log's ``mode`` column)."""

    REGISTER = "register"  # the start-up motion that registers the mocap world
    RUN = "run"  # the strategy acts (possibly crossfading with a hold)
    HOLD = "hold"  # a stiff spring holds the handle; no new assistance decisions
    STOP = "stop"  # controlled deceleration to rest; the run ends there


class Fault(StrEnum):
    """What the loop notes in the log's ``fault`` column and counts in the summary."""

    FT_FAULT = "ft_fault"  # F/T reading out of range or non-finite → stop
    FT_STALE = "ft_stale"  # no new F/T reading for safety.ft_stale_s → stop
    FT_STUCK = "ft_stuck"  # bit-identical F/T readings for safety.ft_stuck_s → stop
    IK = "ik"  # the whole-body QP failed → stop
    REGISTRATION = "registration"  # refused at start-up → stop; residual in the run → hold
    FORCE_CAP = "force_cap"  # interaction force above the cap → hold
    GRIP = "grip"  # the strategy pushes and no hand force for safety.grip_lost_s → hold
    TRACKING = "tracking"  # x_d held at a wind-up bound for safety.tracking_hold_s → hold
    MOCAP_STALE = "mocap_stale"  # no new mocap sample for safety.mocap_stale_s → hold
    DRIVER = "driver"  # a driver raised → the drivers' own stop
    INTERRUPTED = "interrupted"  # Ctrl-C → stop


#: Holds noted as events in the log (a stale mocap is visible in the ``fresh`` column).
HOLD_EVENTS = frozenset({Fault.FORCE_CAP, Fault.GRIP, Fault.REGISTRATION, Fault.TRACKING})


@dataclass(frozen=True)
class Note:
    """One fault with its evidence in words; ``str`` is the log's cell (``ik: …``)."""

    fault: Fault
    detail: str = ""

    def __str__(self) -> str:
        return f"{self.fault}: {self.detail}" if self.detail else str(self.fault)


class StopReason(StrEnum):
    """Why a run of the loop ended."""

    NOT_STARTED = "not started"  # the session failed before the first tick
    DURATION = "duration"  # the requested duration passed
    DONE = "done"  # the session's own end (a simulated trial's outcome)
    INTERRUPTED = "interrupted"  # Ctrl-C
    REFUSED = "refused"  # the registration refused the run: it never started
    FAULT = "fault"  # a fault of the tick stopped it (the summary's note says which)
    DRIVER = "driver"  # a driver raised
    STOPPED = "stopped"  # the safety filter came to rest for another reason
    CRASHED = "crashed"  # an unexpected exception (its type and message in the detail)
