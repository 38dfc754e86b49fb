"""The ``balancebot`` command line: the click group and its commands, one module each.

Every expected failure (bad profile, bad argument, unreachable device) prints one line naming
what is wrong and exits with status 2, without a stack trace.
"""

from __future__ import annotations

import sys

import click

from balancebot import __version__
from balancebot.cli.bench import bench
from balancebot.cli.calibrate import calibrate
from balancebot.cli.check import check
from balancebot.cli.emulate import emulate
from balancebot.cli.faults import faults
from balancebot.cli.report import report, stats
from balancebot.cli.run import run
from balancebot.cli.sim import sim
from balancebot.cli.sweep import sweep, tune
from balancebot.cli.view import view
from balancebot.core.errors import BalancebotError


@click.group()
@click.version_option(__version__, prog_name="balancebot")
def cli() -> None:
    """Balance assistance with a mobile collaborative robot (SUMMIT-XL STEEL + UR16e)."""


for command in (
    calibrate,
    run,
    sim,
    bench,
    check,
    faults,
    sweep,
    tune,
    report,
    stats,
    view,
    emulate,
):
    cli.add_command(command)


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
