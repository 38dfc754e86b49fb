"""PyBullet for the plant and the person, and a guard for the text its C code prints."""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator

import pybullet
from pybullet_utils.bullet_client import BulletClient


@contextlib.contextmanager
def c_stdout_silenced() -> Iterator[None]:
    """PyBullet's C code prints to file descriptor 1 on connect and on a solver switch."""
    sys.stdout.flush()
    saved, devnull = os.dup(1), os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


__all__ = ["BulletClient", "c_stdout_silenced", "pybullet"]
