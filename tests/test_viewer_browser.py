"""The live view in a real browser: a short dry run and a short simulated run drawn in the
viewer, the page loaded in headless Chromium, and its screenshot checked for the person, the
robot and the DZ by the colours the viewer draws them in (unlit, so exact on screen).

Needs Chromium (Debian: ``apt-get install chromium``); skipped without it."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest

from balancebot.cli.live import plant_view
from balancebot.cli.run import run_hardware
from balancebot.core.profiles import DEFAULT_ROBOT, DEFAULT_SUBJECT, load_robot, load_subject
from balancebot.experiment.campaign import RepeatingTrials, run_trials
from balancebot.sim.population import body_gains_person
from balancebot.viz import Viewer
from balancebot.viz.viewer import COLORS

BROWSER = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(
    BROWSER is None, reason="no Chromium: install it (Debian: apt-get install chromium)"
)
# Pixels of a 960 × 600 screenshot (seen: person ≈ 7000, DZ ≈ 110, arm-grey ≈ 950; the empty
# scene: 0, 0 and ≈ 160 grey pixels of the grid).
PERSON_MIN_PIXELS, DZ_MIN_PIXELS, ROBOT_MIN_PIXELS = 500, 30, 400


def screenshot(url: str, path: Path) -> np.ndarray:
    """The page at ``url`` as Chromium renders it headless (RGB floats in [0, 1])."""
    profile = path.parent / "chromium-profile"
    subprocess.run(
        [
            BROWSER, "--headless", "--no-sandbox", "--disable-gpu", f"--user-data-dir={profile}",
            "--disable-extensions", "--num-raster-threads=1", "--renderer-process-limit=1",
            "--window-size=960,600", "--virtual-time-budget=3000", f"--screenshot={path}", url,
        ],
        check=True, capture_output=True, timeout=120,
    )  # fmt: skip
    return matplotlib.image.imread(path)[:, :, :3]


def pixels_of(image: np.ndarray, color: int, tolerance: float = 6 / 255) -> int:
    """How many pixels have ``color`` (0xRRGGBB) within ``tolerance`` per channel."""
    rgb = np.array([(color >> 16) & 255, (color >> 8) & 255, color & 255]) / 255
    return int(np.all(np.abs(image - rgb) <= tolerance, axis=2).sum())


def check_scene(image: np.ndarray) -> None:
    """Rendered; the person (skin), the DZ and the robot (its arm is lit: light blue-grey of
    any brightness)."""
    assert image.std() > 0.05, "the screenshot is blank: the page did not render"
    assert pixels_of(image, COLORS["person"]) >= PERSON_MIN_PIXELS, "no person in the view"
    assert pixels_of(image, COLORS["dz"]) >= DZ_MIN_PIXELS, "no DZ in the view"
    r, g, b = image[:, :, 0], image[:, :, 1], image[:, :, 2]
    grey = (np.abs(r - g) < 0.04) & (np.abs(g - b) < 0.06) & (b >= g) & (r > 0.55)
    assert grey.sum() >= ROBOT_MIN_PIXELS, "no robot arm in the view"


def test_a_dry_run_in_the_browser(tmp_path: Path) -> None:
    mass = load_subject(DEFAULT_SUBJECT).mass
    with Viewer() as viewer:
        run_hardware(
            DEFAULT_ROBOT, DEFAULT_SUBJECT, "fsa", 2.0, tmp_path / "run", True,
            viewer.callback(mass),
        )  # fmt: skip
        check_scene(screenshot(viewer.web_url, tmp_path / "dry_run.png"))


def test_a_simulated_run_in_the_browser(tmp_path: Path) -> None:
    subject = load_subject(DEFAULT_SUBJECT)
    with Viewer() as viewer:
        run_trials(
            load_robot(DEFAULT_ROBOT), body_gains_person(subject), subject, "mba",
            RepeatingTrials, tmp_path / "log.csv", {}, 0, 2.0, observe=plant_view(viewer),
        )  # fmt: skip
        check_scene(screenshot(viewer.web_url, tmp_path / "sim.png"))
