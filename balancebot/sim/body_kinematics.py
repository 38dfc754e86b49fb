"""The simulated person's sagittal kinematics and statics as functions of the joints.

Frame F = the world W: origin on the floor midway between the ankles, x the way the person
faces, z up, metres. Joint angles (rad): ``lean`` about +y at the ankle (> 0 leans forward),
``shoulder`` and ``elbow`` about −y (> 0 = flexion: the arm swings forward, the elbow bends).
Absolute segment angles from the downward vertical, forward positive:
``β1 = shoulder − lean`` (upper arm), ``β2 = shoulder + elbow − lean`` (forearm + hand).
The feet are fixed; the body is one straight link above the ankle, the holding arm two links.
"""

from __future__ import annotations

import math

import numpy as np

from balancebot.core.anthropometry import DELEVA, SagittalBody, sagittal_body
from balancebot.core.physics import GRAVITY_M_S2 as G
from balancebot.core.profiles import SubjectProfile
from balancebot.sim.person_params import ArmParams

Trig = tuple[float, float, float, float, float, float]  # sin, cos of the lean, β1, β2


def arm_jacobian(
    body: SagittalBody, lean: float, shoulder: float, elbow: float
) -> tuple[float, float, float, float]:
    """∂(hand x, z)/∂(shoulder, elbow) [m/rad] as (j11, j12, j21, j22): row x then z."""
    s1, c1 = math.sin(shoulder - lean), math.cos(shoulder - lean)
    s2, c2 = math.sin(shoulder + elbow - lean), math.cos(shoulder + elbow - lean)
    l1, l2 = body.upper_arm_length_m, body.forearm_length_m
    return l1 * c1 + l2 * c2, l2 * c2, l1 * s1 + l2 * s2, l2 * s2


def pendulum(body: SagittalBody, arm: ArmParams) -> tuple[float, float, float]:
    """(J about the ankle [kg·m²], mass above the ankle [kg], its CoM height [m]) with the
    arm in its posture and the body upright."""
    m1, m2 = body.upper_arm_mass_kg, body.forearm_mass_kg
    b1, b2 = arm.shoulder_rad, arm.shoulder_rad + arm.elbow_rad
    s, l1 = body.shoulder_m, body.upper_arm_length_m
    pts = [
        (body.body_mass_kg, 0.0, body.body_com_m, body.body_inertia_kgm2),
        (m1, body.upper_arm_com_m * math.sin(b1), s - body.upper_arm_com_m * math.cos(b1),
         body.upper_arm_inertia_kgm2),
        (m2, l1 * math.sin(b1) + body.forearm_com_m * math.sin(b2),
         s - l1 * math.cos(b1) - body.forearm_com_m * math.cos(b2), body.forearm_inertia_kgm2),
    ]  # fmt: skip
    mass = sum(p[0] for p in pts)
    inertia = sum(i + m * (x * x + z * z) for m, x, z, i in pts)
    height = math.hypot(sum(m * x for m, x, _, _ in pts), sum(m * z for m, _, z, _ in pts)) / mass
    return inertia, mass, height


def trig(q: list[float]) -> Trig:
    """sin/cos of the lean, β1, β2 for the joint positions ``q`` (lean, shoulder, elbow)."""
    lean, sh, el = q
    b1, b2 = sh - lean, sh + el - lean
    return (
        math.sin(lean),
        math.cos(lean),
        math.sin(b1),
        math.cos(b1),
        math.sin(b2),
        math.cos(b2),
    )


