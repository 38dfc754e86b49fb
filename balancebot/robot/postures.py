"""Arm postures found by the robot's kinematics: the handle at a given height."""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares

from balancebot.core.types import FloatArray
from balancebot.robot.model import T_B_handle


def arm_q_for_height(z_B: float, arm_q0: FloatArray) -> FloatArray:
    """Arm posture near ``arm_q0`` whose handle is ``z_B`` [m] above the base floor, at the
    same forward reach and tool orientation: shoulder_lift and elbow move, wrist_1 takes
    their sum back so the tool keeps its pitch."""
    q0 = np.asarray(arm_q0, dtype=float)
    x0 = T_B_handle(q0)[0, 3]

    def posture(d: FloatArray) -> FloatArray:
        q = q0.copy()
        q[1] += d[0]
        q[2] += d[1]
        q[3] -= d[0] + d[1]
        return q

    def residual(d: FloatArray) -> FloatArray:
        p = T_B_handle(posture(d))[:3, 3]
        return np.array([p[2] - z_B, p[0] - x0])

    sol = least_squares(residual, np.zeros(2), bounds=([-1.5, -1.5], [1.5, 1.5]))
    if np.max(np.abs(sol.fun)) > 1e-4:
        raise ValueError(f"the arm cannot put the handle at {z_B:.3f} m")
    return posture(sol.x)
