"""The simulated experiment (docs/person.md#calibration-and-trials): calibrate each virtual subject,
then one session per strategy in random order, trials alternating forward and backward, every trial
through the same loop that drives the hardware.

Work is split into tasks that an executor (a local process pool, or a Dask cluster: see
:mod:`balancebot.experiment.executor`) runs in parallel: one calibration per subject, then one task
per trial (a fresh plant, so every trial starts from the same quiet stance and is
deterministic for its seed). A trial task logs into a temporary directory where it runs,
computes the trial's indices there and returns them with the log's bytes, which the caller
writes under ``runs/``: workers need no shared file system.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import tempfile
import time
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager, nullcontext
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

from balancebot.analysis.elbow import ElbowChange, by_strategy, log_elbow_changes
from balancebot.analysis.indices import SubjectInfo, TrialResult, trial_result
from balancebot.analysis.runlog import read_run_log
from balancebot.analysis.trials import SegmentParams, log_trials
from balancebot.balance.calibration import CalibrationRecorder
from balancebot.control.strategies import STRATEGIES
from balancebot.core.errors import UsageError
from balancebot.core.profiles import DzSection, RobotProfile, SubjectProfile
from balancebot.experiment.executor import Executor, InProcess, LocalPool, run_ordered
from balancebot.robot.model import N_JOINTS, URDF_PATH
from balancebot.runtime.loop import ControlTick
from balancebot.runtime.runner import LoopSummary, Observer, Roles
from balancebot.runtime.session import run_session
from balancebot.sim.person_params import PersonParams
from balancebot.sim.plant import Plant
from balancebot.sim.population import PopulationParams, VirtualSubject, draw_population

DIRECTIONS = {"fwd": +1, "bwd": -1}
#: Extra log columns the simulation records (truth the controller never sees).
SIM_COLUMNS = ("true_cop_x", "lean_rad", "person")
#: The simulated person sways only in the sagittal plane: the DZ's lateral half-width is this
#: fraction of the support polygon's (our choice; lateral balance is not modelled).
LATERAL_DZ_FRAC = 0.5
TRIAL_TIMEOUT_S = 40.0  # s of simulated time; a trial that has not ended by then is cut
SETTLE_S = SegmentParams().settle_s  # s recorded after an outcome: a fall again counts


@dataclass(frozen=True)
class CampaignConfig:
    subjects: int = 12
    trials: int = 6
    strategies: tuple[str, ...] = ("hwa", "fsa", "mba")
    seed: int = 0
    workers: int = 2
    directions: tuple[str, ...] = ("fwd", "bwd")  # trials alternate through these
    population: PopulationParams = field(default_factory=PopulationParams)

    def __post_init__(self) -> None:
        unknown = [s for s in self.strategies if s not in STRATEGIES]
        if unknown:
            raise UsageError(
                f"unknown strategy {unknown[0]!r}: choose from {', '.join(STRATEGIES)}"
            )
        if not self.directions or not set(self.directions) <= set(DIRECTIONS):
            raise UsageError(f"directions must be among {', '.join(DIRECTIONS)}")
        if self.subjects < 1 or self.trials < 1 or self.workers < 1:
            raise UsageError("--subjects, --trials and --workers must be at least 1")


@dataclass(frozen=True)
class TrialTask:
    subject_index: int
    strategy: str
    trial: int  # 1-based within the session
    direction: str  # fwd | bwd
    seed: int
    log_name: str  # the log's file name under runs/


@dataclass(frozen=True)
class TrialJob:
    """What a worker needs to run one trial: the task, the robot profile, the person and
    their calibrated subject profile; ``keep_log`` = return the log's bytes too."""

    task: TrialTask
    robot: RobotProfile
    person: PersonParams
    subject: SubjectProfile
    keep_log: bool = True


@dataclass(frozen=True)
class TrialOutput:
    """What a trial task returns: the trial found in its log (none if the person never left the
    DZ), the elbow's changes between the person's events in it, and, when kept, the log and
    meta files as ``(file name, bytes)``."""

    task: TrialTask
    results: tuple[TrialResult, ...]
    elbow: tuple[ElbowChange, ...] = ()
    files: tuple[tuple[str, bytes], ...] = ()


