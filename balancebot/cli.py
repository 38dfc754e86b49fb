"""The ``balancebot`` command line: calibrate, run, sim, bench, emulate, report.

Every expected failure (bad profile, bad argument, unreachable device) prints one line naming
what is wrong and exits with status 2, without a stack trace.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from balancebot import __version__
from balancebot.errors import BalancebotError
from balancebot.profiles import DEFAULT_ROBOT, DEFAULT_SUBJECT, load_robot, load_subject

ROBOT_OPTION = click.option(
    "--robot",
    "robot_path",
    type=click.Path(path_type=Path, dir_okay=False),
    default=DEFAULT_ROBOT,
    show_default=True,
    help="Robot profile (TOML).",
)


@click.group()
@click.version_option(__version__, prog_name="balancebot")
def cli() -> None:
    """Balance assistance with a mobile collaborative robot (SUMMIT-XL STEEL + UR16e)."""


@cli.command()
@ROBOT_OPTION
@click.option(
    "--subject",
    "subject_path",
    type=click.Path(path_type=Path, dir_okay=False),
    default=DEFAULT_SUBJECT,
    show_default=True,
    help="Subject profile used by the tick.",
)
@click.option("--strategy", default="mba", show_default=True, help="Strategy to time.")
@click.option("--ticks", default=20000, show_default=True, help="Control ticks to time.")
@click.option("--sim", "sim_bench", is_flag=True, help="Time the simulation (real-time factor).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def bench(
    robot_path: Path, subject_path: Path, strategy: str, ticks: int, sim_bench: bool, as_json: bool
) -> None:
    """Time the control tick (or the simulation) against its budget."""
    from balancebot.bench import bench_tick

    robot, subject = load_robot(robot_path), load_subject(subject_path)
    if sim_bench:
        from balancebot.sim.campaign import bench_sim

        result = bench_sim(robot)
        if as_json:
            click.echo(json.dumps(result))
        else:
            click.echo(
                f"simulation: real-time factor {result['sim_rtf']:.1f} "
                f"({result['sim_rtf'] / 10:.2f} × the goal of 10) over "
                f"{result['sim_s']:.0f} s simulated, {result['tick_us']:.0f} µs per control tick"
            )
        return
    result = bench_tick(robot, subject, strategy, ticks)
    if as_json:
        click.echo(json.dumps(result.as_json()))
    else:
        click.echo(
            f"control tick ({strategy}, {result.ticks} ticks): "
            f"median {result.median_us:.1f} µs = {100 * result.median_us / result.budget_us:.1f} % "
            f"of the {result.budget_us:.0f} µs budget, "
            f"p99 {result.p99_us:.1f} µs = {100 * result.p99_us / result.budget_us:.1f} %"
        )


def main() -> None:
    """Console entry point: map expected errors to one line and exit status 2."""
    try:
        cli.main(standalone_mode=False)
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
