"""The meshcat viewer without a browser: it starts its server, publishes fast, decimates,
draws the person as a skeleton in every mode, classifies the CoP, and fails with clear errors."""

from __future__ import annotations

import contextlib
import os
import signal
import time

import meshcat.visualizer
import numpy as np
import pybullet as pb
import pytest
import umsgpack
from meshcat.commands import SetTransform
from meshcat.path import Path as MeshcatPath
from pybullet_utils.bullet_client import BulletClient

from balancebot.core.interfaces import (
    BalanceState,
    DzState,
    HumanSample,
    RobotState,
    Setpoint,
    Target,
)
from balancebot.drivers.mvn import Segment
from balancebot.robot.model import T_W_base, base_q_for_handle
from balancebot.runtime.loop import TickResult
from balancebot.sim.person import Person
from balancebot.sim.population import draw_population
from balancebot.viz import Viewer, ViewerError
from balancebot.viz.channel import pack_set_transform
from balancebot.viz.frame import (
    COP_CLASSES,
    cop_class,
    frame_from_tick,
    percent_body_weight,
    person_pose,
    pose_segments,
)
from balancebot.viz.viewer import segment_T

ARM_Q = np.array([0.0, -1.2, 1.6, -1.9, -1.57, 0.0])
Q = np.concatenate([base_q_for_handle([0.35, -0.2], ARM_Q), ARM_Q])
SQUARE = np.array([[-0.05, -0.1], [0.2, -0.1], [0.2, 0.1], [-0.05, 0.1]])


def tick_result(
    cop_x: float, state: DzState = DzState.STABLE, segments_W: np.ndarray | None = None
) -> TickResult:
    """A tick with the CoP at ``cop_x`` [m], a 20 N push, the reference ahead of the hand and
    a suit sample with ``segments_W``."""
    T_handle = T_W_base(Q[:3])
    T_handle[:3, 3] = (0.35, -0.2, 1.0)
    T_ref = T_handle.copy()
    T_ref[0, 3] += 0.05
    balance = BalanceState(
        t=0.0, cop_W=np.array([cop_x, 0.0]), support_W=SQUARE * 1.2, dz_W=SQUARE,
        state=state, distance_out_m=cop_x - 0.2, edge_W=None, fresh=True,
    )  # fmt: skip
    setpoint = Setpoint(T_ref, np.eye(3), np.ones(6), np.ones(6), np.zeros(6))
    wrench = np.array([20.0, 0.0, -5.0, 0.0, 0.0, 0.0])
    target = Target(T_handle, np.zeros(6))
    sample = HumanSample(
        0.0, 0, np.zeros(3), np.eye(4), np.eye(4), hand_W=T_handle[:3, 3], segments_W=segments_W
    )
    return TickResult(
        np.zeros(9), balance, setpoint, target, wrench, T_handle, "run", "", np.zeros(3),
        sample_W=sample,
    )  # fmt: skip


@pytest.fixture
def viewer() -> Viewer:
    with Viewer(rate_hz=30.0) as v:
        yield v


@pytest.fixture(scope="module")
def person() -> Person:
    vs = draw_population(0)[0]
    client = BulletClient(pb.DIRECT)
    yield Person(client, vs.profile, vs.person, 0.001, np.random.default_rng(0))
    client.disconnect()


@pytest.fixture(scope="module")
def skeleton_W(person: Person) -> np.ndarray:
    """The simulated person's 23 segments, as a suit would stream them."""
    return pose_segments(person_pose(person))


def test_publishes_without_a_browser_and_fast(viewer: Viewer, skeleton_W: np.ndarray) -> None:
    assert viewer.web_url.startswith("http")
    publish_s = []
    for k, state in enumerate([DzState.STABLE, DzState.BORDER, DzState.OUTSIDE] * 5):
        frame = frame_from_tick(tick_result(0.01 * k, state), Q, 70.0, skeleton_W)
        t0 = time.perf_counter()
        assert viewer.publish(frame)
        publish_s.append(time.perf_counter() - t0)
    assert not viewer.failure
    assert np.median(publish_s) < 0.01  # s; ≈ 1 ms measured


def test_update_is_decimated_and_cheap_per_tick(viewer: Viewer, skeleton_W: np.ndarray) -> None:
    """500 Hz ticks over 1 s of loop time, each with a suit sample: at most 30 + 1 publishes;
    the amortised cost per tick stays a small part of the 2 ms tick (the printed figure is
    the benchmark)."""
    callback = viewer.callback(70.0)
    tick = tick_result(0.0, segments_W=skeleton_W)
    t_end = time.perf_counter() + 1.0
    for k in range(500):
        callback(k * 0.002, tick, RobotState(k * 0.002, Q, np.zeros(9)))
        time.sleep(max(0.0, t_end - 1.0 + 0.002 * k - time.perf_counter()))  # real time
    cost = viewer.cost
    assert cost.calls == 500 and 20 <= cost.publishes <= 31
    assert cost.per_call_us < 500.0
    print(f"viewer cost: {cost.as_dict()}")


