"""``balancebot tune``: a strategy's gains by multi-objective search (Optuna, NSGA-II).

One evaluation = one campaign of the chosen people (the same people and trial seeds at every
evaluation: common random numbers) with the suggested values laid over the robot profile.
Objectives, all minimised: the mean Δt_out [s] of the successful trials, the mean D_max [cm],
and the mean peak force [% BW] (per trial the larger of F_max,X and F_max,Z). Constraints,
feasible at ≤ 0: ``MIN_SUCCESS − success rate`` and ``the largest peak force − the force
cap`` (``safety.force_cap_body_weight`` in % BW), set with ``Trial.set_constraint``, which
NSGA-II's constrained domination and ``Study.best_trials`` read (Optuna ≥ 5). An evaluation
without a successful trial counts Δt_out as the trial timeout (it is infeasible anyway).

The study lives in an Optuna RDB storage, by default ``sqlite:///OUT/study.db``: every
finished evaluation is committed there as it ends, so a killed run keeps them, and a rerun
with the same storage and set-up (strategy, parameters, people, trials, seed: the study's
name) continues the study; ``--budget N`` adds N evaluations. The evaluation a killed run
was computing stops sending heartbeats and is marked failed by the next run after
``GRACE_S``. The chosen gains are the Pareto front's knee (the feasible front member with the
smallest sum of objectives, each scaled to 0–1 over the front), written as a robot-profile
overlay (only what differs from the default profile) that ``run --robot`` loads.
"""

from __future__ import annotations

import csv
import hashlib
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import tomli_w
from matplotlib.figure import Figure
from rich.table import Table

from balancebot.analysis.indices import TrialResult
from balancebot.analysis.plots import save_figure
from balancebot.analysis.report import markdown_table
from balancebot.core.errors import UsageError
from balancebot.core.profiles import RobotProfile, load_robot
from balancebot.experiment.campaign import (
    TRIAL_TIMEOUT_S,
    CampaignConfig,
    number_results,
    plan_trials,
    run_trial_jobs,
)
from balancebot.experiment.cohort import People, Progress, trial_jobs
from balancebot.experiment.executor import CLUSTER_EXTRA, Executor
from balancebot.sim.params import (
    ParamPath,
    parse_path,
    parse_values,
    split_assignment,
    with_robot_values,
)

OBJECTIVES = ("dt_out_s", "dmax_cm", "peak_force_pct")
OBJECTIVE_LABELS = ("Δt_out [s]", "D_max [cm]", "peak force [% BW]")
CONSTRAINTS = ("success", "force_cap")  # Optuna constraint names, see Evaluation.constraints
MIN_SUCCESS = 0.9
POPULATION = 16  # NSGA-II generation size (fixed: a resumed study keeps its generations)
HEARTBEAT_S, GRACE_S = 30, 120  # s: an evaluation silent for GRACE_S is failed
SQLITE_BUSY_S = 60.0  # s a SQLite connection waits for a lock


@dataclass(frozen=True)
class TuneParam:
    """A searched robot-profile field and its range (log-uniform with ``log``)."""

    path: ParamPath
    low: float
    high: float
    log: bool = False


def parse_params(specs: Sequence[str], robot: RobotProfile) -> tuple[TuneParam, ...]:
    """``--param PATH=LOW:HIGH[:log]`` as checked ranges: both ends valid in the profile."""
    if not specs:
        raise UsageError("give at least one --param PATH=LOW:HIGH")
    params = []
    for spec in specs:
        text, range_spec = split_assignment(spec, "--param")
        path = parse_path(text, robot, None)
        low_spec, _, scale = range_spec.partition(":")
        high_spec, _, scale = scale.partition(":")
        values = parse_values(text, f"{low_spec},{high_spec}")
        if values.relative or len(values.numbers) != 2 or scale not in ("", "log"):
            raise UsageError(f"--param {spec!r}: write PATH=LOW:HIGH or PATH=LOW:HIGH:log")
        low, high = values.numbers
        if not low < high or (scale == "log" and low <= 0):
            raise UsageError(f"--param {spec!r}: needs LOW < HIGH (and LOW > 0 for log)")
        for end in (low, high):
            with_robot_values(robot, [(path, end)])
        params.append(TuneParam(path, low, high, scale == "log"))
    if len({p.path.text for p in params}) < len(params):
        raise UsageError("--param names a field twice")
    return tuple(params)


