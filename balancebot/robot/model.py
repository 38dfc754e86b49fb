"""Kairos robot model: one URDF (PlaCo and PyBullet) built from the UR16e DH parameters.

Chain: ``world`` → ``base_x`` (prismatic x) → ``base_y`` (prismatic y) → ``base_yaw`` (revolute z)
→ ``base_link`` (SUMMIT-XL STEEL box) → ``arm_base`` (UR DH frame 0) → six UR16e joints →
``ft_sensor`` (sensor frame S, tool side of the sensor) → ``handle`` (grip point H).

Frames: W world, B = ``base_link`` (on the floor under the base centre, x forward, z up),
A = UR DH frame 0 on top of the base. URDF link i of the arm is DH frame i−1 turned by θ_i
about its z axis, so joint i+1 sits at ``F_i = Tz(d_i) Tx(a_i) Rx(α_i)`` in link i and a CoM
given in DH frame i is ``F_i · c_i`` in link i. Units SI.

The URDF text is written from this data by :mod:`balancebot.robot.urdf` (``python -m
balancebot.robot.urdf`` regenerates the committed ``models/kairos.urdf``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from balancebot.robot.joints import JointSet

URDF_PATH = Path(__file__).resolve().parent / "models" / "kairos.urdf"

BASE_JOINTS = ("base_x", "base_y", "base_yaw")
ARM_JOINTS = ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")
JOINT_NAMES = BASE_JOINTS + ARM_JOINTS
N_JOINTS = len(JOINT_NAMES)
BASE = slice(0, len(BASE_JOINTS))  # base_x, base_y, base_yaw in a joint vector
ARM = slice(len(BASE_JOINTS), N_JOINTS)  # the six arm joints
ARM_LINKS = (
    "shoulder_link",
    "upper_arm_link",
    "forearm_link",
    "wrist_1_link",
    "wrist_2_link",
    "wrist_3_link",
)


@dataclass(frozen=True)
class DhLink:
    """One UR16e link: standard DH row, mass [kg], CoM [m] and inertia at the CoM [kg·m²]
    expressed in DH frame i, joint position limit [rad], speed limit [rad/s], effort [N·m]."""

    a: float
    d: float
    alpha: float
    mass: float
    com: tuple[float, float, float]
    inertia: tuple[float, float, float, float, float, float]  # ixx iyy izz ixy ixz iyz
    q_limit: float
    qd_max: float
    effort: float
    radius: float  # visual/collision cylinder radius [m]


# DH, masses, limits: docs/protocols.md#ur16e-model (UR DH article; UR ROS2 description ur16e
# physical_parameters.yaml and joint_limits.yaml, whose tensors are given in DH-frame axes).
UR16E = (
    DhLink(0.0, 0.1807, np.pi / 2, 7.369, (0.0, -0.016, 0.030),
           (0.03351, 0.03374, 0.02100, 0.00002, -0.00001, 0.00374),
           2 * np.pi, 2.094, 330.0, 0.075),
    DhLink(-0.4784, 0.0, 0.0, 10.45, (0.302, 0.0, 0.160),
           (0.02796, 0.47558, 0.47635, -0.00010, -0.00720, 0.00003),
           2 * np.pi, 2.094, 330.0, 0.075),
    DhLink(-0.36, 0.0, 0.0, 4.321, (0.194, 0.0, 0.065),
           (0.01091, 0.12060, 0.11714, 0.00006, 0.01012, 0.00001),
           np.pi, 3.142, 150.0, 0.06),
    DhLink(0.0, 0.17415, np.pi / 2, 2.18, (0.0, -0.009, 0.011),
           (0.00609, 0.00245, 0.00579, -0.00001, 0.0, 0.00083),
           2 * np.pi, 3.142, 54.0, 0.05),
    DhLink(0.0, 0.11985, -np.pi / 2, 2.033, (0.0, 0.018, 0.012),
           (0.00389, 0.00219, 0.00363, -0.00001, 0.0, -0.00045),
           2 * np.pi, 3.142, 54.0, 0.05),
    DhLink(0.0, 0.11655, 0.0, 0.907, (0.0, 0.0, -0.044),
           (0.00117, 0.00118, 0.00084, 0.0, 0.0, 0.0),
           2 * np.pi, 3.142, 54.0, 0.045),
)  # fmt: skip

# SUMMIT-XL STEEL base (docs/protocols.md#summit-xl-steel-base): box size and mass from the public
# URDF (approximate), speed limits from the base controller config; ground clearance and efforts are
# ours.
BASE_SIZE_M = (0.72, 0.61, 0.40)
BASE_MASS_KG = 125.0
BASE_CLEARANCE_M = 0.02  # box bottom above the floor: no contact with a ground plane
BASE_SPEED_MAX = 1.5  # m/s per axis
BASE_YAW_RATE_MAX = 3.0  # rad/s
BASE_YAW_ACCELERATION_MAX = 3.0  # rad/s², the base controller's angular acceleration limit
BASE_TRAVEL_M = 100.0  # ± position range of base_x, base_y
BASE_FORCE_MAX = 3000.0  # N, base_x / base_y effort (ours)
BASE_TORQUE_MAX = 1000.0  # N·m, base_yaw effort (ours)
CARRIAGE_MASS_KG = 0.01  # base_x / base_y intermediate links: numerical, not physical

# Arm mount: DH frame 0 on the top plate, slightly forward of centre, x pointing backward
# (the UR convention), so shoulder_pan ≈ 0 reaches forward.
ARM_MOUNT_B = (0.10, 0.0, BASE_CLEARANCE_M + BASE_SIZE_M[2])
ARM_MOUNT_YAW = np.pi
# The joints and their hardware limits, from which the URDF's limit tags are written. Position
# limits ± base x, y [m], yaw [rad], the arm joints [rad]; accelerations: the base controller's
# yaw limit only (none sourced for the base's x, y or the arm: inf).
_Q_MAX = np.r_[BASE_TRAVEL_M, BASE_TRAVEL_M, 2 * np.pi, [link.q_limit for link in UR16E]]
ROBOT_JOINTS = JointSet(
    names=JOINT_NAMES,
    base=BASE,
    arm=ARM,
    q_min=-_Q_MAX,
    q_max=_Q_MAX,
    qd_max=np.r_[BASE_SPEED_MAX, BASE_SPEED_MAX, BASE_YAW_RATE_MAX, [k.qd_max for k in UR16E]],
    qdd_max=np.r_[np.inf, np.inf, BASE_YAW_ACCELERATION_MAX, np.full(len(UR16E), np.inf)],
    effort_max=np.r_[BASE_FORCE_MAX, BASE_FORCE_MAX, BASE_TORQUE_MAX, [k.effort for k in UR16E]],
)
ARM_BASE_MASS_KG = 4.0  # UR ROS description value ("might be incorrect")

# Tool: F/T sensor and handle along the flange z axis (handle CoM matches wrench.handle_com_S).
SENSOR_MASS_KG = 0.3
SENSOR_THICKNESS_M = 0.03  # flange → sensor frame S (tool-side face)
SENSOR_RADIUS_M = 0.04
HANDLE_MASS_KG = 0.6
HANDLE_LENGTH_M = 0.12  # cylinder from the sensor face along z_S
HANDLE_RADIUS_M = 0.02
HANDLE_GRIP_S = 0.09  # m, grip point (handle frame) along z_S


def dh_transform(link: DhLink, theta: float) -> np.ndarray:
    """Standard DH: ``T_{i-1,i} = Rz(θ) Tz(d) Tx(a) Rx(α)`` (4×4)."""
    ct, st = np.cos(theta), np.sin(theta)
    ca, sa = np.cos(link.alpha), np.sin(link.alpha)
    return np.array(
        [
            [ct, -st * ca, st * sa, link.a * ct],
            [st, ct * ca, -ct * sa, link.a * st],
            [0.0, sa, ca, link.d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def translation(x: float, y: float, z: float) -> np.ndarray:
    """4×4 pose of a pure translation (x, y, z) [m]."""
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def _yaw(psi: float) -> np.ndarray:
    T = np.eye(4)
    T[:2, :2] = [[np.cos(psi), -np.sin(psi)], [np.sin(psi), np.cos(psi)]]
    return T


T_B_A = translation(*ARM_MOUNT_B) @ _yaw(ARM_MOUNT_YAW)
T_FLANGE_S = translation(0.0, 0.0, SENSOR_THICKNESS_M)
T_S_HANDLE = translation(0.0, 0.0, HANDLE_GRIP_S)


def T_A_flange(arm_q: np.ndarray) -> np.ndarray:
    """UR16e flange in DH frame 0 by the DH product ``Π T_{i-1,i}(q_i)``."""
    T = np.eye(4)
    for link, theta in zip(UR16E, arm_q, strict=True):
        T = T @ dh_transform(link, float(theta))
    return T


def T_B_ft_sensor(arm_q: np.ndarray) -> np.ndarray:
    """Sensor frame S in ``base_link``."""
    return T_B_A @ T_A_flange(arm_q) @ T_FLANGE_S


def T_B_handle(arm_q: np.ndarray) -> np.ndarray:
    """Handle (grip) frame in ``base_link``."""
    return T_B_ft_sensor(arm_q) @ T_S_HANDLE


def T_W_base(base_q: np.ndarray) -> np.ndarray:
    """``base_link`` in W for base_q = (x [m], y [m], yaw [rad])."""
    return translation(base_q[0], base_q[1], 0.0) @ _yaw(base_q[2])


def base_q_for_handle(handle_xy_W: np.ndarray, arm_q: np.ndarray, yaw: float = np.pi) -> np.ndarray:
    """Base (x, y, yaw) that puts the handle at ``handle_xy_W`` [m] with the arm at ``arm_q``.

    ``p_W = p_base + Rz(yaw) p_B`` solved for ``p_base``; the handle height is ``T_B_handle``'s
    z, set by the arm posture alone.
    """
    p_B = T_B_handle(arm_q)[:3, 3]
    xy = np.asarray(handle_xy_W, dtype=float) - _yaw(yaw)[:2, :2] @ p_B[:2]
    return np.array([xy[0], xy[1], yaw])


# --- URDF text -------------------------------------------------------------------------------
