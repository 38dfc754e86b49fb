"""The PyBullet plant: robot + person, the four loop roles, the grip, the F/T reading."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from balancebot.core.profiles import DzSection, RobotProfile, SubjectProfile
from balancebot.robot.model import JOINT_NAMES, T_B_handle, T_W_base
from balancebot.sim.plant import PHYSICS_DT_S, Plant
from balancebot.sim.population import VirtualSubject, draw_population

SUBJECT: VirtualSubject = draw_population(0)[2]
ROBOT = RobotProfile()


def _with_dz(vs: VirtualSubject) -> SubjectProfile:
    """The subject with its voluntary zone as DZ (what calibration would find, roughly)."""
    lim = vs.person.limits(vs.profile)
    lo, hi = lim.voluntary_bwd_x_m, lim.voluntary_fwd_x_m
    dz = [(lo, -0.3), (hi, -0.3), (hi, 0.3), (lo, 0.3)]
    return vs.profile.model_copy(update={"dz": DzSection(polygon=dz)})


def _plant(seed: int = 1, quiet: bool = False, **kw) -> Plant:
    person = replace(SUBJECT.person, sway_torque_frac_mgh=0.0) if quiet else SUBJECT.person
    return Plant(ROBOT, _with_dz(SUBJECT), person, seed=seed, **kw)


def _follow(pl: Plant) -> np.ndarray:
    """Joint rates that move the handle with the hand (a stand-in for a transparent robot)."""
    c = pl.client
    q, _ = pl.joint_state_P()
    s = c.getLinkState(pl.robot_id, pl.handle_link, computeForwardKinematics=1)
    R = np.array(c.getMatrixFromQuaternion(s[1])).reshape(3, 3)
    local = R.T @ (np.array(s[4]) - np.array(s[0]))
    zeros = [0.0] * 9
    lin, ang = c.calculateJacobian(pl.robot_id, pl.handle_link, local.tolist(), q, zeros, zeros)
    hand, hand_vel = pl.person.hand_W()
    twist = np.concatenate(
        (np.array(hand_vel) + 20.0 * (np.array(hand) - np.array(s[4])), np.zeros(3))
    )
    return np.linalg.lstsq(np.vstack((lin, ang)), twist, rcond=None)[0]


def _run(pl: Plant, seconds: float, policy) -> None:
    """Joint rates from ``policy`` applied in the plant's world P (the base's rates in P)."""
    for _ in range(round(seconds / pl.control_dt)):
        pl.set_qdot_target([float(v) for v in policy(pl)])
        pl.clock.wait()


def _names(pl: Plant) -> list[str]:
    return [e.name for e in pl.events]


def test_the_handle_starts_in_the_hand_in_front_of_the_person() -> None:
    pl = _plant()
    hand, _ = pl.person.hand_W()
    q_P, _ = pl.joint_state_P()
    handle = (T_W_base(np.array(q_P[:3])) @ T_B_handle(np.array(q_P[3:])))[:3, 3]  # in P
    np.testing.assert_allclose(handle, hand, atol=1e-4)
    assert q_P[2] == pytest.approx(np.pi)  # facing the person
    assert q_P[0] > 0.3  # the base stands in front of the person
    state = pl.robot.read()  # the base in its odometry frame: its start pose
    assert state.q.shape == (9,)
    np.testing.assert_allclose(state.q[:3], 0.0, atol=1e-12)
    np.testing.assert_allclose(state.q[3:], q_P[3:])
    assert 0.5 * SUBJECT.profile.height < hand[2] < 0.7 * SUBJECT.profile.height
    assert 1.3 < pl.person.elbow_rad < 1.9  # elbow bent ~100°
    assert pl.substeps * PHYSICS_DT_S == pytest.approx(ROBOT.control.dt)


def test_relaxed_hand_reads_the_handle_weight() -> None:
    pl = _plant(quiet=True, ft_noise=(0.0, 0.0))
    _run(pl, 0.5, lambda p: np.zeros(9))
    c = pl.client
    s = c.getLinkState(pl.robot_id, pl.sensor_link, computeForwardKinematics=1)
    R_WS = np.array(c.getMatrixFromQuaternion(s[5])).reshape(3, 3)
    weight_W = np.array([0.0, 0.0, -pl.handle_mass * 9.81])
    reading = pl.wrench_source.latest()
    np.testing.assert_allclose(R_WS @ reading.wrench_S[:3], weight_W, atol=0.05)
    pl.release_grip()
    pl.clock.wait()
    np.testing.assert_allclose(R_WS @ pl.wrench_source.latest().wrench_S[:3], weight_W, atol=1e-9)
    assert pl.wrench_source.latest() is None  # one reading per tick


def test_a_hand_pull_shows_in_the_reading_with_the_right_sign() -> None:
    """The robot draws the handle 1 cm away: the hand pulls it back toward the person (−x).
    The reading agrees with PyBullet's own force sensor on the sensor–handle joint."""
    pl = _plant(quiet=True, ft_noise=(0.0, 0.0))
    c = pl.client
    joint = next(
        j
        for j in range(c.getNumJoints(pl.robot_id))
        if c.getJointInfo(pl.robot_id, j)[16] == pl.sensor_link
        and c.getJointInfo(pl.robot_id, j)[12].decode() == "handle"
    )
    c.enableJointForceTorqueSensor(pl.robot_id, joint, True)
    away = np.zeros(9)
    away[0] = 0.05  # base forward, away from the person
    _run(pl, 0.2, lambda p: away)
    _run(pl, 0.6, lambda p: np.zeros(9))
    s = c.getLinkState(pl.robot_id, pl.sensor_link, computeForwardKinematics=1)
    R_WS = np.array(c.getMatrixFromQuaternion(s[5])).reshape(3, 3)
    f_W = R_WS @ pl.wrench_source.latest().wrench_S[:3]
    assert f_W[0] < -2.0  # the hand pulls the handle toward the person
    assert pl.hand_force_W[0] > 2.0  # and the handle pulls the hand forward
    h = c.getLinkState(pl.robot_id, pl.handle_link, computeForwardKinematics=1)
    R_W_hcom = np.array(c.getMatrixFromQuaternion(h[1])).reshape(3, 3)
    sensor_on_handle_W = R_W_hcom @ np.array(c.getJointState(pl.robot_id, joint)[2][:3])
    np.testing.assert_allclose(f_W, -sensor_on_handle_W, atol=0.3)