@dataclass(frozen=True)
class Evaluation:
    objectives: tuple[float, float, float]
    success_rate: float
    peak_force_max_pct: float
    force_cap_pct: float

    @property
    def constraints(self) -> tuple[float, float]:
        return (MIN_SUCCESS - self.success_rate, self.peak_force_max_pct - self.force_cap_pct)


def _mean(values: Sequence[float | None], empty: float) -> float:
    defined = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.mean(defined)) if defined else empty


def evaluate(results: Sequence[TrialResult], robot: RobotProfile) -> Evaluation:
    """Objectives and constraints of one campaign's trials (see the module docstring)."""
    if not results:
        raise UsageError("the campaign found no trial to evaluate")
    peaks = [max(r.fmax_x_pct or 0.0, r.fmax_z_pct or 0.0) for r in results]
    objectives = (
        _mean([r.dt_out_s for r in results if r.success], TRIAL_TIMEOUT_S),
        _mean([r.dmax_cm for r in results], math.nan),
        float(np.mean(peaks)),
    )
    success = sum(r.success for r in results) / len(results)
    return Evaluation(objectives, success, max(peaks), 100.0 * robot.safety.force_cap_body_weight)


def study_name(strategy: str, params: Sequence[TuneParam], config: CampaignConfig, who: str) -> str:
    """One name per set-up: a rerun with the same set-up continues the same study."""
    ranges = ",".join(
        f"{p.path.text}={p.low:g}:{p.high:g}{':log' if p.log else ''}" for p in params
    )
    setup = f"{strategy}|{ranges}|{who}|trials={config.trials}|seed={config.seed}"
    return f"{strategy}-{hashlib.sha1(setup.encode()).hexdigest()[:10]}"


def _engine_kwargs(storage_url: str) -> dict:
    """SQLite: wait up to SQLITE_BUSY_S for a lock another reader or writer holds (a look at
    the study while it runs) instead of failing the evaluation."""
    if storage_url.startswith("sqlite"):
        return {"connect_args": {"timeout": SQLITE_BUSY_S}}
    return {}


def open_study(storage_url: str, name: str, seed: int) -> Any:
    """The study ``name`` in ``storage_url`` (created on first use), its sampler seeded with
    ``seed`` + the evaluations it holds (a resumed study does not repeat its first draws)."""
    try:
        import optuna
    except ImportError:
        raise UsageError(CLUSTER_EXTRA) from None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        with warnings.catch_warnings():  # heartbeats are "experimental" in Optuna 5
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            storage = optuna.storages.RDBStorage(
                storage_url,
                engine_kwargs=_engine_kwargs(storage_url),
                heartbeat_interval=HEARTBEAT_S,
                grace_period=GRACE_S,
            )
    except Exception as err:  # SQLAlchemy's errors for a bad URL or an unreachable server
        raise UsageError(f"--storage {storage_url}: {type(err).__name__}: {err}") from None
    directions: list[Literal["minimize"]] = ["minimize"] * len(OBJECTIVES)
    study = optuna.create_study(
        storage=storage, study_name=name, directions=directions, load_if_exists=True
    )
    sampler = optuna.samplers.NSGAIISampler(
        population_size=POPULATION, seed=seed + len(study.trials)
    )
    return optuna.load_study(study_name=name, storage=storage, sampler=sampler)


