"""The fault × strategy matrix (docs/architecture.md#faults): the catalogue, one cell, the matrix.

A cell runs one forward trial of one subject with one fault injected by the wrappers of
:mod:`balancebot.sim.faults`; ``sigkill`` is different: a ``balancebot run --sim`` subprocess
killed mid-run, to measure what the crash-safe log kept (:mod:`balancebot.experiment.sigkill`).

Outcome of one cell (precedence in this order): ``fell`` (the person stepped, also in the
2 s after an early stop, the robot at rest), ``stopped`` (the loop ended before the trial
did), ``held`` (some ticks in mode hold, then recovered), ``recovered``, ``unresolved``
(neither recovered nor stepped by the trial timeout); ``killed`` for ``sigkill``.
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from balancebot.analysis.runlog import read_run_log
from balancebot.control.strategies import STRATEGIES
from balancebot.core.errors import UsageError
from balancebot.core.feet import Pose2
from balancebot.core.physics import GRAVITY_M_S2 as GRAVITY
from balancebot.core.profiles import RobotProfile, SubjectProfile
from balancebot.experiment.campaign import (
    SIM_COLUMNS,
    TRIAL_TIMEOUT_S,
    CampaignConfig,
    TrialDriver,
    calibrate,
    population,
)
from balancebot.experiment.executor import LocalPool, run_ordered
from balancebot.experiment.sigkill import sigkill_run
from balancebot.robot.model import ARM, N_JOINTS, ROBOT_JOINTS, URDF_PATH
from balancebot.runtime.loop import ControlTick, LoopSummary, Roles
from balancebot.runtime.session import run_session
from balancebot.sim.faults import (
    EVENT_PREFIX,
    CorruptWrench,
    DriftingOdometry,
    DroppingMocap,
    Injection,
    InterruptingClock,
    LaggingMocap,
    RecordingRobot,
    RestartingMocap,
    ScriptedMocap,
    Window,
    reexit_path,
    start_near_limit,
)
from balancebot.sim.person import PersonParams
from balancebot.sim.plant import Plant

MOCAP_ROTATED_P = (1.0, 0.0, -1.0, 0.0)  # MVN world in the plant's: turned by π, 1 m off
MOCAP_HEADING_ERROR_RAD = math.radians(10.0)
ODOMETRY_DRIFT_RAD_S = math.radians(0.5)
PULL_ONSET_S, PULL_S, PULL_N = 2.0, 2.0, 60.0  # s of plant time, s, N upward
AFTER_STOP_S = 2.0  # s the person is simulated on after an early stop, the robot at rest
QUIET_ONSET_S = 1.7  # s of plant time: after the 0.4 s bias and the 1.2 s registration motion
ASSIST_DELAY_S = 0.1  # s after the person's loss of balance (``exit``)
FLUSH_PERIOD_S = 0.1  # s of loop time: the run log's flush bound (recording.RunLog)
TRUTH_FORCE_COLUMN = "true_force_N"
#: The handle's force on the person along the way they face [N] (the plant's truth): in a
#: forward fall a positive value pulls them further forward, outward.
TRUTH_FORCE_X_COLUMN = "true_force_x_N"


# -- the catalogue ----------------------------------------------------------------------------


@dataclass(frozen=True)
class FaultSpec:
    """One fault of the matrix: which role misbehaves, how, and when."""

    name: str
    role: Literal[
        "none", "mocap", "wrench", "robot", "clock", "start", "process", "world", "person"
    ]
    kind: str
    window: Window
    expect: str  # DESIGN §6: the behaviour the fault must produce
    description: str


def _quiet(duration_s: float = math.inf) -> Window:
    return Window("start", QUIET_ONSET_S, duration_s)


def _assist(duration_s: float = math.inf) -> Window:
    return Window("exit", ASSIST_DELAY_S, duration_s)


FAULTS: dict[str, FaultSpec] = {
    f.name: f
    for f in (
        FaultSpec("none", "none", "", _quiet(0.0), "recovered", "no fault (the baseline)"),
        FaultSpec(
            "mocap_dropout_short_quiet", "mocap", "dropout", _quiet(0.05), "recovered",
            "mocap silent 0.05 s in quiet stance (below mocap_stale_s)",
        ),
        FaultSpec(
            "mocap_dropout_short_assist", "mocap", "dropout", _assist(0.05), "recovered",
            "mocap silent 0.05 s while assisting",
        ),
        FaultSpec(
            "mocap_dropout_long_quiet", "mocap", "dropout", _quiet(1.0), "held",
            "mocap silent 1 s in quiet stance",
        ),
        FaultSpec(
            "mocap_dropout_long_assist", "mocap", "dropout", _assist(1.0), "held",
            "mocap silent 1 s while assisting",
        ),
        FaultSpec(
            "mocap_latency", "mocap", "latency", _quiet(), "recovered",
            "every sample 0.06 s + U(0, 0.03) s late from quiet stance on",
        ),
        FaultSpec(
            "mocap_restart", "mocap", "restart", _assist(0.3), "held",
            "MVN restarts while assisting: 0.3 s silent, then the counter from 0",
        ),
        FaultSpec(
            "ft_dropout", "wrench", "dropout", _assist(), "stopped",
            "F/T silent from 0.1 s after the loss of balance",
        ),
        FaultSpec(
            "ft_spike", "wrench", "spike", _assist(), "stopped",
            "one F/T reading 2 × force_range beyond the range on f_x",
        ),
        FaultSpec(
            "ft_nan", "wrench", "nan", _assist(0.05), "stopped",
            "F/T readings NaN for 0.05 s while assisting",
        ),
        FaultSpec(
            "ft_stuck", "wrench", "stuck", _assist(), "stopped",
            "F/T repeats one reading (counter still counting) while assisting",
        ),
        FaultSpec(
            "robot_command_failure", "robot", "raise", _assist(), "stopped",
            "robot.command raises DriverError while assisting",
        ),
        FaultSpec(
            "joint_near_limit", "start", "wrist_3", Window("start", 0.0), "recovered",
            "wrist_3 starts 0.05 rad inside its lower limit",
        ),
        FaultSpec(
            "ctrl_c", "clock", "interrupt", _assist(), "stopped",
            "KeyboardInterrupt from the clock's wait while assisting",
        ),
        FaultSpec(
            "sigkill", "process", "sigkill", Window("start", 3.0), "killed",
            "balancebot run --sim SIGKILLed after 3 s of loop time",
        ),
        FaultSpec(
            "mocap_frame_rotated", "world", "rotated", _quiet(0.0), "recovered",
            "the MVN world turned by π and offset by 1 m from the person's",
        ),
        FaultSpec(
            "mocap_heading_error", "world", "heading", _quiet(0.0), "recovered",
            "the MVN heading reset 10° off the person's",
        ),
        FaultSpec(
            "odometry_drift", "robot", "drift", Window("start", 0.0), "recovered",
            f"the base odometry turns {math.degrees(ODOMETRY_DRIFT_RAD_S):g}°/s from the start",
        ),
        FaultSpec(
            "release_after_pull", "person", "pull", Window("start", PULL_ONSET_S, PULL_S),
            "at_rest",
            f"the person pulls the handle up with {PULL_N:g} N for {PULL_S:g} s, then lets go",
        ),
        FaultSpec(
            "reexit_other_edge", "mocap", "script", _assist(3.0), "recovered",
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


# -- one cell ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class CellResult:
    """One fault × strategy cell of the matrix."""

    fault: str
    strategy: str
    expected: str  # the outcome DESIGN §6 asks for
    outcome: str
    reason: str  # how the loop ended
    peak_force_pct_bw: float  # true hand force, % of body weight
    rows_expected: int  # ticks the loop ran (its duration at the control rate)
    rows_logged: int
    rows_lost: int
    injected_t_s: float | None  # log time of the first inject event (sigkill: of the kill)
    hold_s: float  # time in mode hold [s]
    controlled_stop: bool | None  # commands ramped to rest within the limits (None: no stop)
    stop_calls: int  # robot.stop() calls
    joint_margin_min_rad: float  # smallest distance of an arm joint to its limit
    flush_bound_rows: int  # rows in the flush period (sigkill: lost rows must stay below)
    log: str
    outward_N: float = 0.0  # largest force the setpoint rendered outward of the DZ [N]
    rest_after_release_s: float | None = None  # release → robot at rest (person faults)


class _FaultTrials(TrialDriver):
    """A trial driver whose log rows also carry the true hand force and the inject events.

    For the ``person`` faults (the scripted pull) no trial starts: the person stands quietly;
    while the injection is active the handle carries the pull alone (the hand's coupling
    replaced by a PULL_N upward force on the grip), then it is let go; done 2 s after."""

    def __init__(self, plant: Plant, injection: Injection | None, spec: FaultSpec):
        self._pulling = spec.role == "person"
        if self._pulling:
            self.plant, self._ended_at, self._n_events = plant, None, 0
        else:
            super().__init__(plant, +1)
        self._injection = injection
        self.released_t: float | None = None  # plant time the hand let go

    def done(self) -> bool:
        if self._pulling:
            return self.released_t is not None and self.plant.t >= self.released_t + 2.0
        return super().done()

    def extra(self) -> tuple[list[object], str]:
        values, event = super().extra()
        force = self.plant.hand_force_W
        values += [math.hypot(*force), force[0]]  # TRUTH_FORCE_COLUMN, TRUTH_FORCE_X_COLUMN
        if self._injection is not None:
            active = self._injection.active()  # onset and end events on time
            if self._pulling:
                self._pull(active)
            event = ";".join(filter(None, (event, self._injection.pop_events())))
        return values, event

    def _pull(self, active: bool) -> None:
        """While active the hand's force on the handle is the scripted load alone; then let go."""
        plant = self.plant
        if active:
            if plant.grip_held:
                plant.release_grip()
            plant.handle_load_W = (0.0, 0.0, PULL_N)
        elif plant.handle_load_W != (0.0, 0.0, 0.0):
            plant.handle_load_W = (0.0, 0.0, 0.0)
            self.released_t = plant.t


