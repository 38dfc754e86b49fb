"""A kinematic stand-in for the robot: integrates the commanded joint velocities.

Used by ``run --dry-run`` and the control-tick benchmark, so everything but the motors is
rehearsed. The velocity is applied for one period: q ← q + q̇·dt, clipped to the joint limits.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from balancebot.core.interfaces import RobotState


class KinematicRobot:
    def __init__(
        self,
        q0: np.ndarray,
        dt: float,
        q_min: np.ndarray,
        q_max: np.ndarray,
        now: Callable[[], float] | None = None,
    ):
        self.q = np.array(q0, dtype=float)
        self.qd = np.zeros_like(self.q)
        self.dt = dt
        self.q_min, self.q_max = np.asarray(q_min), np.asarray(q_max)
        self._now = now or (lambda: 0.0)
        self.stopped = False

    def read(self) -> RobotState:
        return RobotState(t=self._now(), q=self.q.copy(), qd=self.qd.copy())

    def command(self, qdot: np.ndarray) -> None:
        self.qd = np.asarray(qdot, dtype=float).copy()
        self.q = np.clip(self.q + self.qd * self.dt, self.q_min, self.q_max)

    def stop(self) -> None:
        self.qd[:] = 0.0
        self.stopped = True
