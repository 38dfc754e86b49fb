"""The ``balancebot`` command line: calibrate, run, sim, bench, emulate, report, view.

Every expected failure (bad profile, bad argument, unreachable device) prints one line naming
what is wrong and exits with status 2, without a stack trace.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Iterator
from contextlib import contextmanager, nullcontext
from pathlib import Path

import click

from balancebot import __version__
from balancebot.calibrate import calibrate
from balancebot.cli_options import (
    cluster_option,
    default_out,
    out_option,
    parse_strategies,
    robot_option,
    seed_option,
    subject_option,
    workers_option,
)
from balancebot.drivers.netft_emulator import emulate_netft
from balancebot.drivers.xsens_emulator import emulate_xsens
from balancebot.errors import BalancebotError
from balancebot.faults_cli import faults
from balancebot.preflight import check
from balancebot.profiles import DEFAULT_SUBJECT, load_robot, load_subject
from balancebot.reporting import report, stats
from balancebot.sweep_cli import sweep, tune


@click.group()
@click.version_option(__version__, prog_name="balancebot")
def cli() -> None:
    """Balance assistance with a mobile collaborative robot (SUMMIT-XL STEEL + UR16e)."""


@cli.command()
@robot_option
@subject_option
@click.option("--strategy", default="mba", show_default=True, help="Strategy to time.")
@click.option("--ticks", default=20000, show_default=True, help="Control ticks to time.")
@click.option("--sim", "sim_bench", is_flag=True, help="Time the simulation (real-time factor).")
@click.option(
    "--sim-seconds",
    default=12.0,
    show_default=True,
    type=click.FloatRange(min=0.1),
    help="Simulated time for --sim.",
)
@click.option(
    "--campaign-trials",
    default=8,
    show_default=True,
    type=click.IntRange(min=0),
    help="Trials of the campaign throughput bench of --sim (1 and 2 workers, Dask); 0: skip.",
)
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def bench(
    robot_path: Path,
    subject_path: Path | None,
    strategy: str,
    ticks: int,
    sim_bench: bool,
    sim_seconds: float,
    campaign_trials: int,
    as_json: bool,
) -> None:
    """Time the control tick (or the simulation) against its budget."""
    from balancebot.bench import bench_tick

    robot, subject = load_robot(robot_path), load_subject(subject_path or DEFAULT_SUBJECT)
    if sim_bench:
        from balancebot.sim.campaign import bench_sim

        result = bench_sim(robot, sim_s=sim_seconds, strategy=strategy)
        if campaign_trials:
            from balancebot.bench import bench_campaign

            result |= bench_campaign(robot, campaign_trials, strategy)
        if as_json:
            click.echo(json.dumps(result))
            return
        click.echo(
            f"simulation: real-time factor {result['sim_rtf']:.1f} "
            f"({result['sim_rtf'] / 10:.2f} × the goal of 10) over "
            f"{result['sim_s']:.0f} s simulated, {result['tick_us']:.0f} µs per control tick"
        )
        if campaign_trials:
            click.echo(
                f"campaign ({result['campaign_trials']} {strategy} trials): "
                f"{result['trials_per_s_1']:.2f} trials/s on 1 process, "
                f"{result['trials_per_s_2']:.2f} on 2 = {result['scaling']:.2f}× "
                f"(efficiency {100 * result['efficiency']:.0f} %, goal ≥ 1.8×; the machine gives "
                f"pure Python {result['machine_scaling']:.2f}×); Dask LocalCluster "
                f"of 2 workers {result['dask_trials_per_s_2']:.2f} trials/s = "
                f"{100 * result['dask_vs_pool']:.0f} % of the pool's (goal ≥ 90 %)"
            )
        return
    result = bench_tick(robot, subject, strategy, ticks)
    if as_json:
        click.echo(json.dumps(result.as_json()))
    else:
        blocks = result.block_medians_us
        click.echo(
            f"control tick ({strategy}, {result.ticks} ticks): "
            f"median {result.median_us:.1f} µs = {100 * result.median_us / result.budget_us:.1f} % "
            f"of the {result.budget_us:.0f} µs budget, "
            f"p99 {result.p99_us:.1f} µs = {100 * result.p99_us / result.budget_us:.1f} %; "
            f"medians of {len(blocks)} blocks {min(blocks):.1f}–{max(blocks):.1f} µs"
        )


@cli.command()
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
    from balancebot.sim.campaign import (
        CampaignConfig,
        apply_settings,
        campaign_config_dict,
        run_campaign,
    )
    from balancebot.sim.executor import InProcess, make_executor
    from balancebot.sim.progress import stage_bars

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
        with stage_bars(console) as on_progress, _viewer() if viz else nullcontext() as viewer:
            output = run_campaign(
                config, robot, out_dir, on_progress, _plant_view(viewer), executor
            )
    summary = write_report(
        out_dir,
        output.results,
        {**campaign_config_dict(config, robot), "wall_s": output.wall_s},
        example_logs(output.logs),
    )
    console.print(render_table(summary))
    console.print(f"{len(output.logs)} trials in {output.wall_s:.0f} s; results in {out_dir}")


@cli.command()
@robot_option
@click.option(
    "--strategy",
    type=click.Choice(["transparent", "fsa", "mba", "hwa"]),
    required=True,
    help="Assistance strategy.",
)
@subject_option
@click.option(
    "--duration",
    "duration_s",
    type=click.FloatRange(min=0.0, min_open=True),
    default=60.0,
    show_default=True,
    help="Seconds.",
)
@out_option("run")
@click.option("--sim", "use_sim", is_flag=True, help="The simulated person and robot (PyBullet).")
@click.option("--dry-run", is_flag=True, help="Emulated sensors and a kinematic robot.")
@seed_option
@click.option("--viz", is_flag=True, help="Live 3D view in the browser (meshcat).")
def run(
    robot_path: Path,
    strategy: str,
    subject_path: Path | None,
    duration_s: float,
    out_dir: Path | None,
    use_sim: bool,
    dry_run: bool,
    seed: int,
    viz: bool,
) -> None:
    """Assist a person: the control loop on the robot, or with --sim on the simulated person."""
    if use_sim and dry_run:
        raise click.UsageError("choose one of --sim and --dry-run")
    if subject_path is None:
        if not (use_sim or dry_run):
            raise click.UsageError(
                "--subject is required on the robot: the person's own calibrated profile "
                "(balancebot calibrate writes it)"
            )
        subject_path = DEFAULT_SUBJECT
    out_dir = out_dir or default_out("run")
    robot, subject = load_robot(robot_path), load_subject(subject_path)
    with _viewer() if viz else nullcontext() as viewer:
        if not use_sim:
            from balancebot.run_hardware import run_hardware

            observe = viewer.callback(subject.mass) if viewer else None
            run_hardware(robot_path, subject_path, strategy, duration_s, out_dir, dry_run, observe)
            return
        from balancebot.sim.campaign import RepeatingTrials, run_trials, subject_meta
        from balancebot.sim.population import body_gains_person

        meta = subject_meta(
            subject, strategy, seed, mode="sim", robot_profile=robot.model_dump(),
            robot_path=str(robot_path), subject_path=str(subject_path),
        )  # fmt: skip
        summary = run_trials(
            robot, body_gains_person(subject), subject, strategy,
            RepeatingTrials,
            out_dir / "log.csv", meta, seed, duration_s,
            observe=_plant_view(viewer),
        )  # fmt: skip
    click.echo(
        f"{summary.ticks} ticks ({summary.duration_s:.1f} s), ended: {summary.reason}; "
        f"faults: {summary.faults or 'none'}; log in {out_dir / 'log.csv'}"
    )


def _plant_view(viewer):
    """The per-plant observer of a live view: the simulated person drawn in the robot's world."""
    if viewer is None:
        return None
    return lambda plant: viewer.callback(plant.person.body.mass_kg, plant.person, plant.T_O_P())


