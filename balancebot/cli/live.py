"""The live 3D view (meshcat) that ``run`` and ``sim`` open with ``--viz``."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING

import click

if TYPE_CHECKING:
    from balancebot.viz import Viewer


@contextmanager
def live_view() -> Iterator[Viewer]:
    """The live 3D view (meshcat), closed when the run ends."""
    from balancebot.viz import Viewer

    with Viewer() as viewer:
        click.echo(f"live view: {viewer.web_url}")
        yield viewer


def plant_view(viewer):
    """The per-plant observer of a live view: the simulated person drawn in the robot's world."""
    if viewer is None:
        return None
    return lambda plant: viewer.callback(plant.person.body.mass_kg, plant.person, plant.T_O_P())