@pytest.mark.parametrize("direction", [1, -1])
def test_a_handle_held_still_holds_the_person_who_then_pushes_back(direction: int) -> None:
    """Follow the hand until the loss of balance, then hold the handle still (zero joint
    rates): the fall is arrested, the person waits, pushes or pulls, and is back."""
    pl = _plant()
    pl.behaviour.start_trial(direction, 0.0)
    lim = pl.person.limits
    limit = lim.voluntary_fwd_x_m if direction > 0 else lim.voluntary_bwd_x_m

    def policy(p: Plant) -> np.ndarray:
        exited, back = "exit" in _names(p), "resume" in _names(p)
        return _follow(p) if not exited or back else np.zeros(9)

    _run(pl, 20.0, policy)
    t = {e.name: e.t for e in pl.events}
    assert _names(pl)[:4] == ["exit", "arrest", "push", "resume"]
    assert pl.behaviour.outcome == "recovered"
    assert t.get("step", math.inf) > t["resume"] + 1.0  # no fall again at once
    assert direction * (pl.person.com_xz()[0] - limit) < 0.0


def test_without_help_the_person_steps() -> None:
    pl = _plant()
    pl.behaviour.start_trial(1, 0.0)

    def policy(p: Plant) -> np.ndarray:
        if "exit" in _names(p) and p.grip_held:
            p.release_grip()
        return np.zeros(9) if not p.grip_held else _follow(p)

    _run(pl, 6.0, policy)
    t = {e.name: e.t for e in pl.events}
    assert "step" in t and 0.0 < t["step"] - t["exit"] < 1.5
    assert pl.behaviour.outcome == "stepped"
    assert pl.wrench_source.latest() is not None


def _trace(seed: int) -> tuple[np.ndarray, np.ndarray]:
    pl = _plant(seed=seed)
    pl.behaviour.start_trial(-1, 0.0)
    coms, wrenches = [], []
    cmd = np.zeros(9)
    cmd[4] = 0.05
    for _ in range(400):
        pl.robot.command(cmd)
        pl.clock.wait()
        coms.append(pl.person.com_W())
        wrenches.append(pl.wrench_source.latest().wrench_S)
    return np.array(coms), np.array(wrenches)


def test_same_seed_same_traces() -> None:
    a, b, c = _trace(5), _trace(5), _trace(6)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0])


