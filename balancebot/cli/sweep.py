"""``balancebot sweep`` and ``balancebot tune``: gains chosen by simulation, on the local pool or
a Dask cluster (see :mod:`balancebot.experiment.sweep` and :mod:`balancebot.experiment.tune`)."""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import click
from rich.console import Console

from balancebot.cli import options as opts
from balancebot.core.profiles import load_robot, load_subject
from balancebot.experiment.campaign import CampaignConfig, campaign_config_dict
from balancebot.experiment.cohort import People, drawn_people, subject_people
from balancebot.experiment.executor import make_executor
from balancebot.experiment.progress import stage_bars

people_options = (
    click.option("--subjects", default=4, show_default=True, help="Virtual subjects."),
    click.option(
        "--subject",
        "subject_path",
        type=click.Path(path_type=Path, dir_okay=False),
        default=None,
        help="One person's calibrated profile (their body and DZ) instead of virtual subjects.",
    ),
    click.option("--trials", default=2, show_default=True, help="Trials per strategy session."),
    opts.seed_option,
    opts.workers_option,
    opts.cluster_option,
)


@dataclass(frozen=True)
class CampaignArgs:
    """The people, trials, seed and where the trials run, as ``sweep`` and ``tune`` take them."""

    subjects: int
    subject_path: Path | None
    trials: int
    seed: int
    workers: int
    cluster: str | None

    def people(self, strategies: tuple[str, ...]) -> tuple[CampaignConfig, People]:
        """The campaign each point or evaluation runs, and its people."""
        if self.subject_path is not None:
            config = CampaignConfig(1, self.trials, strategies, self.seed, self.workers)
            return config, subject_people(load_subject(self.subject_path))
        config = CampaignConfig(self.subjects, self.trials, strategies, self.seed, self.workers)
        return config, drawn_people(config)


def campaign_options(command: Callable[..., None]) -> Callable[..., None]:
    """The options of :class:`CampaignArgs`, handed to ``command`` as ``campaign``."""

    @functools.wraps(command)
    def with_campaign(
        *args: Any, subjects: int, subject_path: Path | None, trials: int, seed: int,
        workers: int, cluster: str | None, **kwargs: Any,
    ) -> None:  # fmt: skip
        campaign = CampaignArgs(subjects, subject_path, trials, seed, workers, cluster)
        command(*args, campaign=campaign, **kwargs)

    for option in reversed(people_options):
        with_campaign = option(with_campaign)
    return with_campaign


@click.command()
@opts.robot_option
@click.option(
    "--set",
    "sets",
    multiple=True,
    metavar="PATH=VALUES",
    help="A swept parameter: a robot-profile field (strategy.k_p1, admittance.damping.0-2) or "
    "person.<field>; values 300,600,1200 or FIRST:LAST:COUNT, absolute or in per cent "
    "(70%,130%). Repeat for a grid.",
)
@click.option("--strategies", default="mba", show_default=True, help="Comma-separated.")
@campaign_options
@opts.out_option("sweep")
def sweep(
    robot_path: Path,
    sets: tuple[str, ...],
    strategies: str,
    campaign: CampaignArgs,
    out_dir: Path | None,
) -> None:
    """A grid over robot and person parameters: one campaign per point, the same people and
    noise at every point."""
    from balancebot.experiment.sweep import parse_axes, render_table, run_sweep, write_sweep

    robot = load_robot(robot_path)
    config, people = campaign.people(opts.parse_strategies(strategies))
    axes = parse_axes(sets, robot, people)
    points = 1
    for axis in axes:
        points *= len(axis.values.numbers)
    out_dir = out_dir or opts.default_out("sweep")
    console = Console()
    with make_executor(campaign.workers, campaign.cluster) as executor:
        console.print(
            f"balancebot sweep: {points} points × {config.subjects} subjects × "
            f"{len(config.strategies)} strategies × {config.trials} trials on {executor.name} → "
            f"{out_dir}"
        )
        with stage_bars(console) as progress:
            rows = run_sweep(axes, config, robot, people, executor, progress)
    subject_file = str(campaign.subject_path or "")
    meta = {**campaign_config_dict(config, robot), "subject_file": subject_file}
    write_sweep(out_dir, axes, rows, meta)
    console.print(render_table(axes, rows))
    console.print(f"results in {out_dir}")


@click.command()
@opts.robot_option
@click.option(
    "--strategy",
    type=click.Choice(["fsa", "mba", "hwa"]),
    default="mba",
    show_default=True,
    help="Strategy whose gains are searched.",
)
@click.option(
    "--param",
    "param_specs",
    multiple=True,
    metavar="PATH=LOW:HIGH[:log]",
    help="A searched robot-profile field and its range, e.g. strategy.k_p1=200:3000. Repeat.",
)
@click.option(
    "--budget",
    default=20,
    show_default=True,
    type=click.IntRange(min=1),
    help="Evaluations to add to the study (a rerun continues it).",
)
@campaign_options
@click.option(
    "--storage",
    metavar="URL",
    default=None,
    help="Optuna storage URL to share the study (postgresql://…) [default: sqlite:///OUT/study.db].",
)
@opts.out_option("tune")
def tune(
    robot_path: Path,
    strategy: str,
    param_specs: tuple[str, ...],
    budget: int,
    campaign: CampaignArgs,
    storage: str | None,
    out_dir: Path | None,
) -> None:
    """Search a strategy's gains: shorter Δt_out and smaller D_max against lower peak force,
    success ≥ 90 % and the force cap as constraints; writes the Pareto front and the chosen
    gains as a robot-profile overlay (run --robot accepts it)."""
    from balancebot.experiment.cohort import calibrated_profiles
    from balancebot.experiment.tune import (
        Objective,
        open_study,
        parse_params,
        render_front,
        study_name,
        write_outputs,
    )

    robot = load_robot(robot_path)
    params = parse_params(param_specs, robot)
    config, people = campaign.people((strategy,))
    out_dir = out_dir or opts.default_out("tune")
    out_dir.mkdir(parents=True, exist_ok=True)
    storage = storage or f"sqlite:///{(out_dir / 'study.db').resolve()}"
    who = people.profiles[0].id if campaign.subject_path else f"{config.subjects} virtual"
    study = open_study(storage, study_name(strategy, params, config, who), campaign.seed)
    console = Console()
    with make_executor(campaign.workers, campaign.cluster) as executor:
        console.print(
            f"balancebot tune: {strategy.upper()}, study {study.study_name} "
            f"({len(study.trials)} evaluations so far) + {budget}; each {config.subjects} "
            f"subjects × {config.trials} trials on {executor.name} → {out_dir}"
        )
        with stage_bars(console) as progress:
            profiles = calibrated_profiles(
                people, [people.persons], robot, campaign.seed, executor, progress
            )[0]
            objective = Objective(
                params, config, robot, people, profiles, executor, progress, budget
            )
            study.optimize(objective, n_trials=budget)
    write_outputs(out_dir, study, params, objective.robot_for)
    console.print(render_front(study, params))
    overlay = out_dir / "robot_overlay.toml"
    if overlay.exists():
        console.print(f"chosen gains: {overlay} (balancebot run --robot {overlay} ...)")
    else:
        console.print("no evaluation met the constraints yet: no overlay written")
    console.print(f"{len(study.trials)} evaluations in {storage}; results in {out_dir}")
