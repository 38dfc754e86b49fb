"""RB-KAIROS-style mobile manipulator: a SummitBase and a URArm behind the Robot protocol.

q (9) = base x [m], y [m], yaw [rad] from odometry (odom frame = world W), then the 6 arm joints
[rad]; qd likewise, with the base rates (ẋ, ẏ, ψ̇) expressed in W.
"""

from __future__ import annotations

import math

import numpy as np

from balancebot.core.closing import Closing
from balancebot.core.errors import DriverError
from balancebot.core.interfaces import Clock, RobotState
from balancebot.drivers.base import SummitBase
from balancebot.drivers.ur import URArm
from balancebot.robot.model import ARM, BASE, N_JOINTS


def base_twist_from_world_rates(rates_W: np.ndarray, yaw_rad: float) -> np.ndarray:
    """(ẋ, ẏ, ψ̇) in W -> base-frame twist (vx, vy, wz): the planar velocity rotated by −ψ."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    xd, yd, yawd = rates_W
    return np.array([c * xd + s * yd, -s * xd + c * yd, yawd])


def world_rates_from_base_twist(twist_B: np.ndarray, yaw_rad: float) -> np.ndarray:
    """Base-frame twist (vx, vy, wz) -> (ẋ, ẏ, ψ̇) in W: the planar velocity rotated by ψ."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    vx, vy, wz = twist_B
    return np.array([c * vx - s * vy, s * vx + c * vy, wz])


class KairosRobot(Closing):
    """The Robot protocol over one base and one arm; ``stop()`` stops both, even if one fails."""

    def __init__(self, arm: URArm, base: SummitBase, clock: Clock):
        self._arm, self._base, self._clock = arm, base, clock

    def read(self) -> RobotState:
        odometry = self._base.odometry()
        q_arm, qd_arm = self._arm.read()
        q = np.concatenate([[odometry.x_m, odometry.y_m, odometry.yaw_rad], q_arm])
        rates_W = world_rates_from_base_twist(odometry.twist_B, odometry.yaw_rad)
        return RobotState(t=self._clock.now(), q=q, qd=np.concatenate([rates_W, qd_arm]))

    def command(self, qdot: np.ndarray) -> None:
        """qdot (9): base (ẋ, ẏ, ψ̇) in W [m/s, rad/s] and 6 arm joint rates [rad/s]."""
        qdot = np.asarray(qdot, dtype=float)
        if qdot.shape != (N_JOINTS,) or not np.all(np.isfinite(qdot)):
            raise DriverError(f"refusing joint rates {qdot!r}: need {N_JOINTS} finite values")
        twist_B = base_twist_from_world_rates(qdot[BASE], self._base.odometry().yaw_rad)
        self._base.command(*twist_B)
        self._arm.command(qdot[ARM])

    def stop(self) -> None:
        """Zero base twist, then the arm's speedStop/stopScript; first failure re-raised after."""
        errors = []
        for part in (self._base, self._arm):
            try:
                part.stop()
            except Exception as err:
                errors.append(err)
        if errors:
            raise DriverError(f"stopping the robot failed: {errors[0]}") from errors[0]

    def close(self) -> None:
        """Stop, then close both connections; safe to call more than once."""
        try:
            self.stop()
        finally:
            try:
                self._base.close()
            finally:
                self._arm.close()
