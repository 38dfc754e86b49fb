"""Click options shared by several commands, so each is spelled (and defaulted) once."""

from __future__ import annotations

from collections.abc import Callable
from datetime import datetime
from pathlib import Path

import click

from balancebot.core.profiles import DEFAULT_ROBOT

robot_option = click.option(
    "--robot",
    "robot_path",
    type=click.Path(path_type=Path, dir_okay=False),
    default=DEFAULT_ROBOT,
    show_default="profiles/robots/kairos.toml",
    help="Robot profile (TOML).",
)

subject_option = click.option(
    "--subject",
    "subject_path",
    type=click.Path(path_type=Path, dir_okay=False),
    default=None,
    help="Subject profile with a calibrated [dz]  [default in simulation, dry runs and the "
    "benchmark: profiles/subjects/demo.toml; required on the robot].",
)

seed_option = click.option("--seed", default=0, show_default=True, help="Seed of the simulation.")
workers_option = click.option("--workers", default=2, show_default=True, help="Processes.")
cluster_option = click.option(
    "--cluster",
    metavar="ADDRESS",
    default=None,
    help="Run the trials as tasks on this Dask scheduler (tcp://host:8786) instead of "
    "--workers local processes.",
)


def out_option(kind: str) -> Callable[[click.decorators.FC], click.decorators.FC]:
    """``--out DIR``, by default ``runs/<kind>-<timestamp>`` (see :func:`default_out`)."""
    return click.option(
        "--out",
        "out_dir",
        type=click.Path(path_type=Path, file_okay=False),
        default=None,
        help=f"Output directory [default: runs/{kind}-<timestamp>].",
    )


def default_out(kind: str) -> Path:
    return Path("runs") / f"{kind}-{datetime.now():%Y%m%d-%H%M%S}"


def parse_strategies(text: str) -> tuple[str, ...]:
    """``"hwa, FSA,mba"`` → ``("hwa", "fsa", "mba")``."""
    return tuple(s.strip().lower() for s in text.split(",") if s.strip())
