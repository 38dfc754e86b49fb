"""``balancebot view``: a recorded run log (simulated, or a dry run with the suit's skeleton)
becomes the frames the live view draws, in the robot's world, played at a speed with pause and
seek; bad input is one clear line."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pybullet as pb
import pytest
from pybullet_utils.bullet_client import BulletClient

from balancebot.cli import app
from balancebot.cli.run import run_hardware
from balancebot.core.profiles import DEFAULT_ROBOT, DEFAULT_SUBJECT, load_robot, load_subject
from balancebot.drivers.mvn import Segment
from balancebot.experiment.campaign import RepeatingTrials, run_trials, subject_meta
from balancebot.robot.model import T_B_handle, T_W_base
from balancebot.sim.person import Person
from balancebot.sim.population import body_gains_person, draw_population
from balancebot.viz import Viewer
from balancebot.viz.frame import person_pose
from balancebot.viz.replay import (
    SEEK_STEP_S,
    Player,
    farthest_edge,
    load_recording,
    play,
    two_link_elbow,
)
from balancebot.viz.skeleton_log import SKELETON_COLUMN, SKELETON_PERIOD_S

DURATION_S = 3.0


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A short `run --sim` directory (log.csv and meta.json as the command writes them)."""
    out = tmp_path_factory.mktemp("sim_run")
    robot, subject = load_robot(DEFAULT_ROBOT), load_subject(DEFAULT_SUBJECT)
    meta = subject_meta(subject, "mba", 0, mode="sim")
    run_trials(
        robot, body_gains_person(subject), subject, "mba", RepeatingTrials, out / "log.csv",
        meta, 0, DURATION_S,
    )  # fmt: skip
    return out


def test_frames_are_in_the_robot_s_world(sim_run: Path) -> None:
    """The handle from the log's feet-frame columns and T_W_F is the handle of the robot's
    kinematics at the logged joints; the arm keeps its lengths; the DZ is the profile's."""
    recording = load_recording(sim_run)
    assert recording.body is not None and len(recording.log) > 1000
    for i in range(0, len(recording.log), 300):
        frame = recording.frame(i)
        handle_W = (T_W_base(frame.q[:3]) @ T_B_handle(frame.q[3:]))[:3, 3]
        # the loop's handle is at its base estimate (commanded motion corrected toward
        # odometry), the log's joints are the measured ones: they differ by a fraction of a mm
        assert frame.handle_W == pytest.approx(handle_W, abs=5e-4)
        skeleton = frame.skeleton_W
        hand = skeleton[Segment.RIGHT_HAND - 1]
        elbow, shoulder = skeleton[Segment.RIGHT_FOREARM - 1], skeleton[Segment.RIGHT_UPPER_ARM - 1]
        assert hand == pytest.approx(frame.handle_W, abs=0.25)  # the hand's y is the shoulder's
        assert np.linalg.norm(elbow - shoulder) > 0.2 and np.linalg.norm(hand - elbow) > 0.2
    dz = recording.frame(0).dz_W
    assert len(dz) == len(recording.subject.dz.polygon_F)


def test_the_two_link_elbow_is_the_simulated_person_s() -> None:
    vs = draw_population(0)[0]
    client = BulletClient(pb.DIRECT)
    try:
        person = Person(client, vs.profile, vs.person, 0.001, np.random.default_rng(0))
        pose, b = person_pose(person), person.body
        elbow = two_link_elbow(pose.shoulder_P, pose.hand_P, b.upper_arm_length_m,
                               b.forearm_length_m)  # fmt: skip
        assert elbow == pytest.approx(pose.elbow_P, abs=1e-6)
    finally:
        client.disconnect()


def test_the_edge_is_the_one_the_point_is_farthest_outside_of() -> None:
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    a, b = farthest_edge(square, np.array([1.3, 0.6]))
    assert a == pytest.approx([1.0, 0.0]) and b == pytest.approx([1.0, 1.0])


def test_the_player_plays_pauses_seeks_and_changes_speed(sim_run: Path) -> None:
    player = Player(load_recording(sim_run), speed=2.0, start_s=1.0)
    assert player.position_s == pytest.approx(player.t0 + 1.0)
    player.advance(0.5)
    assert player.position_s == pytest.approx(player.t0 + 2.0)
    assert player.key(" ") and player.paused
    player.advance(0.5)
    assert player.position_s == pytest.approx(player.t0 + 2.0)
    player.key("\x1b[D")
    assert player.position_s == player.t0  # clamped at the start
    player.key("l")
    assert player.position_s == min(player.t0 + SEEK_STEP_S, player.t_end)
    player.key("]")
    assert player.speed == 4.0
    player.key(" ")
    player.advance(100.0)
    assert player.position_s == player.t_end and player.paused  # stops on the last frame
    assert player.index == len(player.recording.log) - 1
    assert not player.key("q")


def test_a_replay_plays_to_the_end_in_the_viewer(sim_run: Path) -> None:
    player = Player(load_recording(sim_run), speed=20.0)
    with Viewer() as viewer:
        play(player, viewer, list, until_end=True)
        assert not viewer.failure
    assert player.position_s == player.t_end


def test_view_without_a_log_is_one_clear_line(tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.setattr(sys, "argv", ["balancebot", "view", str(tmp_path)])
    with pytest.raises(SystemExit) as exit_info:
        app.main()
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err == f"error: {tmp_path}: no run log (a run directory holds log.csv)\n"


def test_a_dry_run_replays_with_the_suit_s_skeleton(tmp_path: Path) -> None:
    """The log of a dry run holds the suit's segments (≤ 30 Hz, after the registration): the
    replay draws them in W with the hand segment on the handle."""
    run_hardware(DEFAULT_ROBOT, DEFAULT_SUBJECT, "fsa", 2.5, tmp_path / "run", True)
    recording = load_recording(tmp_path / "run")
    assert recording.body is None
    cells = recording.log[SKELETON_COLUMN]
    written_t = recording.t[cells != ""]
    assert len(written_t) > 20 and np.diff(written_t).min() >= SKELETON_PERIOD_S - 1e-9
    frame = recording.frame(len(recording.log) - 1)
    assert frame.skeleton_W[Segment.RIGHT_HAND - 1] == pytest.approx(frame.handle_W, abs=1e-3)
    assert recording.frame(0).skeleton_W is None  # registering: no segments in W yet