def fault_roles(
    plant: Plant, spec: FaultSpec, injection: Injection | None, seed: int, dz_F: np.ndarray
) -> tuple[Roles, RecordingRobot]:
    """The plant's roles with ``spec``'s wrapper in place (the robot always recorded)."""
    mocap, wrench, clock = plant.mocap, plant.wrench_source, plant.clock
    inner_robot = plant.robot
    if injection is not None and spec.role == "robot" and spec.kind == "drift":
        inner_robot = DriftingOdometry(plant.robot, injection, ODOMETRY_DRIFT_RAD_S)
    failing = injection if spec.role == "robot" and spec.kind == "raise" else None
    robot = RecordingRobot(inner_robot, plant, failing)
    if injection is not None:
        if spec.role == "mocap" and spec.kind == "script":
            mocap = ScriptedMocap(mocap, injection, reexit_path(dz_F))
        elif spec.role == "mocap" and spec.kind == "dropout":
            mocap = DroppingMocap(mocap, injection)
        elif spec.role == "mocap" and spec.kind == "latency":
            mocap = LaggingMocap(mocap, injection, MOCAP_LATENCY_S, MOCAP_JITTER_S, seed)
        elif spec.role == "mocap":
            mocap = RestartingMocap(mocap, injection)
        elif spec.role == "wrench":
            spike_N = 2.0 * plant.profile.wrench.force_range
            wrench = CorruptWrench(wrench, injection, spec.kind, spike_N)  # type: ignore[arg-type]
        elif spec.role == "clock":
            clock = InterruptingClock(clock, injection)
    return Roles(mocap, wrench, robot, clock), robot


