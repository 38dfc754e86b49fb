"""The PyBullet plant: the robot and the simulated person in one world, serving the loop's
four roles (``mocap``, ``wrench_source``, ``robot``, ``clock``; docs/architecture.md#roles).

Three worlds, as on the real robot (docs/conventions.md#frames): the plant's world P is the person's
feet frame F (origin on the floor midway between the ankles, x the way the person faces, z up); the
robot role reports the base in its odometry frame O, the base's pose when the plant starts
(facing the person, so O is P turned by π and shifted); the mocap role reports the person in
the MVN world M, placed in P by ``mocap_world_P`` (x, y, yaw; default P itself, MVN reset at
the person's feet and heading). The loop registers M to O; nothing in it knows P.

Physics at ``PHYSICS_DT_S`` with gravity; each control tick
(``robot_profile.control.dt``) runs the person's behaviour once and ``dt / PHYSICS_DT_S``
physics steps: one at the default 500 Hz. The stiffest coupling, the grip spring and damper
on the hand's effective mass (about 0.5 kg), has ``ω·dt ≈ 0.15`` and ``D·dt/m ≈ 0.4`` there,
well inside the limit of 2 of an explicit step.
The robot is the URDF with a fixed base, velocity-controlled (VELOCITY_CONTROL with the joints'
efforts as max forces, the commanded rates clipped to their speed limits and ramped at the
profile's acceleration limits), standing in front of the person (base yaw π) with the handle
where the person's hand is at the start. Hand and handle are coupled by a spring–damper computed
here, ``F = K (p_handle − p_hand) + D (v_handle − v_hand)``, applied +F to the hand and −F to
the handle (never a rigid constraint: docs/person.md#the-grip).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from balancebot.core.feet import Pose2, invert_pose2
from balancebot.core.interfaces import WrenchReading
from balancebot.core.physics import GRAVITY_M_S2 as G
from balancebot.core.profiles import RobotProfile, SubjectProfile
from balancebot.core.vec3 import rotate, rotate_back, rows
from balancebot.robot.model import (
    JOINT_NAMES,
    N_JOINTS,
    ROBOT_JOINTS,
    URDF_PATH,
    base_q_for_handle,
)
from balancebot.robot.postures import arm_q_for_height
from balancebot.sim.behaviour import Behaviour, PersonCommand
from balancebot.sim.bullet import BulletClient, c_output_silenced
from balancebot.sim.bullet import pybullet as pb
from balancebot.sim.person import Person
from balancebot.sim.person_params import PersonParams
from balancebot.sim.plant_roles import PlantClock, PlantMocap, PlantRobot, PlantWrench

PHYSICS_DT_S = 0.002  # 500 Hz physics: one step per control tick of the default profile
FT_NOISE_BLOCK = 1024  # F/T noise samples drawn at once
SENSOR_LINK = "ft_sensor"
HANDLE_LINK = "handle"


class Plant:
    """Robot + person in PyBullet DIRECT; deterministic for a given ``seed``.

    ``ft_noise`` = (force SD [N], torque SD [N·m]) of white noise on the F/T reading;
    ``mocap_latency_s`` from the sample instant to its arrival (our choice: no source for the
    MVN network latency).
    """

    def __init__(
        self,
        robot_profile: RobotProfile,
        subject: SubjectProfile,
        person_params: PersonParams,
        urdf_path: Path | str = URDF_PATH,
        seed: int = 0,
        mocap_rate_hz: float = 240.0,
        mocap_latency_s: float = 0.02,
        ft_noise: tuple[float, float] = (0.1, 0.005),
        mocap_world_P: Pose2 = (0.0, 0.0, 1.0, 0.0),
    ):
        self.profile = robot_profile
        self.control_dt = robot_profile.control.dt
        self.substeps = max(1, round(self.control_dt / PHYSICS_DT_S))
        self.t = 0.0
        self._tick = self._substep = 0
        person_ss, ft_ss, behaviour_ss = np.random.SeedSequence(seed).spawn(3)
        self._ft_rng = np.random.default_rng(ft_ss)
        self._ft_sd = np.repeat(np.asarray(ft_noise, dtype=float), 3)  # white noise SD (6,)
        self._ft_white: list[list[float]] = []  # noise samples (6,), drawn FT_NOISE_BLOCK at once
        self._ft_white_i = 0

        with c_output_silenced():
            self.client = c = BulletClient(connection_mode=pb.DIRECT)
            c.setPhysicsEngineParameter(
                fixedTimeStep=PHYSICS_DT_S,
                deterministicOverlappingPairs=1,
                constraintSolverType=pb.CONSTRAINT_SOLVER_LCP_DANTZIG,  # exact, and faster here
            )
        # Bound once: BulletClient builds a new partial on every attribute access.
        self._step_simulation, self._apply_force = c.stepSimulation, c.applyExternalForce
        self._get_link_state, self._quat_matrix = c.getLinkState, c.getMatrixFromQuaternion
        self._get_joint_states, self._set_motors = c.getJointStates, c.setJointMotorControlArray
        c.setGravity(0.0, 0.0, -G)
        self.person = Person(
            c, subject, person_params, PHYSICS_DT_S, np.random.default_rng(person_ss)
        )
        # The person's own limits and protocol only: never the controller's DZ or strategy.
        self.behaviour = Behaviour(
            self.person.limits, person_params.behaviour, np.random.default_rng(behaviour_ss)
        )
        self.grip_stiffness = person_params.grip_stiffness_N_m
        self.grip_damping = person_params.grip_damping_Ns_m
        self.grip_held = True
        self.handle_load_W = (0.0, 0.0, 0.0)  # N in P: a scripted force on the handle's grip
        self._load_robot(Path(urdf_path))

        self.mocap = PlantMocap(self, mocap_rate_hz, mocap_latency_s, mocap_world_P)
        self.wrench_source = PlantWrench(self)
        q0, _ = self.joint_state_P()
        self.robot = PlantRobot(self, (q0[0], q0[1], math.cos(q0[2]), math.sin(q0[2])))
        self.clock = PlantClock(self)
        self.events = self.behaviour.events
        self.command = PersonCommand(self.behaviour.limits.quiet_x_m)
        self.person.read()
        self.hand_force_W = (0.0, 0.0, 0.0)
        self.mocap.capture(self.t)
        self._publish_wrench()

    # -- setup -------------------------------------------------------------------------------

    def _load_robot(self, urdf_path: Path) -> None:
        c = self.client
        self.robot_id = c.loadURDF(
            str(urdf_path),
            useFixedBase=True,
            # No contacts in this world (no floor; the person has no collision shapes).
            flags=pb.URDF_USE_INERTIA_FROM_FILE | pb.URDF_IGNORE_COLLISION_SHAPES,
        )
        joints, links = {}, {}
        for j in range(c.getNumJoints(self.robot_id)):
            info = c.getJointInfo(self.robot_id, j)
            joints[info[1].decode()] = j
            links[info[12].decode()] = j
        missing = [n for n in JOINT_NAMES if n not in joints]
        missing += [n for n in (SENSOR_LINK, HANDLE_LINK) if n not in links]
        if missing:
            raise ValueError(f"{urdf_path}: missing joints or links {missing}")
        self.robot_joints = [joints[n] for n in JOINT_NAMES]
        self._max_force = ROBOT_JOINTS.effort_max.tolist()
        self._max_speed = ROBOT_JOINTS.qd_max.tolist()
        max_acc = ROBOT_JOINTS.within(self.profile).qdd_max.tolist()
        self._max_rate_step = [a * PHYSICS_DT_S for a in max_acc]  # per physics step
        self.sensor_link, self.handle_link = links[SENSOR_LINK], links[HANDLE_LINK]
        self.handle_mass = c.getDynamicsInfo(self.robot_id, self.handle_link)[0]
        for j in [-1, *range(c.getNumJoints(self.robot_id))]:
            c.changeDynamics(self.robot_id, j, linearDamping=0.0, angularDamping=0.0)

        hand, _ = self.person.hand_W()
        arm_q = arm_q_for_height(hand[2], np.array(self.profile.ik.preferred_arm_q))
        base_q = base_q_for_handle(np.array(hand[:2]), arm_q, math.pi)
        for j, q in zip(self.robot_joints, [*base_q, *arm_q], strict=True):
            c.resetJointState(self.robot_id, j, float(q), 0.0)
        self._sensor_in_handle()
        self._qdot_command = [0.0] * N_JOINTS  # as commanded
        self._qdot_target = [0.0] * N_JOINTS  # the command clipped to the speed limits
        self._qdot_applied = [0.0] * N_JOINTS
        self._ramping = False
        c.setJointMotorControlArray(
            self.robot_id,
            self.robot_joints,
            pb.VELOCITY_CONTROL,
            targetVelocities=[0.0] * N_JOINTS,
            forces=self._max_force,
        )

    def _sensor_in_handle(self) -> None:
        """The fixed transform between the sensor frame S and the handle (grip) frame H."""
        c = self.client
        sensor = c.getLinkState(self.robot_id, self.sensor_link, computeForwardKinematics=1)
        self._handle_state()
        handle = self._handle_link_state
        R_WS = np.array(c.getMatrixFromQuaternion(sensor[5])).reshape(3, 3)
        R_WH = np.array(c.getMatrixFromQuaternion(handle[5])).reshape(3, 3)
        self._R_HS = (R_WH.T @ R_WS).tolist()  # rows
        # sensor origin → grip, in H [m]
        self._p_S_H_in_H = (R_WH.T @ (np.array(handle[4]) - np.array(sensor[4]))).tolist()

    def T_O_P(self) -> np.ndarray:
        """The plant's world P in the robot's odometry frame O (4×4): where the person is drawn
        in the robot's world."""
        x, y, c, s = invert_pose2(self.robot.T_P_O)
        T = np.eye(4)
        T[:2, :2] = ((c, -s), (s, c))
        T[:2, 3] = (x, y)
        return T

    def joint_state_P(self) -> tuple[list[float], list[float]]:
        """Joint positions and rates (9 each) as the plant holds them: the base in P."""
        states = self._get_joint_states(self.robot_id, self.robot_joints)
        return [s[0] for s in states], [s[1] for s in states]

    # -- stepping ----------------------------------------------------------------------------

    def set_qdot_target(self, rates: list[float]) -> None:
        """New joint-rate command (9) [m/s, rad/s]; applied clipped to the speed limits and
        ramped from the next step."""
        if rates != self._qdot_command:
            self._qdot_command = rates
            self._qdot_target = [
                m if r > m else -m if r < -m else r
                for r, m in zip(rates, self._max_speed, strict=True)
            ]
            self._ramping = True

    def release_grip(self) -> None:
        """The hand lets go of the handle: no coupling force from now on."""
        self.grip_held = False

    def _apply_robot_velocity(self) -> None:
        """Ramp the applied rates toward the clipped command at the acceleration limits."""
        if not self._ramping:
            return
        target, applied = self._qdot_target, []
        for t, a, s in zip(target, self._qdot_applied, self._max_rate_step, strict=True):
            d = t - a  # clipped to ± the step
            applied.append(a + (s if d > s else -s if d < -s else d))
        self._qdot_applied, self._ramping = applied, applied != target
        self._set_motors(
            self.robot_id,
            self.robot_joints,
            pb.VELOCITY_CONTROL,
            targetVelocities=applied,
            forces=self._max_force,
        )

    def _handle_state(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Grip point (handle link frame origin) position and velocity in W; keeps the link
        state for the wrench."""
        # computeLinkVelocity, computeForwardKinematics
        s = self._handle_link_state = self._get_link_state(self.robot_id, self.handle_link, 1, 1)
        com, p, v, w = s[0], s[4], s[6], s[7]
        r = (p[0] - com[0], p[1] - com[1], p[2] - com[2])
        vel = (
            v[0] + w[1] * r[2] - w[2] * r[1],
            v[1] + w[2] * r[0] - w[0] * r[2],
            v[2] + w[0] * r[1] - w[1] * r[0],
        )
        return p, vel

    def _physics_step(self) -> None:
        """One physics step; the person's joint state is current on entry and on exit."""
        person = self.person
        force = (0.0, 0.0, 0.0)
        if self.grip_held:
            (hp, hv), (rp, rv) = person.hand_W(), self._handle_state()
            k, d = self.grip_stiffness, self.grip_damping
            fx = k * (rp[0] - hp[0]) + d * (rv[0] - hv[0])
            fy = k * (rp[1] - hp[1]) + d * (rv[1] - hv[1])
            fz = k * (rp[2] - hp[2]) + d * (rv[2] - hv[2])
            force = (fx, fy, fz)
            self._apply_force(person.id, 2, force, hp, pb.WORLD_FRAME)
            self._apply_force(self.robot_id, self.handle_link, (-fx, -fy, -fz), rp, pb.WORLD_FRAME)
        self.hand_force_W = force
        if self.handle_load_W != (0.0, 0.0, 0.0):  # scripted load (fault injection)
            rp, _ = self._handle_state()
            self._apply_force(self.robot_id, self.handle_link, self.handle_load_W, rp,
                              pb.WORLD_FRAME)  # fmt: skip
        person.control(self.command, force)
        self._apply_robot_velocity()
        self._step_simulation()
        self._substep += 1
        self.t = (self._tick * self.substeps + self._substep) * PHYSICS_DT_S
        person.read()
        self.mocap.capture(self.t)

    def tick(self) -> None:
        """One control period: the person decides, then physics runs ``substeps`` steps."""
        self.command = self.behaviour.update(self.person.view(self.t))
        self._substep = 0
        for _ in range(self.substeps):
            self._physics_step()
        self._tick += 1
        self.t = self._tick * self.substeps * PHYSICS_DT_S
        self._publish_wrench()

    # -- sensing -----------------------------------------------------------------------------

    def sensor_wrench_S(self) -> list[float]:
        """Wrench of the handle on the sensor in S, noiseless ``[f (N); τ (N·m)]``, moments
        about the sensor origin: the hand's force on the handle (−F at the grip) plus the
        handle's weight at its CoM (quasi-static)."""
        handle = self._handle_link_state
        R_WH = rows(self._quat_matrix(handle[5]))
        grip, com = handle[4], handle[0]
        ox, oy, oz = rotate(R_WH, self._p_S_H_in_H)  # grip − sensor origin, in W
        hx, hy, hz = self.hand_force_W
        lx, ly, lz = self.handle_load_W
        fx, fy, fz = lx - hx, ly - hy, lz - hz  # the hand's (and a scripted) force on the handle
        w = -self.handle_mass * G
        cx, cy = com[0] - grip[0] + ox, com[1] - grip[1] + oy  # handle CoM − sensor origin
        force_H = rotate_back(R_WH, (fx, fy, fz + w))
        torque_H = rotate_back(
            R_WH, (oy * fz - oz * fy + cy * w, oz * fx - ox * fz - cx * w, ox * fy - oy * fx)
        )
        return [*rotate_back(self._R_HS, force_H), *rotate_back(self._R_HS, torque_H)]

    def _publish_wrench(self) -> None:
        if not self.grip_held:  # the handle pose is otherwise refreshed every physics step
            self._handle_state()
        if self._ft_white_i == len(self._ft_white):
            white = self._ft_rng.standard_normal((FT_NOISE_BLOCK, 6)) * self._ft_sd
            self._ft_white = white.tolist()
            self._ft_white_i = 0
        noise = self._ft_white[self._ft_white_i]
        self._ft_white_i += 1
        wrench = np.array([w + n for w, n in zip(self.sensor_wrench_S(), noise, strict=True)])
        self.wrench_source.publish(WrenchReading(t=self.t, counter=self._tick, wrench_S=wrench))

    def close(self) -> None:
        self.client.disconnect()