def test_mocap_rate_and_latency() -> None:
    latency = 0.03
    pl = _plant(mocap_rate_hz=240.0, mocap_latency_s=latency)
    pl.behaviour.start_trial(1, 0.0)
    truth: dict[int, np.ndarray] = {0: pl.person.com_W()}
    samples = []
    for _ in range(1500):  # 3 s
        pl.set_qdot_target(_follow(pl).tolist())
        pl.clock.wait()
        truth[round(pl.t / PHYSICS_DT_S)] = pl.person.com_W()
        s = pl.mocap.latest()
        if s is not None:
            now = pl.clock.now()
            assert s.t - 1e-9 <= now < s.t + pl.control_dt - 1e-9  # delivered on arrival
            samples.append(s)
    counters = [s.counter for s in samples]
    assert counters == sorted(counters)
    span = samples[-1].t - samples[0].t
    assert (counters[-1] - counters[0]) / span == pytest.approx(240.0, rel=0.01)
    assert len(samples) >= 0.9 * 240 * 3  # nearly every sample reaches the loop
    matched = 0
    for s in samples:
        k = round((s.t - latency) / PHYSICS_DT_S)
        if k in truth:  # state on the tick grid: the sample shows it `latency` late
            np.testing.assert_allclose(s.com_W, truth[k], atol=1e-12)
            matched += 1
    assert matched > 100
    assert s.T_W_foot_left[1, 3] > 0 > s.T_W_foot_right[1, 3]
    assert s.elbow_rad == pytest.approx(pl.person.elbow_rad, abs=0.05)


def test_robot_rates_are_limited_and_stop_decelerates() -> None:
    pl = _plant()
    fast = np.zeros(9)
    fast[0], fast[5] = 5.0, 9.0  # beyond the base and elbow speed limits
    pl.release_grip()
    speeds = []
    for _ in range(500):
        pl.robot.command(fast)
        pl.clock.wait()
        speeds.append(pl.robot.read().qd.copy())
    speeds = np.array(speeds)
    info = {
        pl.client.getJointInfo(pl.robot_id, j)[1].decode(): pl.client.getJointInfo(pl.robot_id, j)
        for j in pl.robot_joints
    }
    assert np.max(speeds[:, 0]) == pytest.approx(info[JOINT_NAMES[0]][11], rel=1e-3)
    assert np.max(speeds[:, 5]) == pytest.approx(info[JOINT_NAMES[5]][11], rel=1e-3)
    ramp = np.diff(speeds[:, 0]) / pl.control_dt
    assert np.max(ramp) <= ROBOT.limits.base_acceleration * 1.01
    pl.robot.stop()
    for _ in range(600):
        pl.clock.wait()
    assert np.max(np.abs(pl.robot.read().qd)) < 1e-6
    with pytest.raises(ValueError):
        pl.robot.command(np.full(9, np.nan))


def test_the_client_stays_connected_while_stepping() -> None:
    """(Speed is measured by ``balancebot bench --sim``, not here.)"""
    pl = _plant()
    pl.behaviour.start_trial(1, 0.0)
    _run(pl, 1.0, lambda p: np.zeros(9))
    assert pl.client.getConnectionInfo()["isConnected"]
    pl.close()
    assert not pl.client.getConnectionInfo()["isConnected"]


def test_three_worlds_mocap_in_its_world_base_in_its_odometry() -> None:
    """MVN reports in M (placed in P by mocap_world_P), the base in its odometry frame O (its
    start pose in P); base rates commanded in O move the base along O's axes."""
    yaw = 2.0
    pl = _plant(quiet=True, mocap_world_P=(1.0, -0.5, math.cos(yaw), math.sin(yaw)))
    samples = []
    for _ in range(50):
        pl.clock.wait()
        samples.append(pl.mocap.latest())
    sample = [s for s in samples if s is not None][-1]
    com_P = pl.person.com_W()
    c, s = math.cos(yaw), math.sin(yaw)
    expected_M = np.array(((c, s), (-s, c))) @ (com_P[:2] - (1.0, -0.5))
    np.testing.assert_allclose(sample.com_W[:2], expected_M, atol=5e-3)  # the CoM barely moves
    forward_O = np.zeros(9)
    forward_O[0] = 0.1  # the base's own forward: toward the person (−x of P)
    q0_P, _ = pl.joint_state_P()
    for _ in range(250):
        pl.robot.command(forward_O)
        pl.clock.wait()
    q1_P, _ = pl.joint_state_P()
    state = pl.robot.read()
    assert q1_P[0] - q0_P[0] < -0.03 and abs(q1_P[1] - q0_P[1]) < 1e-3
    assert state.q[0] > 0.03 and abs(state.q[1]) < 1e-3 and abs(state.q[2]) < 1e-9