def population(config: CampaignConfig) -> list[VirtualSubject]:
    """``config.subjects`` virtual subjects, half women, seeded (the study's cohort at 12)."""
    n_women = (config.subjects + 1) // 2
    params = replace(config.population, n_women=n_women, n_men=config.subjects - n_women)
    return draw_population(config.seed, params)


def apply_settings(
    config: CampaignConfig, robot: RobotProfile, settings: Sequence[str]
) -> tuple[CampaignConfig, RobotProfile]:
    """Apply ``NAME=NUMBER`` settings: ``population.<field>`` (PopulationParams) or
    ``robot.<section>.<field>`` (the robot profile, validated). Raises UsageError."""
    for setting in settings:
        name, sep, text = setting.partition("=")
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not sep or not math.isfinite(value):
            raise UsageError(f"--set {setting!r}: expected NAME=NUMBER")
        root, _, path = name.strip().partition(".")
        if root == "population" and path in {f.name for f in fields(PopulationParams)}:
            current = getattr(config.population, path)
            if not isinstance(current, int | float):
                raise UsageError(f"--set {name}: not a single number")
            field_value: dict[str, Any] = {path: value}
            config = replace(config, population=replace(config.population, **field_value))
        elif root == "robot" and path.count(".") == 1:
            section, key = path.split(".")
            data = robot.model_dump()
            if not isinstance(data.get(section), dict) or key not in data[section]:
                raise UsageError(f"--set {name}: no such robot profile field")
            data[section][key] = value
            try:
                robot = RobotProfile.model_validate(data)
            except ValidationError as e:
                raise UsageError(f"--set {name}: {e.errors()[0]['msg']}") from None
        else:
            raise UsageError(
                f"--set {name}: expected population.<field> or robot.<section>.<field>"
            )
    return config, robot


def lateral_half_width(subject: SubjectProfile) -> float:
    """Half-width [m] of the DZ of a sagittal-only calibration (see LATERAL_DZ_FRAC)."""
    return LATERAL_DZ_FRAC * 0.5 * (subject.stance_width + subject.foot_width)


def calibrate(vs: VirtualSubject, robot: RobotProfile, seed: int) -> SubjectProfile:
    """The person's widest voluntary oscillations (grip released) → their DZ."""
    plant = Plant(robot, vs.profile, vs.person, seed=seed)
    try:
        plant.release_grip()
        plant.behaviour.start_calibration(plant.t)
        recorder = CalibrationRecorder(vs.profile)
        while plant.behaviour.state == "calibration":
            plant.robot.command(np.zeros(N_JOINTS))
            sample = plant.mocap.latest()
            if sample is not None:
                recorder.ingest(sample)
            plant.clock.wait()
        result = recorder.finish(lateral_half_width=lateral_half_width(vs.profile))
    finally:
        plant.close()
    polygon = [(round(float(x), 5), round(float(y), 5)) for x, y in result.dz_F]
    return vs.profile.model_copy(update={"dz": DzSection(polygon=polygon)})


class TrialDriver:
    """Starts one trial toward ``direction`` (+1 FWD, −1 BWD) and logs the person's truth."""

    def __init__(self, plant: Plant, direction: int):
        self.plant = plant
        self._ended_at: float | None = None
        self._n_events = 0
        plant.behaviour.start_trial(direction, plant.t)

    def done(self) -> bool:
        """The trial's outcome (re-entry or step) is SETTLE_S old: the log has what it needs."""
        if self._ended_at is None and self.plant.behaviour.outcome is not None:
            self._ended_at = self.plant.t
        return self._ended_at is not None and self.plant.t - self._ended_at >= SETTLE_S

    def extra(self) -> tuple[list[object], str]:
        """Truth columns (SIM_COLUMNS) for the log; new person events for the ``fault`` column."""
        person, events, event = self.plant.person, self.plant.events, ""
        if len(events) > self._n_events:
            event = ";".join(e.name for e in events[self._n_events :])
            self._n_events = len(events)
        return [person.cop_x_m, person.lean_rad, self.plant.behaviour.state], event


