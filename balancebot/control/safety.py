"""Safety filter: the last stage before the motors, independent of the IK
(docs/method.md#safety-filter).

Joint velocity command q̇ (9): base ẋ, ẏ [m/s] and ψ̇ [rad/s] in W, then the 6 arm rates [rad/s].
Each tick, from the previous output ``u⁻``:

1. a non-finite request latches a controlled stop (counted in ``nonfinite_count``);
2. speed: the request is scaled by one factor ``s ≤ 1`` so that ``|q̇_i| ≤ qd_max_i`` (arm:
   UR16e limits × limits.joint_speed_scale), ``‖(ẋ, ẏ)‖ ≤ limits.base_speed`` and
   ``|ψ̇| ≤ limits.base_yaw_rate`` (the robot's limits as the profile tightens them:
   ``ROBOT_JOINTS.within``) — one factor keeps the direction of motion;
3. rate: the change ``Δ = q̇ − u⁻`` is scaled by one factor so that ``|Δ_i| ≤ dt·a_i`` (arm:
   limits.arm_acceleration), ``‖Δ(ẋ, ẏ)‖ ≤ dt·limits.base_acceleration`` and
   ``|Δψ̇| ≤ dt·limits.base_yaw_acceleration``.

4. position: with the measured q, each joint moving toward a position limit at distance d
   (less ``LIMIT_MARGIN``) is slowed to the speed from which it can still brake at its
   acceleration bound before the limit (``≈ sqrt(2·a_i·d)``, in its discrete form), in normal
   running and during a controlled stop alike, so no joint coasts past its limit while
   decelerating (the synchronised ramp may then leave the hand's path: the limit comes first).

Controlled stop (``begin_stop``): from the output ``u₀`` at that instant every channel ramps
linearly to zero, all reaching it together at ``T = max(safety.stop_time_s, max_i |u₀_i|/a_i)``
(T = 0 from rest): within the stop time whenever the acceleration limits allow it, never
decelerating faster than them (a synchronised ramp keeps the hand on its path). The output then
stays zero until ``reset``.
"""

from __future__ import annotations

import math
import operator

import numpy as np

from balancebot.core.profiles import RobotProfile
from balancebot.core.types import FloatArray
from balancebot.robot.model import N_JOINTS, ROBOT_JOINTS

_EPS = 1e-12
LIMIT_MARGIN = 0.01  # m or rad kept from every position limit while braking