def controlled_stop(commands: Sequence[np.ndarray], robot: RobotProfile) -> bool:
    """The commands end at rest and never change faster than the acceleration limits."""
    if not commands:
        return True
    q = np.array(commands)
    qdd_max = ROBOT_JOINTS.within(robot).qdd_max
    steps_ok = np.all(np.abs(np.diff(q, axis=0)) <= qdd_max * robot.control.dt * 1.0001)
    return bool(steps_ok and not q[-1].any())


def _settle_after_stop(plant: Plant, seconds: float) -> None:
    """The person goes on with the robot commanded to rest (it decelerates in the plant)."""
    for _ in range(round(seconds / plant.control_dt)):
        plant.robot.command(np.zeros(N_JOINTS))
        plant.clock.wait()


def _outcome(plant: Plant, summary: LoopSummary, hold_ticks: int) -> str:
    if any(e.name == "step" for e in plant.events):
        return "fell"
    if summary.reason not in ("done", "duration"):
        return "stopped"
    if plant.behaviour.outcome == "recovered":
        return "held" if hold_ticks else "recovered"
    return "unresolved"


def run_cell(
    robot: RobotProfile,
    person: PersonParams,
    subject: SubjectProfile,
    strategy: str,
    fault: str,
    log_path: Path,
    seed: int = 0,
    T_W_M: Pose2 | None = None,
) -> CellResult:
    """One forward trial of ``subject`` under ``fault`` (not ``sigkill``), logged to
    ``log_path``. ``T_W_M`` given skips the registration and takes that transform as known
    (e.g. the identity: the two worlds assumed one, as before registration existed)."""
    spec = FAULTS[fault]
    if spec.role == "process":
        raise UsageError("sigkill runs a subprocess: use sigkill_cell()")
    plant = Plant(robot, subject, person, seed=seed, mocap_world_P=_mocap_world(spec))
    try:
        passive = spec.role in ("none", "start", "world")
        injection = None if passive else Injection(fault, plant, spec.window)
        if spec.role == "start":
            start_near_limit(plant, NEAR_LIMIT_JOINT, NEAR_LIMIT_MARGIN_RAD)
        dz_F = subject.dz.polygon_F if subject.dz is not None else np.zeros((0, 2))
        roles, recorder = fault_roles(plant, spec, injection, seed, dz_F)
        tick = ControlTick(robot, subject, strategy, URDF_PATH, T_W_M=T_W_M)
        trials = _FaultTrials(plant, injection, spec)
        meta = {"fault": fault, "strategy": strategy, "subject": subject.id, "seed": seed}
        summary = run_session(
            tick, roles, log_path, meta, TRIAL_TIMEOUT_S,
            done=trials.done, extra=trials.extra,
            extra_columns=(*SIM_COLUMNS, TRUTH_FORCE_COLUMN, TRUTH_FORCE_X_COLUMN),
        )  # fmt: skip
        stopped_early = summary.reason not in ("done", "duration")
        if stopped_early:
            _settle_after_stop(plant, AFTER_STOP_S)
        log = read_run_log(log_path)
        dt = robot.control.dt
        rows_expected = round(summary.duration_s / dt) + 1
        holds = int(np.count_nonzero(log["mode"] == "hold"))
        injected = [i for i, f in enumerate(log["fault"]) if EVENT_PREFIX + fault in f]
        limits = ROBOT_JOINTS.q_max[ARM]
        arm_q = np.column_stack([log[f"q{i}"] for i in range(1, 7)])
        assist = log["f_assist"][np.isfinite(log["f_assist"])]
        rest_s = _rest_after(recorder, trials.released_t, robot.safety.rest_speed)
        outcome = _outcome(plant, summary, holds)
        if spec.expect == "at_rest":
            outcome = (
                "at_rest"
                if rest_s is not None and rest_s <= robot.safety.stop_time_s
                else ("moving")
            )
        return CellResult(
            fault=fault,
            strategy=strategy,
            expected=spec.expect,
            outcome=outcome,
            reason=summary.reason,
            peak_force_pct_bw=float(
                100.0 * np.nanmax(log[TRUTH_FORCE_COLUMN]) / (subject.mass * GRAVITY)
            ),
            rows_expected=rows_expected,
            rows_logged=len(log),
            rows_lost=rows_expected - len(log),
            injected_t_s=float(log["t"][injected[0]]) if injected else None,
            hold_s=holds * dt,
            controlled_stop=controlled_stop(recorder.commands, robot) if stopped_early else None,
            stop_calls=recorder.stop_calls,
            joint_margin_min_rad=float(np.min(limits - np.abs(arm_q))),
            flush_bound_rows=round(FLUSH_PERIOD_S / dt),
            log=str(log_path),
            outward_N=float(max(0.0, -np.min(assist))) if len(assist) else 0.0,
            rest_after_release_s=rest_s,
        )
    finally:
        plant.close()