class Objective:
    """Optuna's objective: one campaign per suggestion, its trials on ``executor``; the
    progress of the trials and of the ``budget`` evaluations of this run."""

    def __init__(
        self,
        params: Sequence[TuneParam],
        config: CampaignConfig,
        robot: RobotProfile,
        people: People,
        profiles: Sequence[Any],
        executor: Executor,
        progress: Progress,
        budget: int,
    ):
        self.params, self.robot, self.people, self.profiles = params, robot, people, profiles
        self.executor, self.progress, self.budget = executor, progress, budget
        self.tasks = plan_trials(config)
        self.evaluated = 0

    def _trials_done(self, stage: str, done: int, total: int) -> None:
        self.progress(stage, self.evaluated * total + done, self.budget * total)

    def robot_for(self, values: dict[str, float]) -> RobotProfile:
        return with_robot_values(self.robot, [(p.path, values[p.path.text]) for p in self.params])

    def __call__(self, trial: Any) -> tuple[float, float, float]:
        values = {
            p.path.text: trial.suggest_float(p.path.text, p.low, p.high, log=p.log)
            for p in self.params
        }
        robot = self.robot_for(values)
        jobs = trial_jobs(self.tasks, robot, self.people.persons, self.profiles)
        outputs = run_trial_jobs(jobs, self.executor, None, self._trials_done)
        evaluation = evaluate(number_results(outputs), robot)
        for name, value in zip(CONSTRAINTS, evaluation.constraints, strict=True):
            trial.set_constraint(name, value)
        trial.set_user_attr("success_rate", evaluation.success_rate)
        trial.set_user_attr("peak_force_max_pct", evaluation.peak_force_max_pct)
        self.evaluated += 1
        self.progress("evaluations", self.evaluated, self.budget)
        return evaluation.objectives


# -- outputs ----------------------------------------------------------------------------------


def feasible(trial: Any) -> bool:
    return bool(trial.constraints) and all(c <= 0.0 for c in trial.constraints.values())


def knee(front: Sequence[Any]) -> Any:
    """The front member with the smallest sum of objectives, each scaled to 0–1 over the
    front (a constant objective counts 0)."""
    values = np.array([t.values for t in front], dtype=float)
    span = values.max(axis=0) - values.min(axis=0)
    scaled = (values - values.min(axis=0)) / np.where(span > 0, span, 1.0)
    return front[int(np.argmin(scaled.sum(axis=1)))]


def profile_difference(robot: RobotProfile, base: RobotProfile) -> dict:
    """The tables and fields of ``robot`` that differ from ``base`` (lists as lists)."""

    def diff(a: dict, b: dict) -> dict:
        out: dict[str, Any] = {}
        for key, value in a.items():
            if isinstance(value, dict):
                sub = diff(value, b[key])
                if sub:
                    out[key] = sub
            elif value != b[key]:
                out[key] = list(value) if isinstance(value, tuple) else value
        return out

    return diff(robot.model_dump(), base.model_dump())


def write_overlay(path: Path, robot: RobotProfile, header: str) -> Path:
    """``robot`` as an overlay on the default profile (what ``load_robot`` lays over it)."""
    comment = "".join(f"# {line}\n" for line in header.splitlines())
    text = tomli_w.dumps(profile_difference(robot, load_robot()))
    path.write_text(comment + text, encoding="utf-8")
    return path


def _row(trial: Any, params: Sequence[TuneParam], on_front: bool) -> list[str]:
    values = trial.values or [math.nan] * len(OBJECTIVES)
    return [
        str(trial.number),
        trial.state.name.lower(),
        *(f"{trial.params.get(p.path.text, math.nan):.6g}" for p in params),
        *(f"{v:.6g}" for v in values),
        f"{trial.user_attrs.get('success_rate', math.nan):.6g}",
        f"{trial.user_attrs.get('peak_force_max_pct', math.nan):.6g}",
        "1" if feasible(trial) else "0",
        "1" if on_front else "0",
    ]


def header(params: Sequence[TuneParam]) -> list[str]:
    return [
        "evaluation", "state", *(p.path.text for p in params), *OBJECTIVES,
        "success_rate", "peak_force_max_pct", "feasible", "pareto",
    ]  # fmt: skip