class SafetyFilter:
    """Speed and acceleration caps, NaN rejection and the controlled stop; see the module doc."""

    def __init__(self, profile: RobotProfile):
        joints = ROBOT_JOINTS.within(profile)
        self.qd_max = joints.qd_max
        self.qdd_max = joints.qdd_max
        self.q_max = joints.q_max  # ± the joints' position limits
        self._qd_max = self.qd_max.tolist()
        self._rate_dt, self._rate = 0.0, [0.0] * N_JOINTS  # dt [s], dt·qdd_max of the last filter
        self.stop_time_s = profile.safety.stop_time_s
        self.nonfinite_count = 0
        self._u = np.zeros(N_JOINTS)
        self._stop_u0: FloatArray | None = None
        self._stop_T = 0.0
        self._stop_elapsed = 0.0

    @property
    def command(self) -> FloatArray:
        """The last output q̇ (9)."""
        return self._u.copy()

    @property
    def stopping(self) -> bool:
        """A controlled stop is ramping down (not yet at rest)."""
        return self._stop_u0 is not None and not self.stopped

    @property
    def stopped(self) -> bool:
        """A controlled stop has brought the command to zero; only ``reset`` resumes."""
        return self._stop_u0 is not None and self._stop_elapsed >= self._stop_T - _EPS

    def begin_stop(self) -> None:
        """Start the controlled stop from the current output (no effect if already stopping)."""
        if self._stop_u0 is not None:
            return
        self._stop_u0 = self._u.copy()
        ramp = np.abs(self._u)
        ramp[0] = ramp[1] = math.hypot(self._u[0], self._u[1])
        moving = bool(ramp.any())
        self._stop_T = max(self.stop_time_s, float(np.max(ramp / self.qdd_max))) if moving else 0.0
        self._stop_elapsed = 0.0

    def reset(self, qd: FloatArray | None = None) -> None:
        """Leave the stop; the rate limit continues from ``qd`` (measured, default rest)."""
        self._stop_u0 = None
        self._u = np.zeros(N_JOINTS) if qd is None else np.array(qd, dtype=float)

    def filter(self, qdot: FloatArray, dt: float, q: FloatArray | None = None) -> FloatArray:
        """The command to send this tick (9), for the requested ``qdot`` over ``dt`` [s]; with
        the measured joint positions ``q`` (9) every joint brakes before its limit."""
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"safety filter needs a positive tick, got dt = {dt}")
        request = np.asarray(qdot, dtype=float)
        if request.shape != (N_JOINTS,):
            raise ValueError(f"qdot must have {N_JOINTS} entries, got shape {request.shape}")
        values = request.tolist()
        if not all(map(math.isfinite, values)):
            self.nonfinite_count += 1
            self.begin_stop()
        if self._stop_u0 is not None:
            self._stop_elapsed += dt
            if self.stopped:
                self._u = np.zeros(N_JOINTS)
            else:
                self._u = self._stop_u0 * (1.0 - self._stop_elapsed / self._stop_T)
                if q is not None:
                    self._u = np.array(self._brake(self._u.tolist(), q, dt))
            return self._u.copy()
        # on plain floats: scale into the speed caps, then the change into the rate caps
        scale = self._scale(values, self._qd_max)
        if scale < 1.0:
            values = [v * scale for v in values]
        previous = self._u.tolist()
        delta = list(map(operator.sub, values, previous))
        scale = self._scale(delta, self._rate_bounds(dt))
        if scale < 1.0:
            values = [u + d * scale for u, d in zip(previous, delta, strict=True)]
        if q is not None:
            values = self._brake(values, q, dt)
        self._u = np.array(values)
        return self._u.copy()

    def _brake(self, values: list[float], q: FloatArray, dt: float) -> list[float]:
        """Each rate toward a limit at most the speed that still stops within d = distance −
        LIMIT_MARGIN in steps of a·dt: ``a·dt·(sqrt(1/4 + 2d/(a·dt²)) − 1/2)``, the
        discrete form of ``sqrt(2·a·d)`` (step 4)."""
        out = []
        for u, qi, high, a in zip(values, q.tolist(), self.q_max.tolist(), self.qdd_max.tolist(),
                                  strict=True):  # fmt: skip
            d = (high - qi if u > 0.0 else qi + high) - LIMIT_MARGIN
            step = a * dt
            v_max = step * (math.sqrt(0.25 + 2.0 * d / (step * dt)) - 0.5) if d > 0.0 else 0.0
            out.append(u if abs(u) <= v_max else math.copysign(v_max, u))
        return out

    def _rate_bounds(self, dt: float) -> list[float]:
        """``dt·qdd_max`` as floats, kept while dt holds."""
        if dt != self._rate_dt:
            self._rate_dt, self._rate = dt, (dt * self.qdd_max).tolist()
        return self._rate

    @staticmethod
    def _scale(values: list[float], bounds: list[float]) -> float:
        """Largest ``s ≤ 1`` with ``|s·v_i| ≤ bound_i``, the base (x, y) pair taken as a norm
        (``bound[0]``; its components are then within bound too)."""
        ratio = max(map(operator.truediv, map(abs, values), bounds))  # max |v_i| / bound_i
        ratio = max(ratio, math.hypot(values[0], values[1]) / bounds[0])
        return 1.0 if ratio <= 1.0 else 1.0 / ratio