@cli.command()
@click.argument("run", type=click.Path(path_type=Path))
@click.option(
    "--speed", default=1.0, show_default=True, type=click.FloatRange(min=0.01), help="× real time."
)
@click.option("--start", "start_s", default=0.0, show_default=True, help="Start at this time [s].")
def view(run: Path, speed: float, start_s: float) -> None:
    """Replay a run log (a run directory, or a campaign trial's log) in the live view."""
    from balancebot.viz.replay import view as replay

    replay(run, speed, start_s)


@contextmanager
def _viewer() -> Iterator[object]:
    """The live 3D view (meshcat), closed when the run ends."""
    from balancebot.viz import Viewer

    with Viewer() as viewer:
        click.echo(f"live view: {viewer.web_url}")
        yield viewer


@cli.group()
def emulate() -> None:
    """Loopback emulators that speak the real wire protocols (rehearse without hardware)."""


emulate.add_command(emulate_xsens)
emulate.add_command(emulate_netft)
cli.add_command(calibrate)
cli.add_command(report)
cli.add_command(stats)
cli.add_command(faults)
cli.add_command(check)
cli.add_command(sweep)
cli.add_command(tune)


def main() -> None:
    """Console entry point: map expected errors to one line and exit status 2."""
    try:
        status = cli.main(standalone_mode=False)
    except click.exceptions.Abort:
        click.echo("aborted", err=True)
        sys.exit(130)
    except click.ClickException as err:
        err.show()
        sys.exit(err.exit_code)
    except BalancebotError as err:
        click.echo(f"error: {err}", err=True)
        sys.exit(2)
    except KeyboardInterrupt:
        click.echo("interrupted", err=True)
        sys.exit(130)
    sys.exit(status if isinstance(status, int) else 0)
