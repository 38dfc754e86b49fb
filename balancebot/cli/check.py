"""``balancebot check``: every device of the robot profile, reached without moving anything
(the checks: :mod:`balancebot.runtime.preflight`)."""

from __future__ import annotations

from typing import Any

import click

from balancebot.cli.options import robot_option
from balancebot.core.errors import DriverError
from balancebot.core.profiles import load_robot
from balancebot.runtime.dry_run_rig import dry_run_rig
from balancebot.runtime.preflight import LISTEN_S, Rig, format_table, run_checks


@click.command("check")
@robot_option
@click.option("--dry-run", is_flag=True, help="Against the emulators on loopback.")
@click.option(
    "--listen",
    "listen_s",
    type=click.FloatRange(0.1, 10.0),
    default=LISTEN_S,
    show_default=True,
    help="Seconds each stream is measured for.",
)
def check(robot_path: Any, dry_run: bool, listen_s: float) -> None:
    """Reach every device of the robot profile without moving anything; one table.

    Exit status 0 only when every row passes, 2 otherwise.
    """
    robot = load_robot(robot_path)
    if dry_run:
        with dry_run_rig(robot, listen_s=listen_s) as rig:
            rows = run_checks(rig)
    else:
        rows = run_checks(Rig(robot, listen_s=listen_s))
    click.echo(format_table(rows))
    failed = sum(not row.passed for row in rows)
    if failed:
        raise DriverError(f"{failed} of {len(rows)} devices failed the checks (table above)")
