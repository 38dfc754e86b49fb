"""The robot's joints as one record: names and order of a joint vector, its base and arm slices,
and each joint's limits; :meth:`JointSet.within` lays a robot profile's limits over them.

A joint vector is base x [m], y [m], yaw [rad] in W, then the arm joints [rad]; the limits are
position [m, rad], speed [m/s, rad/s], acceleration [m/s², rad/s²] (inf where none is given) and
effort [N, N·m], each an array in that order. The Kairos record is
:data:`balancebot.robot.model.ROBOT_JOINTS`, built from the data that writes the URDF.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from balancebot.core.errors import ProfileError
from balancebot.core.profiles import RobotProfile


@dataclass(frozen=True, eq=False)
class JointSet:
    """Joint names in vector order, the base (x, y, yaw) and arm slices, and the limits."""

    names: tuple[str, ...]
    base: slice
    arm: slice
    q_min: np.ndarray
    q_max: np.ndarray
    qd_max: np.ndarray
    qdd_max: np.ndarray
    effort_max: np.ndarray

    def __post_init__(self) -> None:
        for field in ("q_min", "q_max", "qd_max", "qdd_max", "effort_max"):
            values = np.array(getattr(self, field), dtype=float)
            if values.shape != (self.n,):
                raise ValueError(f"{field} needs {self.n} values, got shape {values.shape}")
            values.flags.writeable = False
            object.__setattr__(self, field, values)

    @property
    def n(self) -> int:
        """Number of joints: the length of a joint vector."""
        return len(self.names)

    def within(self, profile: RobotProfile) -> JointSet:
        """These joints with the speed and acceleration limits of ``profile.limits``:
        ``base_speed`` (x and y), ``base_yaw_rate``, the arm's limits × ``joint_speed_scale``,
        ``base_acceleration`` (x and y), ``base_yaw_acceleration`` and ``arm_acceleration``.

        The profile may only tighten a limit of these joints, never loosen it: a
        :class:`ProfileError` names the field that would.
        """
        limits = profile.limits
        x, y, yaw = range(self.base.start, self.base.stop)
        limited = {"qd_max": self.qd_max.copy(), "qdd_max": self.qdd_max.copy()}
        requests = (
            ("base_speed", "qd_max", [x, y], limits.base_speed),
            ("base_yaw_rate", "qd_max", [yaw], limits.base_yaw_rate),
            (
                "joint_speed_scale",
                "qd_max",
                self.arm,
                self.qd_max[self.arm] * limits.joint_speed_scale,
            ),
            ("base_acceleration", "qdd_max", [x, y], limits.base_acceleration),
            ("base_yaw_acceleration", "qdd_max", [yaw], limits.base_yaw_acceleration),
            ("arm_acceleration", "qdd_max", self.arm, limits.arm_acceleration),
        )
        for field, kind, joints, value in requests:
            hardware = getattr(self, kind)[joints]
            if np.any(value > hardware):
                names = ", ".join(np.array(self.names)[joints])
                raise ProfileError(
                    f"robot profile {profile.name!r}",
                    f"limits.{field}",
                    f"{getattr(limits, field):g} exceeds the limit of {names} "
                    f"({', '.join(f'{h:g}' for h in hardware)}): a profile may only tighten it",
                )
            limited[kind][joints] = value
        return dataclasses.replace(self, qd_max=limited["qd_max"], qdd_max=limited["qdd_max"])
