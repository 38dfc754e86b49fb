"""``balancebot sim``: the whole study in simulation."""

from __future__ import annotations

from contextlib import nullcontext
from pathlib import Path

import click

from balancebot.cli.live import live_view, plant_view
from balancebot.cli.options import (
    cluster_option,
    default_out,
    out_option,
    parse_strategies,
    robot_option,
    seed_option,
    workers_option,
)
from balancebot.core.profiles import load_robot


@click.command()
@robot_option
@click.option("--subjects", default=12, show_default=True, help="Virtual subjects.")
@click.option("--trials", default=6, show_default=True, help="Trials per strategy session.")
@click.option("--strategies", default="hwa,fsa,mba", show_default=True, help="Comma-separated.")
@click.option("--directions", default="fwd,bwd", show_default=True, help="Trials alternate these.")
@click.option(
    "--set",
    "settings",
    multiple=True,
    metavar="NAME=NUMBER",
    help="Override population.<field> or robot.<section>.<field> (repeatable).",
)
@seed_option
@workers_option
@cluster_option
@out_option("sim")
@click.option("--viz", is_flag=True, help="Live 3D view (runs the trials in this process).")
def sim(
    robot_path: Path,
    subjects: int,
    trials: int,
    strategies: str,
    directions: str,
    settings: tuple[str, ...],
    seed: int,
    workers: int,
    cluster: str | None,
    out_dir: Path | None,
    viz: bool,
) -> None:
    """Run the simulated experiment: calibrate virtual subjects, run every strategy's trials."""
    from rich.console import Console

    from balancebot.analysis.report import example_logs, render_table, write_report
    from balancebot.experiment.campaign import (
        CampaignConfig,
        apply_settings,
        campaign_config_dict,
        run_campaign,
    )
    from balancebot.experiment.executor import InProcess, make_executor
    from balancebot.experiment.progress import stage_bars

    if viz and cluster:
        raise click.UsageError("choose one of --viz (trials in this process) and --cluster")
    dirs = tuple(d.strip().lower() for d in directions.split(",") if d.strip())
    config, robot = apply_settings(
        CampaignConfig(subjects, trials, parse_strategies(strategies), seed, workers, dirs),
        load_robot(robot_path),
        settings,
    )
    out_dir = out_dir or default_out("sim")
    console = Console()
    with InProcess() if viz else make_executor(workers, cluster) as executor:
        console.print(
            f"balancebot sim: {subjects} subjects × {len(config.strategies)} strategies × "
            f"{trials} trials on {executor.name} → {out_dir}"
        )
        with stage_bars(console) as on_progress, live_view() if viz else nullcontext() as viewer:
            output = run_campaign(config, robot, out_dir, on_progress, plant_view(viewer), executor)
    summary = write_report(
        out_dir,
        output.results,
        {**campaign_config_dict(config, robot), "wall_s": output.wall_s},
        example_logs(output.logs),
        output.elbow,
    )
    console.print(render_table(summary))
    console.print(f"{len(output.logs)} trials in {output.wall_s:.0f} s; results in {out_dir}")