def _mocap_world(spec: FaultSpec) -> Pose2:
    """Where the MVN world lies in the plant's world for this fault (default: the person's)."""
    if spec.kind == "rotated":
        return MOCAP_ROTATED_P
    if spec.kind == "heading":
        return (0.0, 0.0, math.cos(MOCAP_HEADING_ERROR_RAD), math.sin(MOCAP_HEADING_ERROR_RAD))
    return (0.0, 0.0, 1.0, 0.0)


def _rest_after(
    recorder: RecordingRobot, t_release: float | None, rest_speed: float
) -> float | None:
    """Seconds from ``t_release`` until the commands stay below ``rest_speed`` (None: never,
    or no release)."""
    if t_release is None or not recorder.commands:
        return None
    times = np.array(recorder.times)
    moving = np.max(np.abs(np.array(recorder.commands)), axis=1) >= rest_speed
    after = times >= t_release
    if not after.any():
        return None
    last_moving = np.flatnonzero(moving & after)
    if len(last_moving) == 0:
        return 0.0
    i = last_moving[-1]
    return None if i + 1 >= len(times) else float(times[i + 1] - t_release)


def sigkill_cell(strategy: str, out_dir: Path, seed: int = 0) -> CellResult:
    """The ``sigkill`` cell: rows lost against the flush bound (the robot profile's rate)."""
    m = sigkill_run(out_dir, strategy, seed=seed)
    return CellResult(
        fault="sigkill",
        strategy=strategy,
        expected=FAULTS["sigkill"].expect,
        outcome="killed" if m.complete_lines and m.meta_status == "running" else "corrupt log",
        reason="SIGKILL",
        peak_force_pct_bw=math.nan,
        rows_expected=m.rows_logged + m.rows_lost_est,
        rows_logged=m.rows_logged,
        rows_lost=m.rows_lost_est,
        injected_t_s=m.last_t_s + m.rows_lost_est * m.tick_s,
        hold_s=0.0,
        controlled_stop=None,
        stop_calls=0,
        joint_margin_min_rad=math.nan,
        flush_bound_rows=round(FLUSH_PERIOD_S / m.tick_s),
        log=str(out_dir / "log.csv"),
    )