class RepeatingTrials(TrialDriver):
    """For ``run --sim``: trial after trial, alternating forward and backward, until the
    session's duration ends."""

    def __init__(self, plant: Plant):
        super().__init__(plant, +1)
        self._direction = +1

    def done(self) -> bool:
        b = self.plant.behaviour
        if b.outcome is not None and b.state == "rest":
            self._direction = -self._direction
            b.start_trial(self._direction, self.plant.t)
        return False


def sim_roles(plant: Plant) -> Roles:
    return Roles(plant.mocap, plant.wrench_source, plant.robot, plant.clock)


def run_trials(
    robot: RobotProfile,
    person: PersonParams,
    subject: SubjectProfile,
    strategy: str,
    driver: Callable[[Plant], TrialDriver],
    log_path: Path,
    meta: dict,
    seed: int,
    duration_s: float,
    observe: Callable[[Plant], Observer] | None = None,
) -> LoopSummary:
    """One session of the simulated person through the control loop, logged to ``log_path``;
    ``observe(plant)`` gives the loop's per-tick observer (a live view)."""
    plant = Plant(robot, subject, person, seed=seed)
    try:
        tick = ControlTick(robot, subject, strategy, URDF_PATH)
        trials = driver(plant)
        return run_session(
            tick,
            sim_roles(plant),
            log_path,
            meta,
            duration_s,
            done=trials.done,
            extra=trials.extra,
            extra_columns=SIM_COLUMNS,
            observe=observe(plant) if observe is not None else None,
        )
    finally:
        plant.close()


def subject_meta(subject: SubjectProfile, strategy: str, seed: int, **more: object) -> dict:
    return {
        "subject": subject.id,
        "sex": subject.sex,
        "mass_kg": subject.mass,
        "height_m": subject.height,
        "strategy": strategy,
        "seed": seed,
        "subject_profile": subject.model_dump(),
        **more,
    }


def run_trial_job(job: TrialJob, observe: Callable[[Plant], Observer] | None = None) -> TrialOutput:
    """One trial of ``job`` logged in a temporary directory; its indices (and files)."""
    task, robot, subject = job.task, job.robot, job.subject
    meta = subject_meta(
        subject, task.strategy, task.seed, trial=task.trial, direction=task.direction,
        robot_profile=robot.model_dump(),
    )  # fmt: skip
    with tempfile.TemporaryDirectory(prefix="balancebot-trial-") as tmp:
        log_path = Path(tmp) / task.log_name
        run_trials(
            robot, job.person, subject, task.strategy,
            lambda plant: TrialDriver(plant, DIRECTIONS[task.direction]),
            log_path, meta, task.seed, TRIAL_TIMEOUT_S, observe,
        )  # fmt: skip
        log = read_run_log(log_path)
        info = SubjectInfo(subject.id, subject.sex, subject.mass, subject.height)
        results = tuple(
            trial_result(log, trial, info, task.strategy, k)
            for k, trial in enumerate(log_trials(log, meta), start=1)
        )
        elbow = tuple(log_elbow_changes(log, meta))
        files = tuple((p.name, p.read_bytes()) for p in sorted(Path(tmp).iterdir()))
    return TrialOutput(task, results, elbow, files if job.keep_log else ())


def _calibrate_task(args: tuple[VirtualSubject, RobotProfile, int]) -> SubjectProfile:
    return calibrate(*args)


def calibration_seed(seed: int, subject_index: int) -> int:
    return seed + 1000 + subject_index


def calibrate_subjects(
    people: Sequence[tuple[int, VirtualSubject]],
    robot: RobotProfile,
    seed: int,
    executor: Executor,
    progress: Callable[[str, int, int], None],
) -> list[SubjectProfile]:
    """Calibrate each ``(subject index, virtual subject)`` on ``executor``, in order."""
    items = [(vs, robot, calibration_seed(seed, i)) for i, vs in people]
    return run_ordered(executor, _calibrate_task, items, lambda k, n: progress("calibration", k, n))


def number_results(outputs: Sequence[TrialOutput]) -> list[TrialResult]:
    """Every trial of ``outputs`` (in plan order), numbered 1, 2, … per subject and strategy
    (as :func:`balancebot.analysis.report.analyse_logs` numbers the same logs)."""
    counts: dict[tuple[str, str], int] = {}
    numbered = []
    for output in outputs:
        for result in output.results:
            key = (result.subject, result.strategy)
            counts[key] = counts.get(key, 0) + 1
            numbered.append(dataclasses.replace(result, trial=counts[key]))
    return numbered


