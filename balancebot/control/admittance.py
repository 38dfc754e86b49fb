"""6-DoF admittance in the world frame W (docs/method.md#admittance).

    M ẍ_d + D ẋ_d + K (x_d − x_ref) = λ_h + λ_extra,   M = H diag(m_p) Hᵀ (same for D, K),
    H = diag(R_WP, R_WP),

with ``x_d`` the desired handle pose, the orientation error the rotation vector
``log(R_d R_refᵀ)`` in W and ``ẋ_d = [v; ω]`` in W. In principal coordinates
``y = Hᵀ (x_d − x_ref)`` the six axes decouple into ``m ÿ + d ẏ + k y = f``; each tick advances
every axis exactly, with the wrench held over the tick (zero-order hold), so the step response is
the closed-form mass–spring–damper at the sample instants for any dt. For the rotational axes the
error rate is taken as ω: exact for a rotation about a fixed axis, and with K = 0; otherwise the
neglected log-map Jacobian is a small-error approximation. ``Target.T_W_d`` is read-only.

Bumpless switching (``fade``): while the loop crossfades from one setpoint to another (into and
out of a hold), the force of the setpoint being left,
``F_o = −K_o (x_d − x_o) − D_o ẋ_d + F_o,extra`` (and its floor), is added with its weight w,
explicitly (held over the tick), and the new setpoint's stiffness, damping and force field are
scaled by 1 − w: the rendered spring–damper is ``(1 − w)·new + w·old``, continuous in w.
Explicit is stable here: ``d·dt/m`` and ``ω·dt`` of the profile's hold and wall stay far below
1 at the control rate.

No wind-up (``bounds``): x_d accelerates at most at ``acceleration_m_s2`` (the robot follows it
without overshoot), and after each step it is kept where the robot can follow, around the
measured handle r: height ``z_min ≤ z_d ≤ z_max``, horizontal reach from the arm base
``‖(x_d − a)_xy‖ ≤ reach``, and last a ball ``‖x_d − r‖ ≤ tracking`` (and a rotation within
``tracking_rad`` of the handle's); the velocity component along a clamped direction is zeroed
when it points outward, so a robot that cannot follow never stores the difference to release it
later. ``Target.clamped`` tells the loop, which holds on a persistent clamp.

An optional unilateral floor (``Setpoint.floor_z_W``, the HWA wall) acts on the admittance state
along p3 = z: while ``z_d`` is below the floor and the floor force would push up, the floor's
stiffness and damping join the z axis for that tick and are integrated exactly too (implicitly),
so a stiff floor is stable at any dt.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio

from balancebot.core.interfaces import Setpoint, Target
from balancebot.core.types import FloatArray

_SMALL_PHASE = 1e-6  # |r| below which sinh(r)/r, sin(r)/r use their series
_SMALL_DAMPING = 1e-4  # d·dt/m below which the k = 0 gain uses its series
_SMALL_STIFFNESS = 1e-9  # k·dt²/m below which the k = 0 gain is exact to that order


def axis_zoh_gains(m: float, d: float, k: float, dt: float) -> tuple[float, float]:
    """Gains ``(α1, γ1)`` of the exact one-tick step of one axis ``m ÿ + d ẏ + k y = f``.

    With ``a = k/m``, ``b = d/m``, ``g = (f − k y)/m`` and f constant over the tick:
    ``Δy = α1 ẏ + γ1 g`` and ``Δẏ = α1 (g − b ẏ) − a γ1 ẏ``. ``α1`` is the velocity impulse
    response at dt, ``γ1`` its integral; both stay exact through k = 0 and critical damping.

    A free mass (d = k = 0) over dt = 0.5 s: ``Δy = ẏ·dt + g·dt²/2``:

    >>> axis_zoh_gains(2.0, 0.0, 0.0, 0.5)
    (0.5, 0.125)
    """
    if m <= 0.0 or d < 0.0 or k < 0.0:
        raise ValueError(f"admittance needs m > 0, d ≥ 0, k ≥ 0; got m={m}, d={d}, k={k}")
    a = k / m
    beta = 0.5 * d / m
    q = (beta**2 - a) * dt**2  # > 0 over-damped, 0 critical, < 0 under-damped
    r = math.sqrt(abs(q))
    over = q >= 0.0
    cos_like = math.cosh(r) if over else math.cos(r)
    sin_like = math.sinh(r) if over else math.sin(r)
    sinc_like = sin_like / r if r > _SMALL_PHASE else 1.0 + q / 6.0
    decay = math.exp(-beta * dt)
    alpha1 = decay * dt * sinc_like
    if a * dt**2 > _SMALL_STIFFNESS:
        alpha0 = decay * (cos_like + beta * dt * sinc_like)
        return alpha1, (1.0 - alpha0) / a
    x = 2.0 * beta * dt
    if x > _SMALL_DAMPING:
        return alpha1, dt**2 * (x + math.expm1(-x)) / x**2
    return alpha1, dt**2 * (0.5 - x / 6.0 + x**2 / 24.0)


def zoh_gains(
    m: FloatArray, d: FloatArray, k: FloatArray, dt: float
) -> tuple[FloatArray, FloatArray]:
    """:func:`axis_zoh_gains` of every axis: arrays ``(α1, γ1)`` for arrays m, d, k."""
    gains = [
        axis_zoh_gains(*axis, dt) for axis in zip(m.tolist(), d.tolist(), k.tolist(), strict=True)
    ]
    alpha1, gamma1 = np.array(gains, dtype=float).reshape(-1, 2).T
    return alpha1, gamma1


def _axis_update(m: float, d: float, k: float, dt: float) -> tuple[tuple[float, ...], ...]:
    """Rows ``(Δy, ẏ')`` of one axis' step as gains on ``(y, ẏ, f)``."""
    alpha1, gamma1 = axis_zoh_gains(m, d, k, dt)
    a, b = k / m, d / m
    return (
        (-a * gamma1, alpha1, gamma1 / m),
        (-a * alpha1, 1.0 - b * alpha1 - a * gamma1, alpha1 / m),
    )


@dataclass(frozen=True)
class Bounds:
    """Where x_d may be (module doc): metres in W, radians."""

    tracking_m: float  # largest ‖x_d − r‖
    tracking_rad: float  # largest rotation between x_d and the handle
    z_min_m: float  # handle height range above the floor
    z_max_m: float
    reach_m: float  # largest horizontal distance of the handle from the arm base
    acceleration_m_s2: float  # largest ‖ẍ_d‖: the robot can follow it (base bound)


@dataclass(frozen=True)
class Measured:
    """What the bounds refer to this tick: the measured handle pose and the arm base (W)."""

    T_W_handle: FloatArray  # (4, 4)
    arm_base_xy_W: FloatArray  # (2,) m


class Admittance:
    """Admittance state ``x_d``, ``ẋ_d`` in W, advanced by ``step`` every dt [s]."""

    def __init__(self, dt: float, bounds: Bounds | None = None):
        if dt <= 0.0:
            raise ValueError(f"dt must be > 0, got {dt}")
        self.dt = dt
        self.bounds = bounds
        self.spring_force_W = np.zeros(3)  # the setpoints' springs and fields, last step [N, W]
        self._T_W_d: FloatArray | None = None
        # rows: position error, rotation error, v, ω (the state's twist), f, τ; all in W
        self._stack = np.zeros((6, 3))
        self._T_template = np.eye(4)
        self._gains_key: tuple[bytes, bytes, bytes] | None = None
        self._gains = np.zeros((12, 18))
        self._axis_gains = self._gains.reshape(2, 6, 3, 6)  # view: [r, i, c, i] = axis i's gains
        self._axis_params: list[tuple[float, float, float] | None] = [None] * 6  # (m, d, k)

    @property
    def T_W_d(self) -> FloatArray:
        """The state's pose x_d (4, 4), read-only."""
        if self._T_W_d is None:
            raise RuntimeError("Admittance.T_W_d before reset()")
        return self._T_W_d

    def reset(self, T_W_handle: FloatArray) -> None:
        """Bumpless start: x_d = the measured handle pose, ẋ_d = 0."""
        self._T_W_d = np.array(T_W_handle, dtype=float)
        self._stack[2:4] = 0.0

    def step(
        self,
        wrench_W: FloatArray,
        setpoint: Setpoint,
        measured: Measured | None = None,
        fade: tuple[Setpoint, float] | None = None,
    ) -> Target:
        """Advance one tick under the human wrench ``[f (N); τ (N·m)]`` in W about the handle.

        ``measured`` applies the bounds (when configured); ``fade = (old setpoint, w)`` blends
        in the setpoint being left with weight w ∈ [0, 1] (module doc).
        """
        T_W_d = self._T_W_d
        if T_W_d is None:
            raise RuntimeError("Admittance.step() before reset()")
        R_WP = setpoint.R_WP
        T_W_ref = setpoint.T_W_ref
        stack = self._stack
        np.subtract(T_W_d[:3, 3], T_W_ref[:3, 3], out=stack[0])
        if any(setpoint.k_p.tolist()[3:]):  # the rotation error only acts through a spring
            stack[1] = pinocchio.log3(T_W_d[:3, :3].dot(T_W_ref[:3, :3].T))
        else:
            stack[1] = 0.0
        stack[4:6] = wrench_W.reshape(2, 3)
        d_p, k_p, keep = setpoint.d_p, setpoint.k_p, 1.0
        spring = _spring_translation(setpoint, stack[0])
        if fade is not None:
            old, weight = fade
            keep = 1.0 - weight
            d_p, k_p = keep * d_p, keep * k_p
            stack[4:6] += weight * self._explicit_force(old).reshape(2, 3)
            old_error = T_W_d[:3, 3] - old.T_W_ref[:3, 3]
            spring = keep * spring + weight * _spring_translation(old, old_error)
        self.spring_force_W = spring
        if setpoint.wrench_extra_W is not None:
            stack[4:6] += keep * setpoint.wrench_extra_W.reshape(2, 3)
        principal = stack.dot(R_WP)  # rows y (6), ẏ (6), f (6) along p1 p2 p3
        if self._floor_in_contact(setpoint):
            d_p, k_p = d_p.copy(), k_p.copy()
            d_p[2] += keep * setpoint.floor_damping
            k_p[2] += keep * setpoint.floor_stiffness
            principal[4, 2] += (
                keep * setpoint.floor_stiffness * (setpoint.floor_z_W - T_W_ref[2, 3])
            )
        update = self._gains_for(setpoint.m_p, d_p, k_p).dot(principal.ravel())  # Δy, ẏ'
        world = update.reshape(4, 3).dot(R_WP.T)  # rows Δp, Δθ, v, ω in W
        T_W_next = self._T_template.copy()
        T_W_next[:3, :3] = pinocchio.exp3(world[1]).dot(T_W_d[:3, :3])
        T_W_next[:3, 3] = T_W_d[:3, 3] + world[0]
        if self.bounds is not None:
            self._limit_acceleration(T_W_next, world[2], self.bounds.acceleration_m_s2)
        stack[2:4] = world[2:4]
        clamped = False
        if self.bounds is not None and measured is not None:
            clamped = self._clamp(T_W_next, measured, self.bounds)
        T_W_next.flags.writeable = False  # shared with the returned Target
        self._T_W_d = T_W_next
        return Target(T_W_d=T_W_next, twist_W=stack[2:4].ravel(), clamped=clamped)

    def _explicit_force(self, setpoint: Setpoint) -> FloatArray:
        """(6,) wrench of ``setpoint``'s spring–damper (and floor, field) at the current state:
        ``−H (K Hᵀ e + D Hᵀ ẋ_d) + F_extra``, e = x_d − x_ref, in W."""
        T_W_d, R = self.T_W_d, setpoint.R_WP
        error = np.empty((2, 3))
        error[0] = T_W_d[:3, 3] - setpoint.T_W_ref[:3, 3]
        error[1] = pinocchio.log3(T_W_d[:3, :3].dot(setpoint.T_W_ref[:3, :3].T))
        y, ydot = error.dot(R).ravel(), self._stack[2:4].dot(R).ravel()
        force_P = -(setpoint.k_p * y + setpoint.d_p * ydot)
        wrench: FloatArray = force_P.reshape(2, 3).dot(R.T).ravel()
        if setpoint.floor_z_W is not None:
            depth = setpoint.floor_z_W - T_W_d[2, 3]
            push = setpoint.floor_stiffness * depth - setpoint.floor_damping * self._stack[2, 2]
            if depth > 0.0 and push > 0.0:
                wrench[2] += push
        if setpoint.wrench_extra_W is not None:
            wrench += setpoint.wrench_extra_W
        return wrench

    def _limit_acceleration(self, T_W_next: FloatArray, v_next: FloatArray, a_max: float) -> None:
        """Keep ``‖ẍ_d‖ ≤ a_max`` [m/s²] over the tick (translation): what the robot can follow.
        The velocity change is scaled into ``a_max·dt``; the position then advances by the
        trapezoid of the old and new velocity."""
        v_old = self._stack[2]
        dv = v_next - v_old
        norm = math.sqrt(sum(d * d for d in dv.tolist()))
        if norm <= a_max * self.dt:
            return
        v_next[:] = v_old + dv * (a_max * self.dt / norm)
        T_W_next[:3, 3] = self.T_W_d[:3, 3] + 0.5 * self.dt * (v_old + v_next)

    def _clamp(self, T_W_next: FloatArray, measured: Measured, bounds: Bounds) -> bool:
        """Keep x_d inside the bounds (module doc); True when any bound acted."""
        p, v = T_W_next[:3, 3], self._stack[2]
        clamped = _clamp_ball(p[:2], v[:2], measured.arm_base_xy_W, bounds.reach_m)
        clamped |= _clamp_ball(p, v, measured.T_W_handle[:3, 3], bounds.tracking_m)
        if p[2] < bounds.z_min_m:  # the height bounds last: they hold whatever the handle does
            p[2], v[2], clamped = bounds.z_min_m, max(v[2], 0.0), True
        elif p[2] > bounds.z_max_m:
            p[2], v[2], clamped = bounds.z_max_m, min(v[2], 0.0), True
        R_handle = measured.T_W_handle[:3, :3]
        error = pinocchio.log3(T_W_next[:3, :3].dot(R_handle.T))
        if _clamp_ball(error, self._stack[3], np.zeros(3), bounds.tracking_rad):
            T_W_next[:3, :3] = pinocchio.exp3(error).dot(R_handle)
            clamped = True
        return clamped

    def _floor_in_contact(self, setpoint: Setpoint) -> bool:
        """True when z_d is below the floor and K_w (z_th − z_d) − D_w ż_d > 0."""
        if setpoint.floor_z_W is None:
            return False
        if abs(setpoint.R_WP[2, 2] - 1.0) > 1e-9:
            raise ValueError("a floor needs the principal axis p3 = z (R_WP[:, 2] = [0, 0, 1])")
        depth = setpoint.floor_z_W - float(self.T_W_d[2, 3])
        push = setpoint.floor_stiffness * depth - setpoint.floor_damping * float(self._stack[2, 2])
        return depth > 0.0 and push > 0.0

    def _gains_for(self, m_p: FloatArray, d_p: FloatArray, k_p: FloatArray) -> FloatArray:
        """(12, 18) map (y, ẏ, f) → (Δy, ẏ'), block-diagonal per axis: entry ``[6 r + i, 6 c + i]``
        is axis i's gain from input c (y, ẏ, f) to output r.

        Cached; only the axes whose parameters changed are recomputed (one during a stiffness ramp).
        """
        key = (m_p.tobytes(), d_p.tobytes(), k_p.tobytes())
        if key != self._gains_key:
            for i, axis in enumerate(zip(m_p.tolist(), d_p.tolist(), k_p.tolist(), strict=True)):
                if axis != self._axis_params[i]:
                    self._axis_gains[:, i, :, i] = _axis_update(*axis, self.dt)
                    self._axis_params[i] = axis
            self._gains_key = key
        return self._gains


def _clamp_ball(p: FloatArray, v: FloatArray, centre: FloatArray, radius: float) -> bool:
    """Project p (in place) into the ball; zero v's outward radial component. True if it acted."""
    offset = [a - c for a, c in zip(p.tolist(), centre.tolist(), strict=True)]
    distance = math.sqrt(sum(o * o for o in offset))
    if distance <= radius:
        return False
    normal = np.array(offset) / distance
    p[:] = centre + radius * normal
    outward = v.dot(normal)
    if outward > 0.0:
        v -= outward * normal
    return True


def _spring_translation(setpoint: Setpoint, error_W: FloatArray) -> FloatArray:
    """(3,) the setpoint's spring and field force [N, W] at the position error
    ``e = x_d − x_ref``: ``−R diag(k) Rᵀ e + F_extra`` (no damping, no floor). On floats: a
    numpy product releases the GIL, which a busy thread then holds (dry runs)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = setpoint.R_WP.tolist()
    ex, ey, ez = error_W.tolist()
    k1, k2, k3 = setpoint.k_p.tolist()[:3]
    y1 = k1 * (r00 * ex + r10 * ey + r20 * ez)
    y2 = k2 * (r01 * ex + r11 * ey + r21 * ez)
    y3 = k3 * (r02 * ex + r12 * ey + r22 * ez)
    fx = -(r00 * y1 + r01 * y2 + r02 * y3)
    fy = -(r10 * y1 + r11 * y2 + r12 * y3)
    fz = -(r20 * y1 + r21 * y2 + r22 * y3)
    if setpoint.wrench_extra_W is not None:
        ex_, ey_, ez_ = setpoint.wrench_extra_W.tolist()[:3]
        fx, fy, fz = fx + ex_, fy + ey_, fz + ez_
    return np.array((fx, fy, fz))