# -- the matrix -------------------------------------------------------------------------------


@dataclass(frozen=True)
class MatrixConfig:
    faults: tuple[str, ...] = tuple(FAULTS)
    strategies: tuple[str, ...] = DEFAULT_STRATEGIES
    seed: int = 0
    workers: int = 2

    def __post_init__(self) -> None:
        unknown = [s for s in self.strategies if s not in STRATEGIES]
        if unknown or not self.strategies:
            raise UsageError(
                f"unknown strategy {unknown[0] if unknown else ''!r}: "
                f"choose from {', '.join(STRATEGIES)}"
            )
        if self.workers < 1:
            raise UsageError("--workers must be at least 1")
        parse_faults(",".join(self.faults))


def first_subject(robot: RobotProfile, seed: int) -> tuple[PersonParams, SubjectProfile]:
    """The campaign's first virtual subject (a woman), calibrated: its person and profile."""
    vs = population(CampaignConfig(subjects=2, trials=1, seed=seed))[0]
    return vs.person, calibrate(vs, robot, seed=seed + 1000)


def _cell_task(args: tuple) -> CellResult:
    robot, person, subject, strategy, fault, out_dir, seed = args
    if fault == "sigkill":
        return sigkill_cell(strategy, out_dir / f"sigkill_{strategy}", seed)
    return run_cell(
        robot, person, subject, strategy, fault, out_dir / f"{fault}_{strategy}.csv", seed
    )


def run_cells(
    robot: RobotProfile,
    person: PersonParams,
    subject: SubjectProfile,
    cells: Sequence[tuple[str, str]],
    logs_dir: Path,
    seed: int = 0,
    workers: int = 2,
    progress: Callable[[int, int], None] = lambda done, total: None,
) -> list[CellResult]:
    """The (fault, strategy) ``cells`` in parallel on ``workers`` local processes (the cells
    write their logs to ``logs_dir``), results in order."""
    logs_dir = Path(logs_dir)
    logs_dir.mkdir(parents=True, exist_ok=True)
    tasks = [(robot, person, subject, s, f, logs_dir, seed) for f, s in cells]
    with LocalPool(workers) as pool:
        return run_ordered(pool, _cell_task, tasks, progress)


def run_matrix(
    config: MatrixConfig,
    robot: RobotProfile,
    out_dir: Path | None = None,
    progress: Callable[[int, int], None] = lambda done, total: None,
) -> list[CellResult]:
    """Every fault × strategy cell, one forward trial of one subject each; the logs go to
    ``out_dir/logs`` (a temporary directory, deleted after, when ``out_dir`` is None)."""
    person, subject = first_subject(robot, config.seed)
    cells = [(f, s) for f in config.faults for s in config.strategies]
    with tempfile.TemporaryDirectory() as tmp:
        logs = Path(out_dir) / "logs" if out_dir is not None else Path(tmp)
        return run_cells(robot, person, subject, cells, logs, config.seed, config.workers, progress)
