"""The Kairos URDF written from the robot's model (:mod:`balancebot.robot.model`): links with
their inertias and shapes, joints with the limits of ``ROBOT_JOINTS``. Deterministic: the
committed ``models/kairos.urdf`` is exactly :func:`build_urdf`; ``python -m
balancebot.robot.urdf [PATH]`` rewrites it."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from balancebot.robot.model import (
    ARM_BASE_MASS_KG,
    ARM_JOINTS,
    ARM_LINKS,
    BASE_CLEARANCE_M,
    BASE_MASS_KG,
    BASE_SIZE_M,
    CARRIAGE_MASS_KG,
    HANDLE_GRIP_S,
    HANDLE_LENGTH_M,
    HANDLE_MASS_KG,
    HANDLE_RADIUS_M,
    ROBOT_JOINTS,
    SENSOR_MASS_KG,
    SENSOR_RADIUS_M,
    SENSOR_THICKNESS_M,
    T_B_A,
    T_FLANGE_S,
    T_S_HANDLE,
    UR16E,
    URDF_PATH,
    DhLink,
    dh_transform,
    translation,
)


def _fmt(values: np.ndarray | tuple[float, ...]) -> str:
    return " ".join(f"{float(v):.12g}" for v in values)


def _rpy(R: np.ndarray) -> np.ndarray:
    """URDF roll-pitch-yaw of ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (roll = 0 at gimbal lock)."""
    pitch = np.arcsin(np.clip(-R[2, 0], -1.0, 1.0))
    if np.hypot(R[2, 1], R[2, 2]) < 1e-9:
        rpy = np.array([0.0, pitch, np.arctan2(-R[0, 1], R[1, 1])])
    else:
        rpy = np.array([np.arctan2(R[2, 1], R[2, 2]), pitch, np.arctan2(R[1, 0], R[0, 0])])
    rpy[np.abs(rpy) < 1e-15] = 0.0
    return rpy


def _origin(T: np.ndarray) -> str:
    rpy = _rpy(T[:3, :3])
    return f'<origin xyz="{_fmt(T[:3, 3])}" rpy="{_fmt(rpy)}"/>'


def _inertial(mass: float, T_link_com: np.ndarray, inertia: np.ndarray) -> str:
    """Inertial block with the tensor diagonalised (PyBullet reads only the diagonal)."""
    principal, axes = np.linalg.eigh(inertia)
    if np.linalg.det(axes) < 0:
        axes[:, 0] = -axes[:, 0]
    T = T_link_com.copy()
    T[:3, :3] = T_link_com[:3, :3] @ axes
    ixx, iyy, izz = principal
    return (
        f'<inertial>{_origin(T)}<mass value="{mass:.12g}"/>'
        f'<inertia ixx="{ixx:.12g}" ixy="0" ixz="0" iyy="{iyy:.12g}" iyz="0" izz="{izz:.12g}"/>'
        "</inertial>"
    )


def _shape(T: np.ndarray, geometry: str) -> str:
    return (
        f"<visual>{_origin(T)}<geometry>{geometry}</geometry></visual>"
        f"<collision>{_origin(T)}<geometry>{geometry}</geometry></collision>"
    )


def _cylinder(radius: float, length: float) -> str:
    return f'<cylinder radius="{radius:.12g}" length="{length:.12g}"/>'


def _cylinder_inertia(mass: float, radius: float, length: float) -> np.ndarray:
    """Solid cylinder along z about its centre [kg·m²]."""
    side = mass * (3 * radius**2 + length**2) / 12
    return np.diag([side, side, mass * radius**2 / 2])


def _box_inertia(mass: float, size: tuple[float, float, float]) -> np.ndarray:
    x, y, z = size
    return np.diag([y * y + z * z, x * x + z * z, x * x + y * y]) * mass / 12


def _segment_shape(link: DhLink) -> str:
    """Cylinder from the joint to the next joint origin ``(a, 0, d)`` in the link frame."""
    shapes = _shape(translation(0.0, 0.0, 0.0), _cylinder(link.radius, 2 * link.radius))
    if link.d != 0.0:
        shapes += _shape(translation(0.0, 0.0, link.d / 2), _cylinder(link.radius, abs(link.d)))
    if link.a != 0.0:
        T = translation(link.a / 2, 0.0, link.d) @ rot_y(np.pi / 2)
        shapes += _shape(T, _cylinder(0.8 * link.radius, abs(link.a)))
    return shapes


def rot_y(angle: float) -> np.ndarray:
    """4×4 pose of a rotation by ``angle`` [rad] about y."""
    T = np.eye(4)
    c, s = np.cos(angle), np.sin(angle)
    T[:3, :3] = [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
    return T


def _link(name: str, body: str = "") -> str:
    return f'  <link name="{name}">{body}</link>\n'


def _joint(
    name: str,
    kind: str,
    parent: str,
    child: str,
    T_parent_joint: np.ndarray,
    axis: str = "",
    limit: tuple[float, float, float, float] | None = None,
) -> str:
    """URDF joint; ``limit`` = (lower, upper, effort, velocity)."""
    text = f'  <joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
    text += _origin(T_parent_joint)
    if axis:
        text += f'<axis xyz="{axis}"/>'
    if limit is not None:
        lo, hi, effort, velocity = limit
        text += (
            f'<limit lower="{lo:.12g}" upper="{hi:.12g}" effort="{effort:.12g}" '
            f'velocity="{velocity:.12g}"/>'
        )
    return text + "</joint>\n"


def _limit(name: str) -> tuple[float, float, float, float]:
    """(lower, upper, effort, velocity) of joint ``name`` from :data:`ROBOT_JOINTS`."""
    j, r = ROBOT_JOINTS.names.index(name), ROBOT_JOINTS
    return float(r.q_min[j]), float(r.q_max[j]), float(r.effort_max[j]), float(r.qd_max[j])


def _base_urdf() -> str:
    identity = np.eye(4)
    carriage = _inertial(CARRIAGE_MASS_KG, identity, np.eye(3) * 1e-4)
    box_T = translation(0.0, 0.0, BASE_CLEARANCE_M + BASE_SIZE_M[2] / 2)
    box = f'<box size="{_fmt(BASE_SIZE_M)}"/>'
    arm_base = _inertial(
        ARM_BASE_MASS_KG,
        translation(0, 0, 0.019),
        _cylinder_inertia(ARM_BASE_MASS_KG, 0.075, 0.038),
    )
    return (
        _link("world")
        + _joint("base_x", "prismatic", "world", "base_x_link", identity, "1 0 0", _limit("base_x"))
        + _link("base_x_link", carriage)
        + _joint(
            "base_y", "prismatic", "base_x_link", "base_y_link", identity, "0 1 0", _limit("base_y")
        )
        + _link("base_y_link", carriage)
        + _joint(
            "base_yaw",
            "revolute",
            "base_y_link",
            "base_link",
            identity,
            "0 0 1",
            _limit("base_yaw"),
        )  # fmt: skip
        + _link(
            "base_link",
            _inertial(BASE_MASS_KG, box_T, _box_inertia(BASE_MASS_KG, BASE_SIZE_M))
            + _shape(box_T, box),
        )
        + _joint("arm_mount", "fixed", "base_link", "arm_base", T_B_A)
        + _link("arm_base", arm_base + _shape(translation(0, 0, 0.019), _cylinder(0.075, 0.038)))
    )


def _arm_urdf() -> tuple[str, str, np.ndarray]:
    """Arm joints and links; returns the text, the last link and its flange transform."""
    text = ""
    parent, T_parent_joint = "arm_base", np.eye(4)
    for name, link_name, link in zip(ARM_JOINTS, ARM_LINKS, UR16E, strict=True):
        text += _joint(name, "revolute", parent, link_name, T_parent_joint, "0 0 1", _limit(name))
        F = dh_transform(link, 0.0)  # link frame → DH frame i
        ixx, iyy, izz, ixy, ixz, iyz = link.inertia
        inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        T_com = F @ translation(*link.com)
        text += _link(link_name, _inertial(link.mass, T_com, inertia) + _segment_shape(link))
        parent, T_parent_joint = link_name, F
    return text, parent, T_parent_joint


def _tool_urdf(parent: str, T_parent_flange: np.ndarray) -> str:
    sensor_T = translation(0.0, 0.0, -SENSOR_THICKNESS_M / 2)
    sensor_I = _cylinder_inertia(SENSOR_MASS_KG, SENSOR_RADIUS_M, SENSOR_THICKNESS_M)
    handle_T = translation(0.0, 0.0, HANDLE_LENGTH_M / 2 - HANDLE_GRIP_S)
    handle_I = _cylinder_inertia(HANDLE_MASS_KG, HANDLE_RADIUS_M, HANDLE_LENGTH_M)
    return (
        _joint("flange_ft", "fixed", parent, "ft_sensor", T_parent_flange @ T_FLANGE_S)
        + _link(
            "ft_sensor",
            _inertial(SENSOR_MASS_KG, sensor_T, sensor_I)
            + _shape(sensor_T, _cylinder(SENSOR_RADIUS_M, SENSOR_THICKNESS_M)),
        )
        + _joint("ft_handle", "fixed", "ft_sensor", "handle", T_S_HANDLE)
        + _link(
            "handle",
            _inertial(HANDLE_MASS_KG, handle_T, handle_I)
            + _shape(handle_T, _cylinder(HANDLE_RADIUS_M, HANDLE_LENGTH_M)),
        )
    )


def build_urdf() -> str:
    """The Kairos URDF text (deterministic: the committed file is exactly this)."""
    arm, last_link, T_last_flange = _arm_urdf()
    return (
        '<?xml version="1.0"?>\n'
        "<!-- Generated by balancebot.robot.urdf: do not edit by hand. -->\n"
        '<robot name="kairos">\n'
        + _base_urdf()
        + arm
        + _tool_urdf(last_link, T_last_flange)
        + "</robot>\n"
    )


def write_urdf(path: Path = URDF_PATH) -> Path:
    """Write :func:`build_urdf` to ``path`` (creating its folder)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(build_urdf(), encoding="utf-8")
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description="Regenerate the Kairos URDF.")
    parser.add_argument("path", nargs="?", type=Path, default=URDF_PATH)
    print(write_urdf(parser.parse_args().path))


if __name__ == "__main__":
    main()
