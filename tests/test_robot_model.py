"""Kairos URDF: generated file, PlaCo/PyBullet/DH agreement, masses, scene placement."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import placo
import pybullet as pb
import pytest

from balancebot.core.profiles import load_robot
from balancebot.robot import model as rm
from balancebot.robot.urdf import build_urdf

# Independent statement of the UR16e standard DH rows (docs/protocols.md#ur16e-model).
DH_A = (0.0, -0.4784, -0.36, 0.0, 0.0, 0.0)
DH_D = (0.1807, 0.0, 0.0, 0.17415, 0.11985, 0.11655)
DH_ALPHA = (np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0)


def direct_dh(arm_q: np.ndarray) -> np.ndarray:
    """Flange in UR frame 0: Π Rz(θ) Tz(d) Tx(a) Rx(α)."""
    T = np.eye(4)
    for theta, a, d, alpha in zip(arm_q, DH_A, DH_D, DH_ALPHA, strict=True):
        Rz = np.eye(4)
        Rz[:2, :2] = [[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]]
        Tza = np.eye(4)
        Tza[:3, 3] = (a, 0.0, d)
        Rx = np.eye(4)
        Rx[1:3, 1:3] = [[np.cos(alpha), -np.sin(alpha)], [np.sin(alpha), np.cos(alpha)]]
        T = T @ Rz @ Tza @ Rx
    return T


def rotation_angle(R_a: np.ndarray, R_b: np.ndarray) -> float:
    cos = (np.trace(R_a.T @ R_b) - 1.0) / 2.0
    return float(np.arccos(np.clip(cos, -1.0, 1.0)))


def random_q(rng: np.random.Generator) -> np.ndarray:
    base = np.r_[rng.uniform(-3, 3, 2), rng.uniform(-2 * np.pi, 2 * np.pi)]
    limits = np.array([link.q_limit for link in rm.UR16E])
    return np.r_[base, rng.uniform(-limits, limits)]


@pytest.fixture(scope="module")
def placo_robot() -> placo.RobotWrapper:
    return placo.RobotWrapper(str(rm.URDF_PATH), placo.Flags.ignore_collisions)


@pytest.fixture(scope="module")
def bullet():
    cid = pb.connect(pb.DIRECT)
    body = pb.loadURDF(
        str(rm.URDF_PATH),
        useFixedBase=True,
        flags=pb.URDF_USE_INERTIA_FROM_FILE,
        physicsClientId=cid,
    )
    joints = {}
    links = {}
    for j in range(pb.getNumJoints(body, physicsClientId=cid)):
        info = pb.getJointInfo(body, j, physicsClientId=cid)
        joints[info[1].decode()] = j
        links[info[12].decode()] = j
    yield cid, body, joints, links
    pb.disconnect(cid)


def placo_fk(robot: placo.RobotWrapper, q: np.ndarray, frame: str) -> np.ndarray:
    for name, value in zip(rm.JOINT_NAMES, q, strict=True):
        robot.set_joint(name, float(value))
    robot.update_kinematics()
    return robot.get_T_world_frame(frame)


def test_committed_urdf_is_the_generated_one():
    assert rm.URDF_PATH.read_text(encoding="utf-8") == build_urdf()


def test_joints_limits_and_masses():
    root = ET.fromstring(build_urdf())
    movable = [j for j in root.iter("joint") if j.get("type") != "fixed"]
    assert tuple(j.get("name") for j in movable) == rm.JOINT_NAMES
    assert [j.get("type") for j in movable[:3]] == ["prismatic", "prismatic", "revolute"]
    limit = {j.get("name"): j.find("limit").attrib for j in movable}
    assert float(limit["base_x"]["velocity"]) == 1.5
    assert float(limit["base_yaw"]["velocity"]) == 3.0
    assert float(limit["base_yaw"]["upper"]) == pytest.approx(2 * np.pi)
    speeds = [float(limit[n]["velocity"]) for n in rm.ARM_JOINTS]
    efforts = [float(limit[n]["effort"]) for n in rm.ARM_JOINTS]
    uppers = [float(limit[n]["upper"]) for n in rm.ARM_JOINTS]
    assert speeds == [2.094, 2.094, 3.142, 3.142, 3.142, 3.142]
    assert efforts == [330, 330, 150, 54, 54, 54]
    assert uppers == pytest.approx([2 * np.pi, 2 * np.pi, np.pi, 2 * np.pi, 2 * np.pi, 2 * np.pi])
    mass = {
        link.get("name"): float(link.find("inertial/mass").get("value"))
        for link in root.iter("link")
        if link.find("inertial") is not None
    }
    assert [mass[n] for n in rm.ARM_LINKS] == [7.369, 10.45, 4.321, 2.18, 2.033, 0.907]
    assert mass["base_link"] == 125.0
    assert mass["ft_sensor"] == 0.3
    assert mass["handle"] == 0.6


def test_placo_and_pybullet_fk_agree(placo_robot, bullet):
    cid, body, joints, links = bullet
    rng = np.random.default_rng(7)
    for _ in range(40):
        q = random_q(rng)
        for name, value in zip(rm.JOINT_NAMES, q, strict=True):
            pb.resetJointState(body, joints[name], float(value), physicsClientId=cid)
        for frame in ("ft_sensor", "handle"):
            T = placo_fk(placo_robot, q, frame)
            state = pb.getLinkState(
                body, links[frame], computeForwardKinematics=1, physicsClientId=cid
            )
            R_bullet = np.array(pb.getMatrixFromQuaternion(state[5])).reshape(3, 3)
            assert np.linalg.norm(T[:3, 3] - state[4]) < 1e-6
            assert rotation_angle(T[:3, :3], R_bullet) < 1e-6


def test_pybullet_masses_match_the_file(bullet):
    cid, body, _, links = bullet
    assert pb.getDynamicsInfo(body, links["handle"], physicsClientId=cid)[0] == pytest.approx(0.6)
    assert pb.getDynamicsInfo(body, links["base_link"], physicsClientId=cid)[0] == 125.0


def test_urdf_chain_matches_direct_dh(placo_robot):
    rng = np.random.default_rng(3)
    for _ in range(40):
        q = random_q(rng)
        T_W_A = rm.T_W_base(q[:3]) @ rm.T_B_A
        T_expected = T_W_A @ direct_dh(q[3:])
        T_W_S = placo_fk(placo_robot, q, "ft_sensor")
        T_W_flange = T_W_S @ np.linalg.inv(rm.T_FLANGE_S)
        assert np.abs(T_W_flange - T_expected).max() < 1e-9
        assert np.allclose(rm.T_A_flange(q[3:]), direct_dh(q[3:]), atol=1e-12)


def test_handle_is_beyond_the_sensor_along_the_flange_axis(placo_robot):
    q = random_q(np.random.default_rng(0))
    T_S_H = np.linalg.inv(placo_fk(placo_robot, q, "ft_sensor")) @ placo_fk(
        placo_robot, q, "handle"
    )
    assert np.allclose(T_S_H[:3, :3], np.eye(3), atol=1e-12)
    assert np.allclose(T_S_H[:3, 3], (0.0, 0.0, rm.HANDLE_GRIP_S), atol=1e-12)
    assert 0.08 <= rm.HANDLE_GRIP_S <= 0.1


def test_preferred_posture_puts_the_handle_in_front_at_waist_height():
    arm_q = np.array(load_robot().ik.preferred_arm_q)
    p_A = (np.linalg.inv(rm.T_B_A) @ rm.T_B_handle(arm_q))[:3, 3]
    T_B_H = rm.T_B_handle(arm_q)
    assert 0.5 <= np.hypot(p_A[0], p_A[1]) <= 0.7
    assert T_B_H[0, 3] > rm.BASE_SIZE_M[0] / 2  # beyond the front of the base
    assert T_B_H[2, 3] == pytest.approx(1.0, abs=0.05)
    assert T_B_H[:3, 2] @ (1.0, 0.0, 0.0) > 0.99  # handle axis points forward, at the person
    limits = np.array([link.q_limit for link in rm.UR16E])
    assert np.all(limits - np.abs(arm_q) > 1.0)  # far from the joint limits
    assert 0.8 < abs(arm_q[2]) < np.pi - 0.8  # elbow bent, far from stretched or folded
    assert abs(np.sin(arm_q[4])) > 0.5  # far from the wrist singularity


def test_base_placement_puts_the_handle_where_asked(placo_robot):
    arm_q = np.array(load_robot().ik.preferred_arm_q)
    base_q = rm.base_q_for_handle(np.array([0.3, 0.05]), arm_q)
    assert base_q[2] == np.pi
    assert 0.9 <= base_q[0] <= 1.1
    T_W_H = placo_fk(placo_robot, np.r_[base_q, arm_q], "handle")
    assert np.allclose(T_W_H[:2, 3], (0.3, 0.05), atol=1e-9)
    assert T_W_H[2, 3] == pytest.approx(rm.T_B_handle(arm_q)[2, 3], abs=1e-9)