def frame() -> object:
    return frame_from_tick(tick_result(0.0), Q, 70.0)


def test_a_new_session_restarts_the_loop_time(viewer: Viewer) -> None:
    assert viewer.update(5.0, frame)
    time.sleep(viewer.period_s)
    assert viewer.update(0.0, frame)  # the next session's first tick
    assert not viewer.update(0.001, frame)


def test_person_pose_matches_the_simulation(person: Person) -> None:
    pose = person_pose(person)
    hand, _ = person.hand_W()
    assert pose.hand_P == pytest.approx(hand, abs=1e-9)
    assert pose.ankle_P[2] == pytest.approx(person.body.ankle_height_m)


def test_the_simulated_person_is_drawn_in_the_suit_s_layout(person: Person) -> None:
    """Hand, elbow and shoulder where the simulation has them; head above the shoulders,
    feet on either side of the ankle, knees between feet and pelvis."""
    pose = person_pose(person)
    points = pose_segments(pose)
    assert points[Segment.RIGHT_HAND - 1] == pytest.approx(pose.hand_P)
    assert points[Segment.RIGHT_FOREARM - 1] == pytest.approx(pose.elbow_P)
    assert points[Segment.RIGHT_UPPER_ARM - 1] == pytest.approx(pose.shoulder_P)
    z = points[:, 2]
    assert z[Segment.HEAD - 1] > z[Segment.RIGHT_UPPER_ARM - 1] > z[Segment.PELVIS - 1]
    assert z[Segment.PELVIS - 1] > z[Segment.LEFT_LOWER_LEG - 1] > z[Segment.LEFT_FOOT - 1]
    assert points[Segment.LEFT_FOOT - 1][1] > 0 > points[Segment.RIGHT_FOOT - 1][1]
    assert z[Segment.LEFT_FOOT - 1] == pytest.approx(person.body.ankle_height_m)


def test_the_cop_class_reads_mode_before_the_dz_state() -> None:
    names = [COP_CLASSES[cop_class(mode, state)] for mode, state in (
        ("run", 0), ("run", 1), ("run", 2), ("hold", 0), ("register", 2), ("stop", 2))]  # fmt: skip
    assert names == ["inside", "outside", "outside", "hold", "hold", "stop"]


def test_the_force_is_scaled_in_percent_of_body_weight() -> None:
    assert percent_body_weight(np.array([30.0, 0.0, -40.0]), 50.0) == pytest.approx(
        100 * 50.0 / (50.0 * 9.81), rel=1e-3
    )


def test_segment_transform_maps_the_unit_cylinder() -> None:
    a, b = np.array([0.1, 0.2, 0.3]), np.array([0.4, -0.1, 0.9])
    T = segment_T(a, b)
    assert T[:3, :3] @ [0.0, 0.5, 0.0] + T[:3, 3] == pytest.approx(b)
    assert T[:3, :3] @ [0.0, -0.5, 0.0] + T[:3, 3] == pytest.approx(a)
    assert np.linalg.det(T[:3, :3]) == pytest.approx(np.linalg.norm(b - a))


def test_no_server_at_the_address_is_a_clear_error() -> None:
    with pytest.raises(ViewerError, match="no meshcat server answers at tcp://127.0.0.1:9"):
        Viewer(zmq_url="tcp://127.0.0.1:9", timeout_s=0.2)


def test_server_that_cannot_start_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    def fail(**_: object) -> None:
        raise RuntimeError("the meshcat server process exited prematurely with exit code 1")

    monkeypatch.setattr(meshcat.visualizer, "start_zmq_server_as_subprocess", fail)
    with pytest.raises(ViewerError, match="cannot start the meshcat server: the meshcat"):
        Viewer()


def test_a_server_that_stops_turns_the_viewer_off() -> None:
    viewer = Viewer(timeout_s=0.2)
    pid = viewer.server_pid
    assert pid is not None
    os.kill(pid, signal.SIGKILL)
    with contextlib.suppress(ChildProcessError):
        os.waitpid(pid, 0)  # reap it (it is this process's child)
    assert viewer.update(0.0, frame)  # queued: nobody can tell yet
    time.sleep(0.3)
    assert not viewer.update(1.0, frame)
    assert "meshcat server has not answered for 0.2 s" in viewer.failure
    assert not viewer.update(2.0, frame)  # off: no further attempt
    viewer.close()


def test_fast_set_transform_packing_is_meshcat_s() -> None:
    T = segment_T(np.array([0.1, -0.2, 0.3]), np.array([1.0, 0.5, -0.25]))
    for path in ("/meshcat/a", "/meshcat/balancebot/robot/shoulder_lift/" + "x" * 300):
        command = SetTransform(T, MeshcatPath(tuple(path.strip("/").split("/"))))
        assert pack_set_transform(path, T) == umsgpack.packb(command.lower())