class BodyKinematics:
    """One subject's body (de Leva, core/anthropometry.py) with the holding arm ``arm``: the
    hand and the CoM in F, the lean that puts the CoM where asked, the gravity moments, the
    holding torque and the arm's push. ``trig`` and ``qd`` are the joints' sines/cosines
    (:func:`trig`) and rates (lean, shoulder, elbow) [rad/s]."""

    def __init__(self, subject: SubjectProfile, arm: ArmParams):
        self.body = b = sagittal_body(subject.mass, subject.height, subject.sex)
        self.arm = arm
        self._m1, self._m2 = b.upper_arm_mass_kg, b.forearm_mass_kg
        self._ma, self._mf = b.mass_above_ankle_kg, b.feet_mass_kg
        heel = -subject.heel_offset_frac * subject.foot_length
        self._foot_x = heel + DELEVA[subject.sex]["foot"].com_frac * subject.foot_length
        # M·x_com(θ) = P sin θ + Q cos θ + m_f x_f with the arm in its posture (exact)
        b1, b2 = arm.shoulder_rad, arm.shoulder_rad + arm.elbow_rad
        m1, m2, s, l1 = self._m1, self._m2, b.shoulder_m, b.upper_arm_length_m
        c1, c2 = b.upper_arm_com_m, b.forearm_com_m
        p = b.body_mass_kg * b.body_com_m + (m1 + m2) * s
        p -= m1 * c1 * math.cos(b1) + m2 * (l1 * math.cos(b1) + c2 * math.cos(b2))
        q = m1 * c1 * math.sin(b1) + m2 * (l1 * math.sin(b1) + c2 * math.sin(b2))
        self._ref_r, self._ref_gamma = math.hypot(p, q), math.atan2(q, p)
        # Σ m·x coefficients of sin(lean), sin β1, sin β2 [kg·m] (see moments)
        self._k_lean = b.body_mass_kg * b.body_com_m + (self._m1 + self._m2) * b.shoulder_m
        self._k_upper = self._m1 * b.upper_arm_com_m
        self._k_upper_fore = self._m2 * b.upper_arm_length_m
        self._k_fore = self._m2 * b.forearm_com_m

    @property
    def feet_com_x_m(self) -> float:
        """x of the feet's CoM in F [m]: de Leva's foot CoM along the foot from the heel. The
        whole-body CoM is ``M·x = m_a·x_a + m_f·x_f`` (body.mass_above_ankle_kg, feet_mass_kg)."""
        return self._foot_x

    def lean_reference(self, com_x_m: float, com_vel_m_s: float) -> tuple[float, float]:
        """Lean angle and rate [rad, rad/s] that put the CoM projection at ``com_x_m`` moving at
        ``com_vel_m_s`` (arm in its posture)."""
        b = self.body
        s = (b.mass_kg * com_x_m - self._mf * self._foot_x) / self._ref_r
        angle = math.asin(max(-1.0, min(1.0, s))) - self._ref_gamma
        rate = b.mass_kg * com_vel_m_s / (self._ref_r * math.cos(angle + self._ref_gamma))
        return angle, rate

    def lean_per_com_rad_m(self, lean: float) -> float:
        """∂lean/∂x_com [rad/m] at ``lean`` (arm in its posture): ``M / (R cos(θ + γ))``."""
        return self.body.mass_kg / (self._ref_r * math.cos(lean + self._ref_gamma))

    def moments(self, st: float, s1: float, s2: float) -> tuple[float, float, float]:
        """Σ m·x above the ankle [kg·m], and the arm's gravity moments Σ m·x about the shoulder
        and the elbow (the x of each CoM relative to the joint), from the sines of the lean, β1
        and β2."""
        elbow = self._k_fore * s2
        shoulder = self._k_upper * s1 + self._k_upper_fore * s1 + elbow
        return self._k_lean * st + shoulder, shoulder, elbow

    def holding_torque_Nm(self, lean: float, sh: float, el: float) -> float:
        """Ankle torque on the body about +y [N·m] that holds it still at ``lean`` (arm at
        ``sh``, ``el`` [rad]): ``τ = −g·Σ m·x`` over the links above the ankle."""
        ff, _, _ = self.moments(math.sin(lean), math.sin(sh - lean), math.sin(sh + el - lean))
        return -G * ff

    def hand_W(
        self, trig: Trig, qd: list[float]
    ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """Grip point position [m] and velocity [m/s] in W."""
        b = self.body
        st, ct, s1, c1, s2, c2 = trig
        ld, sd, ed = qd
        d1, d2 = sd - ld, sd + ed - ld
        s, l1, l2 = b.shoulder_m, b.upper_arm_length_m, b.forearm_length_m
        x = s * st + l1 * s1 + l2 * s2
        z = b.ankle_height_m + s * ct - l1 * c1 - l2 * c2
        vx = s * ct * ld + l1 * c1 * d1 + l2 * c2 * d2
        vz = -s * st * ld + l1 * s1 * d1 + l2 * s2 * d2
        return (x, -b.shoulder_y_m, z), (vx, 0.0, vz)

    def com_xz(self, trig: Trig, qd: list[float]) -> tuple[float, float, float, float]:
        """Whole-body CoM (feet included, foot CoM at half the ankle height) in W: x, z [m],
        ẋ, ż [m/s]."""
        b = self.body
        st, ct, s1, c1, s2, c2 = trig
        ld, sd, ed = qd
        d1, d2 = sd - ld, sd + ed - ld
        mb, m1, m2 = b.body_mass_kg * b.body_com_m, self._m1, self._m2
        s, l1, k1, k2 = b.shoulder_m, b.upper_arm_length_m, b.upper_arm_com_m, b.forearm_com_m
        mx, _, _ = self.moments(st, s1, s2)
        mz = mb * ct + m1 * (s * ct - k1 * c1) + m2 * (s * ct - l1 * c1 - k2 * c2)
        vx = mb * ct * ld + m1 * (s * ct * ld + k1 * c1 * d1)
        vx += m2 * (s * ct * ld + l1 * c1 * d1 + k2 * c2 * d2)
        vz = -mb * st * ld + m1 * (-s * st * ld + k1 * s1 * d1)
        vz += m2 * (-s * st * ld + l1 * s1 * d1 + k2 * s2 * d2)
        m = b.mass_kg
        x = (mx + self._mf * self._foot_x) / m
        z = b.ankle_height_m + (mz - 0.5 * self._mf * b.ankle_height_m) / m
        return x, z, vx / m, vz / m

    def push_offsets(self, lean: float, push_rad: float) -> tuple[float, float]:
        """Shoulder and elbow reference offsets [rad] of a push (``push_rad`` < 0) or pull (> 0)
        at the lean ``lean`` [rad].

        The hand point of the posture moves ``−push_rad·l2`` [m] along u ⟂ (ankle → hand),
        u = (z_h, −x_h)/‖·‖ (forward-down): the least hand force for a given moment about the
        ankle. Δq = J⁻¹·Δx with J = ∂hand/∂(shoulder, elbow) at the posture and lean ``lean``.
        """
        if push_rad == 0.0:
            return 0.0, 0.0
        b, a = self.body, self.arm
        s, l1, l2 = b.shoulder_m, b.upper_arm_length_m, b.forearm_length_m
        b1, b2 = a.shoulder_rad - lean, a.shoulder_rad + a.elbow_rad - lean
        x_h = s * math.sin(lean) + l1 * math.sin(b1) + l2 * math.sin(b2)  # from the ankle axis
        z_h = s * math.cos(lean) - l1 * math.cos(b1) - l2 * math.cos(b2)
        d = -push_rad * l2 / math.hypot(x_h, z_h)
        move_x, move_z = d * z_h, -d * x_h
        j11, j12, j21, j22 = arm_jacobian(b, lean, a.shoulder_rad, a.elbow_rad)
        det = j11 * j22 - j12 * j21
        return (j22 * move_x - j12 * move_z) / det, (j11 * move_z - j21 * move_x) / det

    def hand_stiffness_W(self, q: list[float]) -> np.ndarray:
        """Arm stiffness at the hand in the sagittal plane at the joints ``q``,
        ``J⁻ᵀ K_q J⁻¹`` [N/m] (x, z)."""
        lean, sh, el = q
        j = np.array(arm_jacobian(self.body, lean, sh, el)).reshape(2, 2)
        a = self.arm
        k_q = np.diag([a.shoulder_stiffness_Nm_rad, a.elbow_stiffness_Nm_rad])
        j_inv = np.linalg.inv(j)
        return j_inv.T @ k_q @ j_inv
