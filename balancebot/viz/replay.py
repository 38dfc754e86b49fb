"""Replay of a recorded run log in the live view: ``balancebot view RUN``.

A run log holds the person's side in the feet frame F, the robot's joints (the base in W, its
odometry) and ``T_W_F`` (``feet_x, feet_y, feet_yaw``); the meta file holds the subject's
profile (the DZ in F, the feet, the mass). Each row becomes a :class:`SceneFrame` in W:
``p_W = T_W_F p_F``. The support polygon is the nominal stance's (the profile's feet at
±stance/2: the log does not hold the feet segments); the DZ edge the CoP is outside of is the
one it is farthest outside of (the estimator's hysteresis is not replayed). A simulation's log
(``lean_rad``) draws the simulated body: ankle pitch from ``lean_rad``, the hand on the handle
(``ee``), the elbow by the arm's two-link geometry; a session with the suit draws its skeleton
from ``segments_F`` (:mod:`balancebot.viz.skeleton_log`), the newest at or before the row.

:class:`Player` keeps the playback position: ``speed`` × real time, pause and seek.
"""

from __future__ import annotations

import contextlib
import math
import os
import select
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from balancebot.analysis.report import read_meta
from balancebot.analysis.runlog import RunLogData, RunLogError, read_run_log
from balancebot.core.anthropometry import SagittalBody, sagittal_body
from balancebot.core.feet import Pose2, foot_outline, support_hull
from balancebot.core.profiles import SubjectProfile
from balancebot.viz.frame import (
    PersonPose,
    SceneFrame,
    body_line,
    cop_class,
    percent_body_weight,
    pose_segments,
)
from balancebot.viz.skeleton_log import SKELETON_COLUMN, parse_segments
from balancebot.viz.viewer import Viewer, planar_T

#: Columns a replay reads (beyond them, ``lean_rad`` marks a simulation's log).
REPLAY_COLUMNS: tuple[str, ...] = (
    "t", "cop_x", "cop_y", "dz_state", "f_x", "f_y", "f_z", "ee_x", "ee_y", "ee_z",
    "ref_x", "ref_y", "ref_z", "base_x", "base_y", "base_yaw", "q1", "q2", "q3", "q4", "q5",
    "q6", "reg_residual", "feet_x", "feet_y", "feet_yaw", "mode",
)  # fmt: skip
Q_COLUMNS: tuple[str, ...] = ("base_x", "base_y", "base_yaw", "q1", "q2", "q3", "q4", "q5", "q6")
SEEK_STEP_S = 5.0
SPEEDS = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0)


def find_log(run: Path) -> Path:
    """The log of ``run``: a run directory's ``log.csv``, or a log file itself (a campaign
    trial's ``<name>.csv``)."""
    run = Path(run)
    log = run / "log.csv" if run.is_dir() else run
    if not log.is_file():
        raise RunLogError(run, "", "no run log (a run directory holds log.csv)")
    return log


@dataclass(frozen=True)
class Recording:
    """A run log with what its meta file says about the person (module doc)."""

    log: RunLogData
    subject: SubjectProfile
    dz_F: np.ndarray  # (M, 2) m
    support_F: np.ndarray  # (N, 2) m, nominal stance
    body: SagittalBody | None  # the simulated person's body (a simulation's log), else None
    skeleton_row: np.ndarray  # per row, the last row at or before it with the suit's segments

    @property
    def t(self) -> np.ndarray:
        return self.log["t"]

    def frame(self, i: int) -> SceneFrame:
        """Row ``i`` as drawn (module doc)."""
        c = self.log.columns
        T_W_F: Pose2 = (
            float(c["feet_x"][i]), float(c["feet_y"][i]),
            math.cos(c["feet_yaw"][i]), math.sin(c["feet_yaw"][i]),
        )  # fmt: skip
        T = planar_T(*T_W_F)
        R = T[:3, :3]

        def point(prefix: str) -> np.ndarray:
            return R @ (c[f"{prefix}_x"][i], c[f"{prefix}_y"][i], c[f"{prefix}_z"][i]) + T[:3, 3]

        def polygon(points_F: np.ndarray) -> np.ndarray:
            return points_F @ R[:2, :2].T + T[:2, 3]

        dz_W = polygon(self.dz_F)
        cop_W = polygon(np.array([[c["cop_x"][i], c["cop_y"][i]]]))[0]
        state = int(c["dz_state"][i])
        force_W = R @ (c["f_x"][i], c["f_y"][i], c["f_z"][i])
        residual = float(c["reg_residual"][i])
        q = np.array([c[name][i] for name in Q_COLUMNS], dtype=float)
        skeleton = None
        if self.body is not None:  # the simulated person's world P is F
            skeleton = pose_segments(self._person(i, self.body)) @ R.T + T[:3, 3]
        elif self.skeleton_row[i] >= 0:
            cell = str(c[SKELETON_COLUMN][self.skeleton_row[i]])
            skeleton = parse_segments(cell) @ R.T + T[:3, 3]
        return SceneFrame(
            q=q,
            T_W_F=T_W_F,
            support_W=polygon(self.support_F),
            dz_W=dz_W,
            cop_W=cop_W,
            cop_class=cop_class(str(c["mode"][i]), state),
            handle_W=point("ee"),
            force_W=force_W,
            force_pct_bw=percent_body_weight(force_W, self.subject.mass),
            ref_W=point("ref"),
            edge_W=None if state == 0 else farthest_edge(dz_W, cop_W),
            residual_m=None if math.isnan(residual) else residual,
            skeleton_W=skeleton,
        )

    def _person(self, i: int, b: SagittalBody) -> PersonPose:
        """The simulated body in P = F: the straight body at ``lean_rad``, the hand at the
        handle, the elbow below the shoulder–hand line (two-link geometry)."""
        c = self.log.columns
        lean = float(c["lean_rad"][i])
        ankle, shoulder = body_line(b, lean)
        hand = np.array([c["ee_x"][i], -b.shoulder_y_m, c["ee_z"][i]])
        elbow = two_link_elbow(shoulder, hand, b.upper_arm_length_m, b.forearm_length_m)
        return PersonPose(ankle, lean, b.shoulder_m, b.shoulder_y_m, shoulder, elbow, hand)


