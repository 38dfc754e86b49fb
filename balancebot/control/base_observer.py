"""Base pose for the IK's feedback that does not close through delayed odometry.

The base's odometry reaches the loop through rosbridge with a delay τ the loop cannot measure
(no shared clock). Closing the IK's pose feedback (gain k = ik.clik_gain) through it leaves a
delay margin of ``π/(2k)`` (31 ms at 50 1/s), a plausible rosbridge delay. Instead the base
pose used for the kinematics is the commanded motion integrated, corrected slowly toward the
odometry (a complementary filter, time constant T = ik.base_odometry_tau_s):

    q̂ ← q̂ + dt·u + (dt/T)·(q_odom − q̂),

u the base rates commanded last tick (W). The fast loop closes over q̂, which has no delay; the
slow correction is a first-order loop of gain 1/T whose delay margin is ``π·T/2`` (0.79 s at
T = 0.5 s); a steady base velocity v with odometry delay τ leaves an estimate offset of v·τ,
which the correction removes as the base stops. A jump of the odometry larger than
``BASE_RESYNC_M`` (a relocalisation) resets q̂ to it. Yaw differences wrap to (−π, π].
"""

from __future__ import annotations

import math

import numpy as np

from balancebot.core.types import FloatArray
from balancebot.robot.model import BASE

BASE_RESYNC_M = 0.25  # m (or rad) between estimate and odometry beyond which q̂ is reset


class BaseObserver:
    """``q̂`` (3,) of the base (x [m], y [m], yaw [rad]) in W; see the module doc."""

    def __init__(self, dt: float, tau_s: float):
        self._dt, self._gain = dt, min(1.0, dt / tau_s)
        self._q: list[float] | None = None
        self._u = [0.0, 0.0, 0.0]

    def reset(self, q_odom: FloatArray) -> None:
        self._q = np.asarray(q_odom[:3], dtype=float).tolist()
        self._u = [0.0, 0.0, 0.0]

    def commanded(self, qdot: FloatArray) -> None:
        """The base rates (ẋ, ẏ, ψ̇) sent this tick (W); they move q̂ at the next update."""
        self._u = qdot[BASE].tolist()

    def update(self, q_odom: FloatArray) -> FloatArray:
        """``q̂`` after this tick's odometry (3,)."""
        odom = q_odom[BASE].tolist()
        if self._q is None:
            self.reset(np.array(odom))
            return np.array(odom)
        dt, gain = self._dt, self._gain
        predicted = [q + dt * u for q, u in zip(self._q, self._u, strict=True)]
        error = [o - p for o, p in zip(odom, predicted, strict=True)]
        error[2] = math.remainder(error[2], 2.0 * math.pi)
        if max(map(abs, error)) > BASE_RESYNC_M:
            self._q = odom
        else:
            self._q = [p + gain * e for p, e in zip(predicted, error, strict=True)]
        return np.array(self._q)