def write_evaluations(path: Path, study: Any, params: Sequence[TuneParam]) -> Path:
    """``evaluations.csv``: every evaluation of the study, the front marked."""
    front = {t.number for t in study.best_trials}
    with open(path, "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(header(params))
        for trial in study.trials:
            writer.writerow(_row(trial, params, trial.number in front))
    return path


def front_rows(study: Any, params: Sequence[TuneParam]) -> list[list[str]]:
    rows = []
    for t in sorted(study.best_trials, key=lambda t: t.values[0]):
        rows.append(
            [str(t.number), *(f"{t.params[p.path.text]:.4g}" for p in params)]
            + [f"{v:.2f}" for v in t.values]
            + [f"{100 * t.user_attrs['success_rate']:.0f} %"]
        )
    return rows


def front_header(params: Sequence[TuneParam]) -> list[str]:
    return ["Evaluation", *(p.path.text for p in params), *OBJECTIVE_LABELS, "Success"]


def render_front(study: Any, params: Sequence[TuneParam]) -> Table:
    table = Table(title="Pareto front (feasible evaluations)")
    for name in front_header(params):
        table.add_column(name)
    for row in front_rows(study, params):
        table.add_row(*row)
    return table


def plot_front(path: Path, study: Any) -> Path:
    """Δt_out and D_max against the peak force: every finished evaluation (grey: infeasible),
    the feasible front in colour (colour = the other objective)."""
    done = [t for t in study.trials if t.values is not None]
    front = {t.number for t in study.best_trials}
    fig = Figure(figsize=(9.0, 3.8), layout="constrained")
    for ax, k in zip(fig.subplots(1, 2), (0, 1), strict=True):
        other = 1 - k
        for t in done:
            if t.number not in front:
                style = {"color": "0.6" if not feasible(t) else "tab:blue", "alpha": 0.6}
                ax.scatter(t.values[2], t.values[k], s=14, marker="x", **style)
        members = [t for t in done if t.number in front]
        if members:
            dots = ax.scatter(
                [t.values[2] for t in members], [t.values[k] for t in members],
                c=[t.values[other] for t in members], s=40, cmap="viridis", edgecolor="k",
            )  # fmt: skip
            fig.colorbar(dots, ax=ax, label=OBJECTIVE_LABELS[other])
        ax.set_xlabel(OBJECTIVE_LABELS[2])
        ax.set_ylabel(OBJECTIVE_LABELS[k])
        ax.grid(alpha=0.3)
    fig.suptitle("Evaluations (x: dominated, grey: infeasible) and the Pareto front (dots)")
    return save_figure(fig, path)


def write_outputs(out_dir: Path, study: Any, params: Sequence[TuneParam], chosen_robot) -> None:
    """``evaluations.csv``, ``pareto.md``, ``pareto.png`` and, with a feasible front,
    ``robot_overlay.toml`` (the knee's gains)."""
    write_evaluations(out_dir / "evaluations.csv", study, params)
    lines = ["# Pareto front", "", *markdown_table(front_header(params), front_rows(study, params))]
    lines += ["", f"Feasible: success ≥ {100 * MIN_SUCCESS:.0f} % and every peak force ≤ the cap."]
    (out_dir / "pareto.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    plot_front(out_dir / "pareto.png", study)
    if study.best_trials:
        best = knee(study.best_trials)
        values = ", ".join(f"{p.path.text} = {best.params[p.path.text]:.6g}" for p in params)
        note = (
            f"balancebot tune: evaluation {best.number} of study {study.study_name}, the knee "
            f"of its Pareto front\n{values}\nobjectives (Δt_out s, D_max cm, peak force % BW): "
            + ", ".join(f"{v:.3f}" for v in best.values)
        )
        write_overlay(out_dir / "robot_overlay.toml", chosen_robot(best.params), note)
