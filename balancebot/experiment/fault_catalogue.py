"""The fault matrix's catalogue: each fault, the role it misbehaves in, when, and the
behaviour the safety policy asks of the loop (docs/architecture.md#stop-behaviours)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from typing import Literal

from balancebot.core.errors import UsageError
from balancebot.sim.faults import (
    Window,
)

MOCAP_ROTATED_P = (1.0, 0.0, -1.0, 0.0)  # MVN world in the plant's: turned by π, 1 m off
MOCAP_HEADING_ERROR_RAD = math.radians(10.0)
ODOMETRY_DRIFT_RAD_S = math.radians(0.5)
PULL_ONSET_S, PULL_S, PULL_N = 2.0, 2.0, 60.0  # s of plant time, s, N upward
LET_GO_DELAY_S = 0.5  # s after the person's loss of balance: the strategy is assisting
QUIET_ONSET_S = 1.7  # s of plant time: after the 0.4 s bias and the 1.2 s registration motion
ASSIST_DELAY_S = 0.1  # s after the person's loss of balance (``exit``)


class CellOutcome(StrEnum):
    """What a cell of the matrix shows (precedence as in the module docstring)."""

    FELL = "fell"
    STOPPED = "stopped"
    HELD = "held"
    RECOVERED = "recovered"
    UNRESOLVED = "unresolved"
    KILLED = "killed"
    CORRUPT_LOG = "corrupt log"  # sigkill: the log lost lines or the meta its status
    AT_REST = "at_rest"  # person faults: the robot came to rest after the release …
    MOVING = "moving"  # … or did not, within strategy.stiffness_ramp_s + safety.stop_time_s


@dataclass(frozen=True)
class FaultSpec:
    """One fault of the matrix: which role misbehaves, how, and when."""

    name: str
    role: Literal[
        "none", "mocap", "wrench", "robot", "clock", "start", "process", "world", "person"
    ]
    kind: str
    window: Window
    expect: CellOutcome  # the behaviour the fault must produce
    description: str


def _quiet(duration_s: float = math.inf) -> Window:
    return Window("start", QUIET_ONSET_S, duration_s)


def _assist(duration_s: float = math.inf) -> Window:
    return Window("exit", ASSIST_DELAY_S, duration_s)


FAULTS: dict[str, FaultSpec] = {
    f.name: f
    for f in (
        FaultSpec(
            "none", "none", "", _quiet(0.0), CellOutcome.RECOVERED, "no fault (the baseline)"
        ),
        FaultSpec(
            "mocap_dropout_short_quiet", "mocap", "dropout", _quiet(0.05), CellOutcome.RECOVERED,
            "mocap silent 0.05 s in quiet stance (below mocap_stale_s)",
        ),
        FaultSpec(
            "mocap_dropout_short_assist", "mocap", "dropout", _assist(0.05), CellOutcome.RECOVERED,
            "mocap silent 0.05 s while assisting",
        ),
        FaultSpec(
            "mocap_dropout_long_quiet", "mocap", "dropout", _quiet(1.0), CellOutcome.HELD,
            "mocap silent 1 s in quiet stance",
        ),
        FaultSpec(
            "mocap_dropout_long_assist", "mocap", "dropout", _assist(1.0), CellOutcome.HELD,
            "mocap silent 1 s while assisting",
        ),
        FaultSpec(
            "mocap_latency", "mocap", "latency", _quiet(), CellOutcome.RECOVERED,
            "every sample 0.06 s + U(0, 0.03) s late from quiet stance on",
        ),
        FaultSpec(
            "mocap_restart", "mocap", "restart", _assist(0.3), CellOutcome.HELD,
            "MVN restarts while assisting: 0.3 s silent, then the counter from 0",
        ),
        FaultSpec(
            "ft_dropout", "wrench", "dropout", _assist(), CellOutcome.STOPPED,
            "F/T silent from 0.1 s after the loss of balance",
        ),
        FaultSpec(
            "ft_spike", "wrench", "spike", _assist(), CellOutcome.STOPPED,
            "one F/T reading 2 × force_range beyond the range on f_x",
        ),
        FaultSpec(
            "ft_nan", "wrench", "nan", _assist(0.05), CellOutcome.STOPPED,
            "F/T readings NaN for 0.05 s while assisting",
        ),
        FaultSpec(
            "ft_stuck", "wrench", "stuck", _assist(), CellOutcome.STOPPED,
            "F/T repeats one reading (counter still counting) while assisting",
        ),
        FaultSpec(
            "robot_command_failure", "robot", "raise", _assist(), CellOutcome.STOPPED,
            "robot.command raises DriverError while assisting",
        ),
        FaultSpec(
            "joint_near_limit", "start", "wrist_3", Window("start", 0.0), CellOutcome.RECOVERED,
            "wrist_3 starts 0.05 rad inside its lower limit",
        ),
        FaultSpec(
            "ctrl_c", "clock", "interrupt", _assist(), CellOutcome.STOPPED,
            "KeyboardInterrupt from the clock's wait while assisting",
        ),
        FaultSpec(
            "sigkill", "process", "sigkill", Window("start", 3.0), CellOutcome.KILLED,
            "balancebot run --sim SIGKILLed after 3 s of loop time",
        ),
        FaultSpec(
            "mocap_frame_rotated", "world", "rotated", _quiet(0.0), CellOutcome.RECOVERED,
            "the MVN world turned by π and offset by 1 m from the person's",
        ),
        FaultSpec(
            "mocap_heading_error", "world", "heading", _quiet(0.0), CellOutcome.RECOVERED,
            "the MVN heading reset 10° off the person's",
        ),
        FaultSpec(
            "odometry_drift", "robot", "drift", Window("start", 0.0), CellOutcome.RECOVERED,
            f"the base odometry turns {math.degrees(ODOMETRY_DRIFT_RAD_S):g}°/s from the start",
        ),
        FaultSpec(
            "release_after_pull", "person", "pull", Window("start", PULL_ONSET_S, PULL_S),
            CellOutcome.AT_REST,
            f"the person pulls the handle up with {PULL_N:g} N for {PULL_S:g} s, then lets go",
        ),
        FaultSpec(
            "release_while_assisting", "person", "let_go", Window("exit", LET_GO_DELAY_S),
            CellOutcome.AT_REST,
            f"the person lets go of the handle {LET_GO_DELAY_S:g} s after the loss of balance",
        ),
        FaultSpec(
            "reexit_other_edge", "mocap", "script", _assist(3.0), CellOutcome.RECOVERED,
            "the suit reports a forward exit, re-entry and a backward exit within the ramp",
        ),
    )
}  # fmt: skip
DEFAULT_STRATEGIES = ("fsa", "mba", "hwa")
NEAR_LIMIT_JOINT = 5  # wrist_3
NEAR_LIMIT_MARGIN_RAD = 0.05
MOCAP_LATENCY_S, MOCAP_JITTER_S = 0.06, 0.03


def parse_faults(text: str | None) -> tuple[str, ...]:
    """Names from a comma-separated list (None or "all" = every fault); UsageError if unknown."""
    if text is None or text.strip().lower() == "all":
        return tuple(FAULTS)
    names = tuple(n.strip().lower() for n in text.split(",") if n.strip())
    unknown = [n for n in names if n not in FAULTS]
    if unknown or not names:
        raise UsageError(
            f"unknown fault {unknown[0] if unknown else text!r}: choose from {', '.join(FAULTS)}"
        )
    return names
