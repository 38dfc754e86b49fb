"""The simulated person in PyBullet: feet fixed, ankle pitch, straight body, shoulder and elbow.

World frame W = feet frame F: origin on the floor midway between the ankles, x the way the
person faces, z up. Joint angles (rad): ``lean`` about +y at the ankle (> 0 leans forward),
``shoulder`` and ``elbow`` about −y (> 0 = flexion: the arm swings forward, the elbow bends).
Absolute segment angles from the downward vertical, forward positive:
``β1 = shoulder − lean`` (upper arm), ``β2 = shoulder + elbow − lean`` (forearm + hand).

Ankle torque (on the body, about +y), per physics step, in own control:
``τ = J θ̈_r − G(θ_r) − K_int(θ − θ_r) − B_int(θ̇ − θ̇_r) − K_P e(t − τ_d) − K_D ė(t − τ_d) + n``,
``e = θ − θ_r``: inertial and gravity feed-forward at the reference lean ``θ_r`` (the person
knows their body; J about the ankle, centripetal terms neglected), intrinsic stiffness and
damping about the reference, the delayed neural PD with velocity feed-forward
(docs/person.md#ankle-control), slow sway noise ``n``.

The emulated loss of balance (``cmd.onset_x_m`` finite, lean ``θ_o`` there, ``θ_q`` in quiet
stance): the person withdraws a fraction ``w`` of the voluntary drive that holds the lean beyond
quiet stance; intrinsic stiffness (Loram & Lakie 2002; Loram, Maganaris & Lakie 2007) and a
delayed reflex stiffness stay, about the onset posture:
``τ = (1 − w)·G(θ_o) + w·G(θ_q) − κ_i·mgh·(θ − θ_o) − B_int θ̇ − ρ·(K_P e + K_D ė)(t − τ_d) + n``,
``e = θ − θ_o``, ``ρ = κ_r·mgh / K_P``. With ``κ_i + κ_r < 1`` the body topples slowly, the same
mechanism forward and backward; the deficit ``w·(G(θ_q) − G(θ_o))`` is the withdrawn lean drive.

Then the foot bound: the true CoP ``x_p = −τ / F_z`` (ankle level, ``F_z`` = weight − the hand's
upward support; shear × ankle height and foot weight neglected) stays between heel and toe.

Arm: a relaxed grasp's joint impedance about its posture plus gravity compensation
(Mussa-Ivaldi, Hogan & Bizzi 1985: tens of N·m/rad), so a hand force moves the elbow:
``Δq = K_q⁻¹ Jᵀ F`` (hand stiffness ``J⁻ᵀ K_q J⁻¹``). A voluntary push/pull
(``cmd.elbow_offset_rad`` = e, read as the equivalent elbow rotation) is an arm extension
planned in hand space: the posture's hand point moves by ``−e·l2`` along the unit vector
perpendicular to the ankle→hand line (forward-down for a push, backward-up for a pull: the
direction in which a hand force gives the largest moment about the ankle), realised by shoulder
and elbow offsets through the arm Jacobian at the current lean.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from balancebot.core.anthropometry import DELEVA, SagittalBody, sagittal_body
from balancebot.core.physics import GRAVITY_M_S2 as G
from balancebot.core.profiles import SubjectProfile
from balancebot.sim.behaviour import BehaviourParams, BodyView, Limits, PersonCommand
from balancebot.sim.bullet import BulletClient
from balancebot.sim.bullet import pybullet as pb

ELBOW_STRAIGHT_RAD = 0.05  # the elbow does not extend beyond straight
ELBOW_STOP_NM_RAD = 500.0  # passive stop stiffness and damping (chosen)
ELBOW_STOP_NMS_RAD = 5.0


@dataclass(frozen=True)
class AnkleGains:
    """Ankle controller: intrinsic k_int [N·m/rad], b_int [N·m·s/rad]; neural PD k_p, k_d
    with delay ``delay_s`` [s]."""

    k_int: float
    b_int: float
    k_p: float
    k_d: float
    delay_s: float


@dataclass(frozen=True)
class LiteratureSet:
    """An identified ankle-control fit for a body of inertia J about the ankle, mass m, CoM
    height h (docs/person.md#ankle-control)."""

    name: str
    inertia_kgm2: float
    mass_kg: float
    com_height_m: float
    gains: AnkleGains

    def scaled(self, inertia_kgm2: float, mass_kg: float, com_height_m: float) -> AnkleGains:
        """Gains for another body: stiffnesses ∝ m·g·h (same fraction of the gravity load),
        dampings ∝ √(J·m·g·h) (same damping ratio), same delay."""
        k = mass_kg * com_height_m / (self.mass_kg * self.com_height_m)
        d = math.sqrt(
            inertia_kgm2
            * mass_kg
            * com_height_m
            / (self.inertia_kgm2 * self.mass_kg * self.com_height_m)
        )
        g = self.gains
        return AnkleGains(g.k_int * k, g.b_int * d, g.k_p * k, g.k_d * d, g.delay_s)


ANKLE_SETS: dict[str, LiteratureSet] = {
    # PMC5664365 Table 1
    "A": LiteratureSet("A", 66.0, 75.0, 0.83, AnkleGains(40.5, 68.8, 943.9, 313.5, 0.097)),
    # JNER 2017, 10.1186/s12984-017-0299-x, Table 3
    "B": LiteratureSet("B", 80.8, 70.1, 0.99, AnkleGains(94.4, 10.9, 908.2, 591.7, 0.104)),
}


@dataclass(frozen=True)
class ArmParams:
    """Holding arm: posture and a relaxed grasp's joint impedance.

    Posture (chosen): the elbow a little behind the shoulder, the forearm 6° above horizontal,
    the hand in front at about 0.68 H (the highest the robot reaches for the tallest subject).
    Stiffness: tens of N·m/rad for a relaxed arm (Mussa-Ivaldi, Hogan & Bizzi 1985; Gomi & Osu
    1998); population.py draws it per subject. Damping (chosen) gives the forearm a damping
    ratio of about 0.5. The elbow stops when straight (ELBOW_STRAIGHT_RAD).
    """

    shoulder_rad: float = -0.1  # slight extension: the elbow a little behind the shoulder
    elbow_rad: float = 1.78  # flexion: the hand a little above the elbow
    shoulder_stiffness_Nm_rad: float = 40.0
    shoulder_damping_Nms_rad: float = 3.0
    elbow_stiffness_Nm_rad: float = 12.0
    elbow_damping_Nms_rad: float = 1.0


@dataclass(frozen=True)
class PersonParams:
    """A person's balance parameters. Fractions of the voluntary limits are of the ankle→toe
    (forward) or ankle→heel (backward) distance; see population.py for how they are drawn."""

    ankle: AnkleGains
    voluntary_fwd_frac: float = 0.60  # widest voluntary oscillation (real recoverable zone)
    voluntary_bwd_frac: float = 0.50
    quiet_com_x_m: float = 0.04  # CoM projection in quiet stance, in front of the ankle [m]
    # ankle stiffness kept in a loss of balance, in m·g·h: intrinsic (undelayed) and reflex
    loss_intrinsic_frac_mgh: float = 0.40
    loss_reflex_frac_mgh: float = 0.20
    arm: ArmParams = field(default_factory=ArmParams)
    grip_stiffness_N_m: float = 3000.0  # hand–handle spring (chosen: docs/person.md#the-grip)
    grip_damping_Ns_m: float = 100.0
    sway_torque_frac_mgh: float = 0.002  # rms ankle torque noise / (m·g·h)
    sway_corr_s: float = 0.5  # correlation time of that noise [s]
    behaviour: BehaviourParams = field(default_factory=BehaviourParams)

    def limits(self, subject: SubjectProfile, com_height_m: float = 1.0) -> Limits:
        """The person's limits in F [m] for this subject's feet (and the CoM height above the
        ankle of their body, for ω0 and the sway perception threshold)."""
        heel = -subject.heel_offset_frac * subject.foot_length
        toe = heel + subject.foot_length
        return Limits(
            heel_x_m=heel,
            toe_x_m=toe,
            voluntary_bwd_x_m=self.voluntary_bwd_frac * heel,
            voluntary_fwd_x_m=self.voluntary_fwd_frac * toe,
            quiet_x_m=self.quiet_com_x_m,
            com_height_m=com_height_m,
        )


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


class Person:
    """The person's multibody in ``client`` and its low-level control (module docstring).

    Call ``read()`` then ``control(cmd, hand_force_W)`` once per physics step of ``dt`` [s];
    ``hand_force_W`` (3,) [N] is the force the handle exerts on the hand. ``rng`` draws the
    sway noise.
    """

    def __init__(
        self,
        client: BulletClient,
        subject: SubjectProfile,
        params: PersonParams,
        dt: float,
        rng: np.random.Generator,
    ):
        self.client, self.params, self.dt = client, params, dt
        # Bound once: BulletClient builds a new partial on every attribute access.
        self._get_joint_states = client.getJointStates
        self._set_motors = client.setJointMotorControlArray
        self.body = b = sagittal_body(subject.mass, subject.height, subject.sex)
        self.limits = params.limits(subject, pendulum(b, params.arm)[2])
        self._m1, self._m2 = b.upper_arm_mass_kg, b.forearm_mass_kg
        self._ma = b.mass_above_ankle_kg
        self.weight_N = self._ma * G
        foot = DELEVA[subject.sex]["foot"]
        heel = -subject.heel_offset_frac * subject.foot_length
        self._foot_x = heel + foot.com_frac * subject.foot_length
        self._mf = b.feet_mass_kg
        self._stance = subject.stance_width
        self.com_y_m = (
            b.body_mass_kg * b.body_com_y_m - (self._m1 + self._m2) * b.shoulder_y_m
        ) / (b.mass_kg)
        self._init_reference_map()
        # Σ m·x coefficients of sin(lean), sin β1, sin β2 [kg·m] (see _moments)
        self._k_lean = b.body_mass_kg * b.body_com_m + (self._m1 + self._m2) * b.shoulder_m
        self._k_upper = self._m1 * b.upper_arm_com_m
        self._k_upper_fore = self._m2 * b.upper_arm_length_m
        self._k_fore = self._m2 * b.forearm_com_m

        self.id = client.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=-1,
            baseVisualShapeIndex=-1,
            basePosition=[0.0, 0.0, b.ankle_height_m],
            linkMasses=[b.body_mass_kg, self._m1, self._m2],
            linkCollisionShapeIndices=[-1, -1, -1],
            linkVisualShapeIndices=[-1, -1, -1],
            linkPositions=[
                [0, 0, 0],
                [0, -b.shoulder_y_m, b.shoulder_m],
                [0, 0, -b.upper_arm_length_m],
            ],
            linkOrientations=[[0, 0, 0, 1]] * 3,
            linkInertialFramePositions=[
                [0, b.body_com_y_m, b.body_com_m],
                [0, 0, -b.upper_arm_com_m],
                [0, 0, -b.forearm_com_m],
            ],
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * 3,
            linkParentIndices=[0, 1, 2],
            linkJointTypes=[pb.JOINT_REVOLUTE] * 3,
            linkJointAxis=[[0, 1, 0], [0, -1, 0], [0, -1, 0]],
        )
        inertias = (b.body_inertia_kgm2, b.upper_arm_inertia_kgm2, b.forearm_inertia_kgm2)
        for link, inertia in enumerate(inertias):
            # Only the pitch axis is free; the other diagonal entries do not affect the motion.
            client.changeDynamics(
                self.id,
                link,
                localInertiaDiagonal=[inertia] * 3,
                linearDamping=0.0,
                angularDamping=0.0,
                jointDamping=0.0,
            )
        self._joints = [0, 1, 2]
        client.setJointMotorControlArray(
            self.id, self._joints, pb.VELOCITY_CONTROL, forces=[0.0] * 3
        )

        a = params.arm
        lean0, _ = self.lean_reference(params.quiet_com_x_m, 0.0)
        for j, q in zip(self._joints, (lean0, a.shoulder_rad, a.elbow_rad), strict=True):
            client.resetJointState(self.id, j, q, 0.0)
        self.q = [lean0, a.shoulder_rad, a.elbow_rad]
        self.qd = [0.0, 0.0, 0.0]
        self._trig = self._arm_points(self.q)
        self._ref_cmd: PersonCommand | None = None
        self._ref = (0.0, 0.0, 0.0)

        g = params.ankle
        self._delay_n = max(1, round(g.delay_s / dt))
        self._err = [(0.0, 0.0)] * self._delay_n
        self._err_i = 0
        self._rng = rng
        self._white = self._rng.standard_normal(4096).tolist()
        self._white_i = 0
        inertia, mass, height = pendulum(b, a)
        self._inertia = inertia
        self.mgh_Nm = mass * G * height
        self._loss_key = math.nan
        self._loss_ref = (0.0, 0.0)  # onset and quiet lean [rad]
        self._hand_force = (0.0, 0.0, 0.0)
        self._sway_a = math.exp(-dt / params.sway_corr_s)
        self._sway_b = (
            math.sqrt(1.0 - self._sway_a**2) * params.sway_torque_frac_mgh * mass * G * height
        )
        self._sway = 0.0
        self.ankle_torque_Nm = 0.0
        self.cop_x_m = 0.0
        self.cop_bound_active = False

    # -- geometry ----------------------------------------------------------------------------

    def _init_reference_map(self) -> None:
        """M·x_com(θ) = P sin θ + Q cos θ + m_f x_f with the arm in its posture (exact)."""
        b, a = self.body, self.params.arm
        b1, b2 = a.shoulder_rad, a.shoulder_rad + a.elbow_rad
        m1, m2, s, l1 = self._m1, self._m2, b.shoulder_m, b.upper_arm_length_m
        c1, c2 = b.upper_arm_com_m, b.forearm_com_m
        p = b.body_mass_kg * b.body_com_m + (m1 + m2) * s
        p -= m1 * c1 * math.cos(b1) + m2 * (l1 * math.cos(b1) + c2 * math.cos(b2))
        q = m1 * c1 * math.sin(b1) + m2 * (l1 * math.sin(b1) + c2 * math.sin(b2))
        self._ref_r, self._ref_gamma = math.hypot(p, q), math.atan2(q, p)

    def lean_reference(self, com_x_m: float, com_vel_m_s: float) -> tuple[float, float]:
        """Lean angle and rate [rad, rad/s] that put the CoM projection at ``com_x_m`` moving at
        ``com_vel_m_s`` (arm in its posture)."""
        b = self.body
        s = (b.mass_kg * com_x_m - self._mf * self._foot_x) / self._ref_r
        angle = math.asin(max(-1.0, min(1.0, s))) - self._ref_gamma
        rate = b.mass_kg * com_vel_m_s / (self._ref_r * math.cos(angle + self._ref_gamma))
        return angle, rate

    def _arm_points(self, q: list[float]) -> tuple[float, ...]:
        """sin/cos of the lean, β1, β2."""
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

    def _moments(self, st: float, s1: float, s2: float) -> tuple[float, float, float]:
        """Σ m·x above the ankle [kg·m], and the arm's gravity moments Σ m·x about the shoulder
        and the elbow (the x of each CoM relative to the joint), from the sines of the lean, β1
        and β2."""
        elbow = self._k_fore * s2
        shoulder = self._k_upper * s1 + self._k_upper_fore * s1 + elbow
        return self._k_lean * st + shoulder, shoulder, elbow

    def hand_W(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """Grip point position [m] and velocity [m/s] in W."""
        b = self.body
        st, ct, s1, c1, s2, c2 = self._trig
        ld, sd, ed = self.qd
        d1, d2 = sd - ld, sd + ed - ld
        s, l1, l2 = b.shoulder_m, b.upper_arm_length_m, b.forearm_length_m
        x = s * st + l1 * s1 + l2 * s2
        z = b.ankle_height_m + s * ct - l1 * c1 - l2 * c2
        vx = s * ct * ld + l1 * c1 * d1 + l2 * c2 * d2
        vz = -s * st * ld + l1 * s1 * d1 + l2 * s2 * d2
        return (x, -b.shoulder_y_m, z), (vx, 0.0, vz)

    def com_xz(self) -> tuple[float, float, float, float]:
        """Whole-body CoM (feet included, foot CoM at half the ankle height) in W: x, z [m],
        ẋ, ż [m/s]."""
        b = self.body
        st, ct, s1, c1, s2, c2 = self._trig
        ld, sd, ed = self.qd
        d1, d2 = sd - ld, sd + ed - ld
        mb, m1, m2 = b.body_mass_kg * b.body_com_m, self._m1, self._m2
        s, l1, k1, k2 = b.shoulder_m, b.upper_arm_length_m, b.upper_arm_com_m, b.forearm_com_m
        mx, _, _ = self._moments(st, s1, s2)
        mz = mb * ct + m1 * (s * ct - k1 * c1) + m2 * (s * ct - l1 * c1 - k2 * c2)
        vx = mb * ct * ld + m1 * (s * ct * ld + k1 * c1 * d1)
        vx += m2 * (s * ct * ld + l1 * c1 * d1 + k2 * c2 * d2)
        vz = -mb * st * ld + m1 * (-s * st * ld + k1 * s1 * d1)
        vz += m2 * (-s * st * ld + l1 * s1 * d1 + k2 * s2 * d2)
        m = b.mass_kg
        x = (mx + self._mf * self._foot_x) / m
        z = b.ankle_height_m + (mz - 0.5 * self._mf * b.ankle_height_m) / m
        return x, z, vx / m, vz / m

    def com_W(self) -> np.ndarray:
        """Whole-body CoM in W [m]."""
        x, z, _, _ = self.com_xz()
        return np.array([x, self.com_y_m, z])

    def com_vel_W(self) -> np.ndarray:
        """Whole-body CoM velocity in W [m/s]."""
        _, _, vx, vz = self.com_xz()
        return np.array([vx, 0.0, vz])

    def T_W_foot(self, side: int) -> np.ndarray:
        """MVN foot segment pose (origin at the ankle, x along the foot): side +1 left, −1 right."""
        T = np.eye(4)
        T[:3, 3] = (0.0, 0.5 * side * self._stance, self.body.ankle_height_m)
        return T

    @property
    def lean_rad(self) -> float:
        return self.q[0]

    @property
    def elbow_rad(self) -> float:
        return self.q[2]

    def hand_moment_Nm(self) -> float:
        """Moment about the ankle axis (+y, > 0 turns the body forward) [N·m] of the last hand
        force: ``M = r_z F_x − r_x F_z``, r = ankle → hand."""
        (x, _, z), _ = self.hand_W()
        fx, _, fz = self._hand_force
        return (z - self.body.ankle_height_m) * fx - x * fz

    def support_x_m(self, cop_x_m: float) -> float:
        """CoM projection [m] that the true CoP at ``cop_x_m`` and the present hand force hold
        statically: ``m_a·g·x_a + M_hand − x_p·F_z = 0`` about the ankle, then with the feet."""
        load = max(self.weight_N - self._hand_force[2], 0.0)
        x_above = (cop_x_m * load - self.hand_moment_Nm()) / self.weight_N
        return (self._ma * x_above + self._mf * self._foot_x) / self.body.mass_kg

    def view(self, t: float) -> BodyView:
        x, _, vx, _ = self.com_xz()
        lim = self.limits
        return BodyView(
            t, x, vx, self.cop_x_m, self.support_x_m(lim.heel_x_m), self.support_x_m(lim.toe_x_m)
        )

    def hand_stiffness_W(self) -> np.ndarray:
        """Arm stiffness at the hand in the sagittal plane, ``J⁻ᵀ K_q J⁻¹`` [N/m] (x, z)."""
        lean, sh, el = self.q
        j = np.array(arm_jacobian(self.body, lean, sh, el)).reshape(2, 2)
        a = self.params.arm
        k_q = np.diag([a.shoulder_stiffness_Nm_rad, a.elbow_stiffness_Nm_rad])
        j_inv = np.linalg.inv(j)
        return j_inv.T @ k_q @ j_inv

    # -- control -----------------------------------------------------------------------------

    def read(self) -> None:
        """Refresh the joint state from the simulation."""
        lean, shoulder, elbow = self._get_joint_states(self.id, self._joints)
        self.q = [lean[0], shoulder[0], elbow[0]]
        self.qd = [lean[1], shoulder[1], elbow[1]]
        self._trig = self._arm_points(self.q)

    def _reference(self, cmd: PersonCommand) -> tuple[float, float, float]:
        """Lean reference angle, rate, acceleration for ``cmd`` (cached: one per tick)."""
        if cmd is not self._ref_cmd:
            ref, rate = self.lean_reference(cmd.com_x_ref_m, cmd.com_vel_ref_m_s)
            scale = self.body.mass_kg / (self._ref_r * math.cos(ref + self._ref_gamma))
            self._ref_cmd, self._ref = cmd, (ref, rate, cmd.com_acc_ref_m_s2 * scale)
        return self._ref

    def _sway_noise(self) -> float:
        """First-order (AR(1)) low-pass white noise [N·m], drawn in blocks."""
        if self._white_i == len(self._white):
            self._white = self._rng.standard_normal(len(self._white)).tolist()
            self._white_i = 0
        w = self._white[self._white_i]
        self._white_i += 1
        self._sway = self._sway_a * self._sway + self._sway_b * w
        return self._sway

    def _push_offsets(self, lean: float, push_rad: float) -> tuple[float, float]:
        """Shoulder and elbow reference offsets [rad] of a push (``push_rad`` < 0) or pull (> 0).

        The hand point of the posture moves ``−push_rad·l2`` [m] along u ⟂ (ankle → hand),
        u = (z_h, −x_h)/‖·‖ (forward-down): the least hand force for a given moment about the
        ankle. Δq = J⁻¹·Δx with J = ∂hand/∂(shoulder, elbow) at the posture and lean ``lean``.
        """
        if push_rad == 0.0:
            return 0.0, 0.0
        b, a = self.body, self.params.arm
        s, l1, l2 = b.shoulder_m, b.upper_arm_length_m, b.forearm_length_m
        b1, b2 = a.shoulder_rad - lean, a.shoulder_rad + a.elbow_rad - lean
        x_h = s * math.sin(lean) + l1 * math.sin(b1) + l2 * math.sin(b2)  # from the ankle axis
        z_h = s * math.cos(lean) - l1 * math.cos(b1) - l2 * math.cos(b2)
        d = -push_rad * l2 / math.hypot(x_h, z_h)
        move_x, move_z = d * z_h, -d * x_h
        j11, j12, j21, j22 = arm_jacobian(b, lean, a.shoulder_rad, a.elbow_rad)
        det = j11 * j22 - j12 * j21
        return (j22 * move_x - j12 * move_z) / det, (j11 * move_z - j21 * move_x) / det

    def _loss_references(self, onset_x_m: float) -> tuple[float, float]:
        """Onset and quiet-stance lean [rad] of a loss that began at ``onset_x_m`` (cached)."""
        if onset_x_m != self._loss_key:
            onset, _ = self.lean_reference(onset_x_m, 0.0)
            quiet, _ = self.lean_reference(self.limits.quiet_x_m, 0.0)
            self._loss_key, self._loss_ref = onset_x_m, (onset, quiet)
        return self._loss_ref

    def _holding_torque(self, lean: float, sh: float, el: float) -> float:
        """Ankle torque [N·m] that holds the body still at ``lean`` (arm at sh, el)."""
        ff, _, _ = self._moments(math.sin(lean), math.sin(sh - lean), math.sin(sh + el - lean))
        return -G * ff

    def _ankle_torque(self, cmd: PersonCommand) -> float:
        """Own control, or the loss of balance (module docstring), before the foot bound."""
        g = self.params.ankle
        lean, sh, el = self.q
        ld = self.qd[0]
        loss = cmd.onset_x_m == cmd.onset_x_m  # finite: the drive is withdrawn
        if loss:
            onset, quiet = self._loss_references(cmd.onset_x_m)
            e, ed_err = lean - onset, ld
        else:
            ref, ref_rate, ref_acc = self._reference(cmd)
            e, ed_err = lean - ref, ld - ref_rate
        e_del, ed_del = self._err[self._err_i]
        self._err[self._err_i] = (e, ed_err)
        self._err_i = (self._err_i + 1) % self._delay_n
        if loss:
            p, w = self.params, cmd.fall_depth
            hold = (1.0 - w) * self._holding_torque(onset, sh, el)
            hold += w * self._holding_torque(quiet, sh, el)
            reflex = p.loss_reflex_frac_mgh * self.mgh_Nm / g.k_p
            return (
                hold
                - p.loss_intrinsic_frac_mgh * self.mgh_Nm * e
                - g.b_int * ed_err
                - reflex * (g.k_p * e_del + g.k_d * ed_del)
            )
        return (
            self._inertia * ref_acc
            + self._holding_torque(ref, sh, el)
            - g.k_int * e
            - g.b_int * ed_err
            - g.k_p * e_del
            - g.k_d * ed_del
        )

    def control(self, cmd: PersonCommand, hand_force_W: tuple[float, float, float]) -> None:
        """Compute and apply the three joint torques for one physics step."""
        a = self.params.arm
        lean, sh, el = self.q
        _, sd, ed = self.qd
        self._hand_force = hand_force_W
        tau = self._ankle_torque(cmd) + self._sway_noise()
        load = self.weight_N - hand_force_W[2]
        if cmd.feet_bound:
            support = 0.0 if load < 0.0 else load
            lo, hi = -self.limits.toe_x_m * support, -self.limits.heel_x_m * support
            self.cop_bound_active = not lo < tau < hi
            tau = lo if tau < lo else hi if tau > hi else tau
        else:
            self.cop_bound_active = False
        self.ankle_torque_Nm = tau
        self.cop_x_m = -tau / load if load > 0.0 else 0.0

        st, _, s1, _, s2, _ = self._trig
        _, m_sh, m_el = self._moments(st, s1, s2)
        d_sh, d_el = self._push_offsets(lean, cmd.elbow_offset_rad)
        tau_sh = G * m_sh + a.shoulder_stiffness_Nm_rad * (a.shoulder_rad + d_sh - sh)
        tau_sh -= a.shoulder_damping_Nms_rad * sd
        tau_el = G * m_el + a.elbow_stiffness_Nm_rad * (a.elbow_rad + d_el - el)
        tau_el -= a.elbow_damping_Nms_rad * ed
        if el < ELBOW_STRAIGHT_RAD:  # the anatomical stop: a straight arm is a tie
            tau_el += ELBOW_STOP_NM_RAD * (ELBOW_STRAIGHT_RAD - el) - ELBOW_STOP_NMS_RAD * ed
        self._set_motors(self.id, self._joints, pb.TORQUE_CONTROL, forces=[tau, tau_sh, tau_el])