def run_trial_jobs(
    jobs: Sequence[TrialJob],
    executor: Executor,
    runs_dir: Path | None,
    progress: Callable[[str, int, int], None],
    observe: Callable[[Plant], Observer] | None = None,
) -> list[TrialOutput]:
    """Run ``jobs`` on ``executor``; each returned log is written to ``runs_dir`` as it
    arrives (and dropped from the output kept in memory). Outputs in the order of ``jobs``."""

    def receive(output: TrialOutput) -> TrialOutput:
        for name, data in output.files:
            assert runs_dir is not None, "a job keeps its log only for a runs_dir"
            (runs_dir / name).write_bytes(data)
        return dataclasses.replace(output, files=())

    fn = functools.partial(run_trial_job, observe=observe) if observe else run_trial_job
    return run_ordered(executor, fn, jobs, lambda k, n: progress("trials", k, n), receive=receive)


def plan_trials(config: CampaignConfig) -> list[TrialTask]:
    """Sessions in a random order per subject; trials alternate, starting direction random."""
    rng = np.random.default_rng(config.seed + 1)
    tasks: list[TrialTask] = []
    for i in range(config.subjects):
        order = [config.strategies[k] for k in rng.permutation(len(config.strategies))]
        first = int(rng.integers(2))
        for strategy in order:
            for trial in range(1, config.trials + 1):
                dirs = config.directions
                direction = dirs[(first + trial - 1) % len(dirs)]
                seed = int(rng.integers(2**31))
                name = f"S{i + 1:02d}_{strategy}_{trial}_{direction}.csv"
                tasks.append(TrialTask(i, strategy, trial, direction, seed, name))
    return tasks


@dataclass
class CampaignOutput:
    """The calibrated subjects, the trial logs, their trials' indices and, per strategy, the
    elbow's changes (as :func:`balancebot.analysis.report.analyse_logs` finds them)."""

    subjects: list[SubjectProfile] = field(default_factory=list)
    logs: list[Path] = field(default_factory=list)
    results: list[TrialResult] = field(default_factory=list)
    wall_s: float = 0.0
    elbow: dict[str, list[ElbowChange]] = field(default_factory=dict)


def run_campaign(
    config: CampaignConfig,
    robot: RobotProfile,
    out_dir: Path,
    progress: Callable[[str, int, int], None] = lambda stage, done, total: None,
    observe: Callable[[Plant], Observer] | None = None,
    executor: Executor | None = None,
) -> CampaignOutput:
    """Calibrate every subject, run every trial; ``progress(stage, done, total)`` is called as
    tasks finish. Returns the calibrated subjects, the trial logs (under ``out_dir/runs``) in
    plan order and their trials' indices.

    The tasks run on ``executor``, by default ``config.workers`` local processes; with
    ``observe`` (a live view, which lives in this process) they run here one after another."""
    t0 = time.monotonic()
    cohort = population(config)
    runs_dir = out_dir / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    tasks = plan_trials(config)
    owned: AbstractContextManager[object]
    if executor is None:
        executor = InProcess() if observe is not None else LocalPool(config.workers)
        owned = executor
    else:
        owned = nullcontext()
    with owned:
        subjects = calibrate_subjects(
            list(enumerate(cohort)), robot, config.seed, executor, progress
        )
        jobs = [
            TrialJob(t, robot, cohort[t.subject_index].person, subjects[t.subject_index])
            for t in tasks
        ]
        outputs = run_trial_jobs(jobs, executor, runs_dir, progress, observe)
    logs = [runs_dir / t.log_name for t in tasks]
    elbow = by_strategy((output.task.strategy, output.elbow) for output in outputs)
    return CampaignOutput(subjects, logs, number_results(outputs), time.monotonic() - t0, elbow)


def campaign_config_dict(config: CampaignConfig, robot: RobotProfile) -> dict:
    return {**asdict(config), "robot": robot.name, "trial_timeout_s": TRIAL_TIMEOUT_S,
            "lateral_dz_frac": LATERAL_DZ_FRAC}  # fmt: skip