def two_link_elbow(shoulder: np.ndarray, hand: np.ndarray, l1: float, l2: float) -> np.ndarray:
    """The elbow (3,) of an arm of upper arm ``l1`` and forearm ``l2`` [m] in the x–z plane
    from ``shoulder`` to ``hand``, below (behind) the line between them; the arm stretched
    toward the hand when it is out of reach."""
    dx, dz = hand[0] - shoulder[0], hand[2] - shoulder[2]
    d = max(math.hypot(dx, dz), 1e-9)
    ux, uz = dx / d, dz / d
    a = min(max((l1 * l1 - l2 * l2 + d * d) / (2 * d), -l1), l1)
    h = math.sqrt(max(l1 * l1 - a * a, 0.0))
    return np.array([shoulder[0] + a * ux + h * uz, shoulder[1], shoulder[2] + a * uz - h * ux])


def farthest_edge(polygon: np.ndarray, point: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The edge (a, b) of the ccw ``polygon`` (N, 2) that ``point`` is farthest outside of."""
    a, b = polygon, np.roll(polygon, -1, axis=0)
    edge = b - a
    outward = np.column_stack([edge[:, 1], -edge[:, 0]]) / np.linalg.norm(edge, axis=1)[:, None]
    k = int(np.argmax(np.sum((point - a) * outward, axis=1)))
    return a[k], b[k]


def load_recording(run: Path | str) -> Recording:
    """The log of ``run`` (:func:`find_log`) and its meta file's subject;
    :class:`RunLogError` naming what is missing."""
    log_path = find_log(Path(run))
    meta = read_meta(log_path)
    # `run --sim` and the campaign keep it under subject_profile, the robot's run under subject
    candidates = (meta.get("subject_profile"), meta.get("subject"))
    profile = next((p for p in candidates if isinstance(p, dict)), None)
    if profile is None:
        raise RunLogError(log_path, "", "the meta file holds no subject profile")
    subject = SubjectProfile.model_validate(profile)
    if subject.dz is None:
        raise RunLogError(log_path, "", "the meta file's subject has no deadband zone")
    log = read_run_log(log_path, required=REPLAY_COLUMNS)
    if not len(log):
        raise RunLogError(log_path, "", "the log holds no rows")
    half = 0.5 * subject.stance_width
    outline = foot_outline(subject)
    support_F = support_hull((0.0, half, 1.0, 0.0), (0.0, -half, 1.0, 0.0), outline)
    body = None
    if "lean_rad" in log:  # a simulation's log
        body = sagittal_body(subject.mass, subject.height, subject.sex)
    rows = np.arange(len(log))
    if SKELETON_COLUMN in log and log[SKELETON_COLUMN].dtype.kind == "U":
        skeleton_row = np.maximum.accumulate(np.where(log[SKELETON_COLUMN] != "", rows, -1))
    else:
        skeleton_row = np.full(len(log), -1)
    return Recording(
        log, subject, np.asarray(subject.dz.polygon_F, dtype=float), support_F, body,
        skeleton_row,
    )  # fmt: skip


class Player:
    """Playback position over a recording: ``speed`` × real time, pause, seek; the frame at
    the position is the last row at or before it."""

    def __init__(self, recording: Recording, speed: float = 1.0, start_s: float = 0.0):
        self.recording = recording
        self.t0, self.t_end = float(recording.t[0]), float(recording.t[-1])
        self.speed = speed
        self.paused = False
        self.position_s = self.t0
        self.seek(self.t0 + start_s)

    def seek(self, t_s: float) -> None:
        """Go to log time ``t_s`` [s], clamped to the log."""
        self.position_s = min(max(t_s, self.t0), self.t_end)

    def advance(self, wall_dt_s: float) -> None:
        """Move on by ``speed × wall_dt_s``; pause at the end."""
        if not self.paused:
            self.seek(self.position_s + self.speed * wall_dt_s)
            self.paused = self.position_s >= self.t_end

    @property
    def index(self) -> int:
        return max(0, int(np.searchsorted(self.recording.t, self.position_s, "right")) - 1)

    def key(self, key: str) -> bool:
        """One control key: space pause/resume, → / l and ← / h seek ±SEEK_STEP_S, ] and [
        faster and slower (SPEEDS), 0 back to the start; False for q (quit)."""
        if key == "q":
            return False
        if key == " ":
            self.paused = not self.paused
            if not self.paused and self.position_s >= self.t_end:
                self.seek(self.t0)
        elif key in ("\x1b[C", "l", "\x1b[D", "h"):
            self.seek(self.position_s + (SEEK_STEP_S if key in ("\x1b[C", "l") else -SEEK_STEP_S))
        elif key in ("]", "["):
            k = min(range(len(SPEEDS)), key=lambda j: abs(SPEEDS[j] - self.speed))
            self.speed = SPEEDS[min(max(k + (1 if key == "]" else -1), 0), len(SPEEDS) - 1)]
        elif key == "0":
            self.seek(self.t0)
        return True


KEYS_HELP = "space pause · ←/→ seek 5 s · [ ] speed · 0 start · q quit"


def play(
    player: Player,
    viewer: Viewer,
    keys: Callable[[], list[str]],
    until_end: bool,
    on_status: Callable[[Player], None] | None = None,
) -> None:
    """Publish the player's frame at the viewer's rate until ``q`` (or the end of the log,
    with ``until_end``); ``keys()`` gives the keys pressed since the last call."""
    last = time.perf_counter()
    shown = -1
    while True:
        if not all(player.key(k) for k in keys()):
            return
        now = time.perf_counter()
        player.advance(now - last)
        last = now
        if player.index != shown:
            viewer.publish(player.recording.frame(player.index))
            shown = player.index
            if on_status is not None:
                on_status(player)
        if viewer.failure or (until_end and player.position_s >= player.t_end):
            return
        time.sleep(viewer.period_s)


@contextlib.contextmanager
def terminal_keys() -> Iterator[Callable[[], list[str]]]:
    """Keys pressed on the terminal, read without waiting (cbreak mode, restored on exit);
    none when standard input is not a terminal."""
    if not sys.stdin.isatty():
        yield list
        return
    import termios
    import tty

    fd = sys.stdin.fileno()
    saved = termios.tcgetattr(fd)
    tty.setcbreak(fd)

    def pressed() -> list[str]:
        keys: list[str] = []
        while select.select([fd], [], [], 0.0)[0]:
            char = os.read(fd, 1).decode(errors="replace")
            if char == "\x1b" and select.select([fd], [], [], 0.05)[0]:  # an arrow: ESC [ C
                char += os.read(fd, 2).decode(errors="replace")
            keys.append(char)
        return keys

    try:
        yield pressed
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)


def view(run: Path, speed: float, start_s: float, zmq_url: str | None = None) -> None:
    """``balancebot view``: replay ``run`` in a new viewer (or the meshcat server at
    ``zmq_url``); on a terminal the keys of KEYS_HELP control it and the last frame stays up
    until q, else it plays once to the end."""
    import click

    recording = load_recording(run)
    player = Player(recording, speed, start_s)
    kind = "simulation" if recording.body is not None else "robot or dry run"
    with Viewer(zmq_url=zmq_url) as viewer, terminal_keys() as keys:
        click.echo(f"replay of {recording.log.path} ({kind}, {player.t_end - player.t0:.1f} s)")
        click.echo(f"live view: {viewer.web_url}")
        interactive = sys.stdin.isatty()
        if interactive:
            click.echo(KEYS_HELP)

        def status(p: Player) -> None:
            if interactive:
                state = "paused" if p.paused else f"× {p.speed:g}"
                click.echo(f"\r t = {p.position_s:7.2f} s  {state:8s}", nl=False)

        play(player, viewer, keys, until_end=not interactive, on_status=status)
        if interactive:
            click.echo()
        if viewer.failure:
            raise RunLogError(recording.log.path, "", viewer.failure)
