"""The simulated person in PyBullet: feet fixed, ankle pitch, straight body, shoulder and elbow.

World frame W = feet frame F; joint angles ``lean``, ``shoulder``, ``elbow`` and the segment
angles β1, β2 as in body_kinematics.py, which holds the geometry; the parameters are in
person_params.py.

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
(``cmd.elbow_offset_rad``, the equivalent elbow rotation) offsets the posture by
``BodyKinematics.push_offsets``: the hand moved across the ankle→hand line.
"""

from __future__ import annotations

import math

import numpy as np

from balancebot.core.physics import GRAVITY_M_S2 as G
from balancebot.core.profiles import SubjectProfile
from balancebot.sim.behaviour import BodyView, PersonCommand
from balancebot.sim.body_kinematics import BodyKinematics, pendulum, trig
from balancebot.sim.bullet import BulletClient
from balancebot.sim.bullet import pybullet as pb
from balancebot.sim.person_params import (
    ELBOW_STOP_NM_RAD,
    ELBOW_STOP_NMS_RAD,
    ELBOW_STRAIGHT_RAD,
    PersonParams,
)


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
        self.kinematics = kin = BodyKinematics(subject, params.arm)
        self.body = b = kin.body
        inertia, mass, height = pendulum(b, params.arm)
        self.limits = params.limits(subject, height)
        m_arm = b.upper_arm_mass_kg + b.forearm_mass_kg
        self.weight_N = b.mass_above_ankle_kg * G
        self._stance = subject.stance_width
        self.com_y_m = (b.body_mass_kg * b.body_com_y_m - m_arm * b.shoulder_y_m) / (b.mass_kg)

        self.id = client.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=-1,
            baseVisualShapeIndex=-1,
            basePosition=[0.0, 0.0, b.ankle_height_m],
            linkMasses=[b.body_mass_kg, b.upper_arm_mass_kg, b.forearm_mass_kg],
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
        for link, link_inertia in enumerate(inertias):
            # Only the pitch axis is free; the other diagonal entries do not affect the motion.
            client.changeDynamics(
                self.id,
                link,
                localInertiaDiagonal=[link_inertia] * 3,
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
        self._trig = trig(self.q)
        self._ref_cmd: PersonCommand | None = None
        self._ref = (0.0, 0.0, 0.0)

        g = params.ankle
        self._delay_n = max(1, round(g.delay_s / dt))
        self._err = [(0.0, 0.0)] * self._delay_n
        self._err_i = 0
        self._rng = rng
        self._white = self._rng.standard_normal(4096).tolist()
        self._white_i = 0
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
        self.ankle_torque_Nm = 0.0  # as applied: ankle_torque(cmd) + noise, foot-bounded
        self.cop_x_m = 0.0
        self.cop_bound_active = False

    # -- geometry ----------------------------------------------------------------------------

    def lean_reference(self, com_x_m: float, com_vel_m_s: float) -> tuple[float, float]:
        """Lean angle and rate [rad, rad/s] that put the CoM projection at ``com_x_m`` moving at
        ``com_vel_m_s`` (arm in its posture)."""
        return self.kinematics.lean_reference(com_x_m, com_vel_m_s)

    def hand_W(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """Grip point position [m] and velocity [m/s] in W."""
        return self.kinematics.hand_W(self._trig, self.qd)

    def com_xz(self) -> tuple[float, float, float, float]:
        """Whole-body CoM (feet included, foot CoM at half the ankle height) in W: x, z [m],
        ẋ, ż [m/s]."""
        return self.kinematics.com_xz(self._trig, self.qd)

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

    def hand_moment_Nm(self, hand_force_W: tuple[float, float, float]) -> float:
        """Moment about the ankle axis (+y, > 0 turns the body forward) [N·m] of the force
        ``hand_force_W`` [N] on the hand where it is: ``M = r_z F_x − r_x F_z``, r = ankle →
        hand."""
        (x, _, z), _ = self.hand_W()
        fx, _, fz = hand_force_W
        return (z - self.body.ankle_height_m) * fx - x * fz

    def support_x_m(self, cop_x_m: float, hand_force_W: tuple[float, float, float]) -> float:
        """CoM projection in F [m] that the true CoP at ``cop_x_m`` and the hand force
        ``hand_force_W`` [N] hold statically: ``m_a·g·x_a + M_hand − x_p·F_z = 0`` about the
        ankle (F_z = m_a·g − the hand's upward force), then with the feet:
        ``x = (m_a·x_a + m_f·x_f) / M``."""
        load = max(self.weight_N - hand_force_W[2], 0.0)
        x_above = (cop_x_m * load - self.hand_moment_Nm(hand_force_W)) / self.weight_N
        b = self.body
        feet = b.feet_mass_kg * self.kinematics.feet_com_x_m
        return (b.mass_above_ankle_kg * x_above + feet) / b.mass_kg

    def view(self, t: float) -> BodyView:
        """What the person feels at ``t`` [s], with the feet's support under the last hand force."""
        x, _, vx, _ = self.com_xz()
        lim, f = self.limits, self._hand_force
        bwd, fwd = self.support_x_m(lim.heel_x_m, f), self.support_x_m(lim.toe_x_m, f)
        return BodyView(t, x, vx, self.cop_x_m, bwd, fwd)

    def hand_stiffness_W(self) -> np.ndarray:
        """Arm stiffness at the hand in the sagittal plane, ``J⁻ᵀ K_q J⁻¹`` [N/m] (x, z)."""
        return self.kinematics.hand_stiffness_W(self.q)

    # -- control -----------------------------------------------------------------------------

    def read(self) -> None:
        """Refresh the joint state from the simulation."""
        lean, shoulder, elbow = self._get_joint_states(self.id, self._joints)
        self.q = [lean[0], shoulder[0], elbow[0]]
        self.qd = [lean[1], shoulder[1], elbow[1]]
        self._trig = trig(self.q)

    def _reference(self, cmd: PersonCommand) -> tuple[float, float, float]:
        """Lean reference angle, rate, acceleration for ``cmd`` (cached: one per tick)."""
        if cmd is not self._ref_cmd:
            ref, rate = self.lean_reference(cmd.com_x_ref_m, cmd.com_vel_ref_m_s)
            scale = self.kinematics.lean_per_com_rad_m(ref)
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

    def _loss_references(self, onset_x_m: float) -> tuple[float, float]:
        """Onset and quiet-stance lean [rad] of a loss that began at ``onset_x_m`` (cached)."""
        if onset_x_m != self._loss_key:
            onset, _ = self.lean_reference(onset_x_m, 0.0)
            quiet, _ = self.lean_reference(self.limits.quiet_x_m, 0.0)
            self._loss_key, self._loss_ref = onset_x_m, (onset, quiet)
        return self._loss_ref

    def ankle_torque(self, cmd: PersonCommand) -> float:
        """Ankle torque on the body about +y [N·m] for ``cmd`` at the present joint state: own
        control, or the loss of balance (module docstring), before the sway noise and the foot
        bound. One physics step of the neural delay: ``control`` calls it once per step."""
        g, hold_at = self.params.ankle, self.kinematics.holding_torque_Nm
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
            hold = (1.0 - w) * hold_at(onset, sh, el)
            hold += w * hold_at(quiet, sh, el)
            reflex = p.loss_reflex_frac_mgh * self.mgh_Nm / g.k_p
            return (
                hold
                - p.loss_intrinsic_frac_mgh * self.mgh_Nm * e
                - g.b_int * ed_err
                - reflex * (g.k_p * e_del + g.k_d * ed_del)
            )
        return (
            self._inertia * ref_acc
            + hold_at(ref, sh, el)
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
        tau = self.ankle_torque(cmd) + self._sway_noise()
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
        _, m_sh, m_el = self.kinematics.moments(st, s1, s2)
        d_sh, d_el = self.kinematics.push_offsets(lean, cmd.elbow_offset_rad)
        tau_sh = G * m_sh + a.shoulder_stiffness_Nm_rad * (a.shoulder_rad + d_sh - sh)
        tau_sh -= a.shoulder_damping_Nms_rad * sd
        tau_el = G * m_el + a.elbow_stiffness_Nm_rad * (a.elbow_rad + d_el - el)
        tau_el -= a.elbow_damping_Nms_rad * ed
        if el < ELBOW_STRAIGHT_RAD:  # the anatomical stop: a straight arm is a tie
            tau_el += ELBOW_STOP_NM_RAD * (ELBOW_STRAIGHT_RAD - el) - ELBOW_STOP_NMS_RAD * ed
        self._set_motors(self.id, self._joints, pb.TORQUE_CONTROL, forces=[tau, tau_sh, tau_el])
