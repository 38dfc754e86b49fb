"""``balancebot view``: replay a run log in the live view."""

from __future__ import annotations

from pathlib import Path

import click


@click.command()
@click.argument("run", type=click.Path(path_type=Path))
@click.option(
    "--speed", default=1.0, show_default=True, type=click.FloatRange(min=0.01), help="× real time."
)
@click.option("--start", "start_s", default=0.0, show_default=True, help="Start at this time [s].")
def view(run: Path, speed: float, start_s: float) -> None:
    """Replay a run log (a run directory, or a campaign trial's log) in the live view."""
    from balancebot.viz.replay import view as replay

    replay(run, speed, start_s)
