"""The fault × strategy matrix (docs/architecture.md#stop-behaviours): catalogue, cell, matrix.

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

import numpy as np

from balancebot.analysis.runlog import read_run_log
from balancebot.control.strategies import STRATEGIES
from balancebot.core.errors import UsageError
from balancebot.core.feet import Pose2
from balancebot.core.interfaces import Clock, MocapSource, Robot, WrenchSource
from balancebot.core.outcomes import Mode, StopReason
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
from balancebot.experiment.fault_catalogue import (
    DEFAULT_STRATEGIES,
    FAULTS,
    MOCAP_HEADING_ERROR_RAD,
    MOCAP_JITTER_S,
    MOCAP_LATENCY_S,
    MOCAP_ROTATED_P,
    NEAR_LIMIT_JOINT,
    NEAR_LIMIT_MARGIN_RAD,
    ODOMETRY_DRIFT_RAD_S,
    PULL_N,
    CellOutcome,
    FaultSpec,
    parse_faults,
)
from balancebot.experiment.sigkill import sigkill_run
from balancebot.robot.model import ARM, N_JOINTS, ROBOT_JOINTS, URDF_PATH
from balancebot.runtime.loop import ControlTick
from balancebot.runtime.runner import LoopSummary, Roles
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
    reexit_path,
    start_near_limit,
)
from balancebot.sim.person_params import PersonParams
from balancebot.sim.plant import Plant

AFTER_STOP_S = 2.0  # s the person is simulated on after an early stop, the robot at rest
FLUSH_PERIOD_S = 0.1  # s of loop time: the run log's flush bound (recording.RunLog)
TRUTH_FORCE_COLUMN = "true_force_N"
#: The handle's force on the person along the way they face [N] (the plant's truth): in a
#: forward fall a positive value pulls them further forward, outward.
TRUTH_FORCE_X_COLUMN = "true_force_x_N"


# -- one cell ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class CellResult:
    """One fault × strategy cell of the matrix."""

    fault: str
    strategy: str
    expected: CellOutcome  # the outcome the safety policy asks for
    outcome: CellOutcome
    reason: str  # how the loop ended, in words
    ended: str  # why, in one word: the stop reason or the fault that stopped the loop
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
    outward_N: float = 0.0  # largest force rendered outward of the DZ, hand held [N]
    rest_after_release_s: float | None = None  # release → robot at rest (person faults)


class _FaultTrials(TrialDriver):
    """A trial driver whose log rows also carry the true hand force and the inject events.

    For the ``person`` faults the hand lets go of the handle, and the cell is done 2 s after:
    in the scripted pull no trial starts (the person stands quietly; while the injection is
    active the handle carries the pull alone, the hand's coupling replaced by a PULL_N upward
    force on the grip, then it is let go); in ``let_go`` a forward trial starts and the hand
    lets go when the injection begins, while the strategy assists (the person then falls)."""

    def __init__(self, plant: Plant, injection: Injection | None, spec: FaultSpec):
        self._pulling = spec.role == "person" and spec.kind == "pull"
        self._letting_go = spec.role == "person" and spec.kind == "let_go"
        if self._pulling:
            self.plant, self._ended_at, self._n_events = plant, None, 0
        else:
            super().__init__(plant, +1)
        self._injection = injection
        self.released_t: float | None = None  # plant time the hand let go

    def done(self) -> bool:
        if self._pulling or self._letting_go:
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
            elif self._letting_go and active and self.plant.grip_held:
                self.plant.release_grip()
                self.released_t = self.plant.t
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
    mocap: MocapSource = plant.mocap
    wrench: WrenchSource = plant.wrench_source
    clock: Clock = plant.clock
    inner_robot: Robot = plant.robot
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


def _stopped_early(summary: LoopSummary) -> bool:
    return summary.stop not in (StopReason.DONE, StopReason.DURATION)


def _outcome(plant: Plant, summary: LoopSummary, hold_ticks: int) -> CellOutcome:
    if any(e.name == "step" for e in plant.events):
        return CellOutcome.FELL
    if _stopped_early(summary):
        return CellOutcome.STOPPED
    if plant.behaviour.outcome == "recovered":
        return CellOutcome.HELD if hold_ticks else CellOutcome.RECOVERED
    return CellOutcome.UNRESOLVED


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
        stopped_early = _stopped_early(summary)
        if stopped_early:
            _settle_after_stop(plant, AFTER_STOP_S)
        log = read_run_log(log_path)
        dt = robot.control.dt
        rows_expected = round(summary.duration_s / dt) + 1
        holds = int(np.count_nonzero(log["mode"] == Mode.HOLD))
        injected = [i for i, f in enumerate(log["fault"]) if EVENT_PREFIX + fault in f]
        limits = ROBOT_JOINTS.q_max[ARM]
        arm_q = np.column_stack([log[f"q{i}"] for i in range(1, 7)])
        # a person fault's hand lets go at the injection: from then on no force reaches a person
        held = slice(injected[0]) if spec.role == "person" and injected else slice(None)
        assist = log["f_assist"][held][np.isfinite(log["f_assist"][held])]
        rest_s = _rest_after(recorder, trials.released_t, robot.safety.rest_speed)
        outcome = _outcome(plant, summary, holds)
        if spec.expect is CellOutcome.AT_REST:  # a hold's crossfade, then a stop's deceleration
            rest_bound_s = robot.strategy.stiffness_ramp_s + robot.safety.stop_time_s
            at_rest = rest_s is not None and rest_s <= rest_bound_s
            outcome = CellOutcome.AT_REST if at_rest else CellOutcome.MOVING
        return CellResult(
            fault=fault,
            strategy=strategy,
            expected=spec.expect,
            outcome=outcome,
            reason=summary.reason,
            ended=str(summary.stopped_by or summary.stop or ""),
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
    intact = m.complete_lines and m.meta_status == "running"
    return CellResult(
        fault="sigkill",
        strategy=strategy,
        expected=FAULTS["sigkill"].expect,
        outcome=CellOutcome.KILLED if intact else CellOutcome.CORRUPT_LOG,
        reason="SIGKILL",
        ended="SIGKILL",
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
