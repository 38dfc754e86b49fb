"""Whole-body IK (docs/method.md#whole-body-ik): one PlaCo QP over the 9 joints of Kairos, per
control tick.

With the measured q and the handle pose ``x = (p, R) = T_W_handle(q)`` (world frame W):

- requested twist ``ν = ẋ_d + k·[p_d − p ; log(R_d Rᵀ)]`` (k = ik.clik_gain [1/s], lowered to
  ``sqrt(2a/|e|)`` for a large error |e| so that it is closed at the hand's acceleration a
  without overshoot: limits.hand_acceleration, hand_angular_acceleration), scaled as a whole
  so that ``‖v‖ ≤ limits.hand_speed``; the linear feedback's delay margin is ``π/(2k)``
  (31 ms at k = 50 1/s);
- frame-task target one tick ahead: ``p_t = p + dt·v``, ``R_t = exp(dt·ω) R``; a soft task
  (ik.ee_position_weight / ik.ee_orientation_weight) — the QP removes its error in one step, so
  the pose error decays by ``(1 − k·dt)`` per tick and ``ẋ_d`` is fed forward;
- soft posture cost on the 6 arm joints ``w ‖Δq_arm − λ (q_pref − q_arm)‖²`` (w =
  ik.posture_weight, λ = dt·k_q, k_q = ik.posture_gain [1/s]): the target one tick ahead, so the
  arm drifts back to ik.preferred_arm_q at that rate while the base, left out of the cost,
  absorbs large motions (a target of q_pref itself would ask for the whole error in one tick and
  fight the handle task at the velocity limits). Up to a constant it equals
  ``λw ‖q_arm + Δq_arm − q_pref‖² + (1 − λ)w ‖Δq_arm‖²``: a joints task with the fixed target
  q_pref plus an L2 term on the arm, so no target changes from tick to tick; one L2 task holds
  that term and ik.regularization on all joints;
- constraints ``q_min ≤ q + Δq ≤ q_max``, ``|Δq| ≤ dt·qd_max`` (the robot's limits as the
  profile tightens them, ``ROBOT_JOINTS.within``, set in PlaCo: arm × joint_speed_scale, base
  base_speed / base_yaw_rate) and the base's planar speed inside a polygon inscribed in the
  circle of radius base_speed;
- no posture drift while the loop holds or nobody loads the handle
  (:meth:`WholeBody.hold_posture`): the robot does not move in the null space on its own;
- output ``q̇ = Δq/dt`` (9): base ẋ, ẏ [m/s], ψ̇ [rad/s] in W, then the arm rates [rad/s].
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import placo

from balancebot.core.errors import IKError
from balancebot.core.interfaces import RobotState, Target
from balancebot.core.profiles import RobotProfile
from balancebot.core.types import FloatArray
from balancebot.robot.model import ARM_JOINTS, JOINT_NAMES, N_JOINTS, ROBOT_JOINTS

HANDLE_FRAME = "handle"
SENSOR_FRAME = "ft_sensor"
BASE_SPEED_POLYGON_SIDES = 8  # inscribed polygon: the speed along a face normal is r·cos(π/n)


class WholeBody:
    """PlaCo whole-body IK for the handle; ``solve`` returns the 9 joint velocities."""

    def __init__(self, urdf_path: Path | str, profile: RobotProfile):
        self.dt = profile.control.dt
        self._ik = profile.ik
        self._inv_dt = 1.0 / self.dt
        self._hand_speed = profile.limits.hand_speed
        self._hand_speed_sq = self._hand_speed**2
        self._hand_acc = profile.limits.hand_acceleration
        self._hand_ang_acc = profile.limits.hand_angular_acceleration
        self.robot = placo.RobotWrapper(str(urdf_path), placo.Flags.ignore_collisions)
        model = self.robot.model
        self._q_idx = self._contiguous([self.robot.get_joint_offset(n) for n in JOINT_NAMES])
        self._v_idx = self._contiguous([self.robot.get_joint_v_offset(n) for n in JOINT_NAMES])
        joints = ROBOT_JOINTS.within(profile)
        self.q_min, self.q_max, self.qd_max = joints.q_min, joints.q_max, joints.qd_max
        self._q_min_list, self._q_max_list = self.q_min.tolist(), self.q_max.tolist()
        self.base_speed = float(self.qd_max[0])
        for name, low, high, qd in zip(
            JOINT_NAMES, self.q_min, self.q_max, self.qd_max, strict=True
        ):
            self.robot.set_joint_limits(name, float(low), float(high))
            self.robot.set_velocity_limit(name, float(qd))
        self._q_full = np.array(self.robot.state.q)
        self._q_full[:7] = (0, 0, 0, 0, 0, 0, 1)  # masked floating base at the origin
        self._q_key: bytes | None = None  # the q whose kinematics PlaCo holds
        self._T_W_handle = np.eye(4)  # handle pose at that q, read-only
        self.robot.update_kinematics()  # the sensor is on a fixed joint behind the handle:
        self._T_handle_S = np.linalg.inv(self.robot.get_T_world_frame(HANDLE_FRAME)).dot(
            self.robot.get_T_world_frame(SENSOR_FRAME)
        )  # its pose is T_W_handle·T_handle_S at any q

        solver = placo.KinematicsSolver(self.robot)
        solver.dt = self.dt
        solver.mask_fbase(True)
        solver.enable_joint_limits(True)
        solver.enable_velocity_limits(True)
        frame_task = solver.add_frame_task(HANDLE_FRAME, np.eye(4))
        frame_task.configure(
            HANDLE_FRAME, "soft", self._ik.ee_position_weight, self._ik.ee_orientation_weight
        )
        self._position_task = frame_task.position()
        self._orientation_task = frame_task.orientation()
        posture_step = self.dt * self._ik.posture_gain  # λ ∈ (0, 1]: the profile checks it
        posture = solver.add_joints_task()
        posture.set_joints(dict(zip(ARM_JOINTS, self._ik.preferred_arm_q, strict=True)))
        self._posture_weight = posture_step * self._ik.posture_weight
        posture.configure("posture", "soft", self._posture_weight)
        self._posture, self._posture_held = posture, False
        # one L2 task: ik.regularization on every joint, plus (1 − λ)w on the arm's
        regularization = solver.add_regularization_task(self._ik.regularization)
        arm_weight = self._ik.regularization + (1.0 - posture_step) * self._ik.posture_weight
        for name in ARM_JOINTS:
            regularization.set_joint_weight(name, arm_weight)
        self._base_normals, self._base_bound = self._base_speed_polygon()
        A = np.zeros((BASE_SPEED_POLYGON_SIDES, model.nq))
        A[:, self._q_idx.start : self._q_idx.start + 2] = self._base_normals
        self._base_speed_constraint = solver.add_joint_space_half_spaces_constraint(
            A, self._base_bound
        )  # A·(q + Δq) ≤ b = A·q + bound, b refreshed at each q
        self._base_speed_constraint.configure("base_speed", "hard")
        self._solver = solver

    @staticmethod
    def _contiguous(offsets: list[int]) -> slice:
        """The 9 joints' offsets as one slice (the URDF chain order)."""
        if offsets != list(range(offsets[0], offsets[0] + len(offsets))):
            raise ValueError(f"URDF joints not in chain order {JOINT_NAMES}: offsets {offsets}")
        return slice(offsets[0], offsets[0] + len(offsets))

    def _base_speed_polygon(self) -> tuple[FloatArray, FloatArray]:
        """Normals ``n_k`` (n×2) and bound ``dt·base_speed·cos(π/n)`` of the inscribed polygon:
        ``n_k·Δ(x, y) ≤ bound`` for all k implies ``‖Δ(x, y)‖ ≤ dt·base_speed``."""
        angles = 2 * np.pi * np.arange(BASE_SPEED_POLYGON_SIDES) / BASE_SPEED_POLYGON_SIDES
        normals = np.column_stack([np.cos(angles), np.sin(angles)])
        bound = self.dt * self.base_speed * np.cos(np.pi / BASE_SPEED_POLYGON_SIDES)
        return normals, np.full(BASE_SPEED_POLYGON_SIDES, bound)

    def _set_q(self, q: FloatArray) -> None:
        """Write the 9 joint positions into PlaCo, update the kinematics and the handle pose.

        Skipped when q is the one written last, so ``fk(q)`` then ``solve`` at the same
        (in-limit) q update the kinematics once.
        """
        key = q.tobytes()
        if key == self._q_key:
            return
        self._q_full[self._q_idx] = q
        self.robot.state.q = self._q_full
        self.robot.update_kinematics()
        self._q_key = key
        self._T_W_handle = self.robot.get_T_world_frame(HANDLE_FRAME)
        self._T_W_handle.flags.writeable = False  # shared by fk and solve until q changes

    def T_W_frame(self, q: FloatArray, name: str) -> FloatArray:
        """Pose (4×4) of URDF frame ``name`` in W for the joint positions q (9)."""
        self._set_q(np.asarray(q, dtype=float))
        T_W_frame: FloatArray = self.robot.get_T_world_frame(name)
        return T_W_frame

    def fk(self, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``(T_W_handle, T_W_ft_sensor)`` for the joint positions q (9); T_W_handle read-only."""
        self._set_q(np.asarray(q, dtype=float))
        return self._T_W_handle, self._T_W_handle.dot(self._T_handle_S)

    def _feedback_gain(self, error: float, acceleration: float) -> float:
        """Gain [1/s] on a pose error of size ``error`` (m or rad): ik.clik_gain k, lowered to
        ``sqrt(2 a / |e|)`` where k·|e| exceeds the speed that can still brake to rest over
        |e| at acceleration a (the hand's bound): a large error (a hold, a clamp) is closed
        without overshoot, a small one as before."""
        k = self._ik.clik_gain
        if error * k * k > 2.0 * acceleration:
            return math.sqrt(2.0 * acceleration / error)
        return k

    def hold_posture(self, hold: bool) -> None:
        """While holding, the posture task's weight is 0: no drift toward ik.preferred_arm_q in
        the null space (the L2 term keeps the arm as it is), so a held robot stays still."""
        if hold != self._posture_held:
            weight = 0.0 if hold else self._posture_weight
            self._posture.configure("posture", "soft", weight)
            self._posture_held = hold

    def solve(self, target: Target, state: RobotState) -> FloatArray:
        """Joint velocities (9) that move the handle toward ``target`` within all limits.

        The measured q is clipped into the position limits first, so ``Δq = 0`` is always
        feasible; a QP failure raises :class:`IKError`.
        """
        q = np.asarray(state.q, dtype=float)
        if q.shape != (N_JOINTS,):
            raise ValueError(f"RobotState.q must have {N_JOINTS} entries, got shape {q.shape}")
        q_list = q.tolist()
        for value, low, high in zip(q_list, self._q_min_list, self._q_max_list, strict=True):
            if not low <= value <= high:  # rare: clip (NaN stays and is caught below)
                q = np.minimum(np.maximum(q, self.q_min), self.q_max)
                break
        self._set_q(q)
        T_W_d, R = target.T_W_d, self._T_W_handle[:3, :3]
        (_, _, _, px), (_, _, _, py), (_, _, _, pz), _ = self._T_W_handle.tolist()
        (_, _, _, dx), (_, _, _, dy), (_, _, _, dz), _ = T_W_d.tolist()
        wx, wy, wz = pin.log3(T_W_d[:3, :3].dot(R.T)).tolist()  # log(R_d Rᵀ)
        tvx, tvy, tvz, twx, twy, twz = target.twist_W.tolist()
        ex, ey, ez = dx - px, dy - py, dz - pz
        k = self._feedback_gain(math.sqrt(ex * ex + ey * ey + ez * ez), self._hand_acc)
        vx, vy, vz = tvx + k * ex, tvy + k * ey, tvz + k * ez
        k = self._feedback_gain(math.sqrt(wx * wx + wy * wy + wz * wz), self._hand_ang_acc)
        wx, wy, wz = twx + k * wx, twy + k * wy, twz + k * wz
        speed_sq = vx * vx + vy * vy + vz * vz
        if not math.isfinite(sum(q_list) + speed_sq + wx * wx + wy * wy + wz * wz):
            raise IKError("non-finite measured state or target", q, target.T_W_d)
        step = self.dt  # [s], shortened so that the hand speed stays within its limit
        if speed_sq > self._hand_speed_sq:
            step *= self._hand_speed / math.sqrt(speed_sq)
        self._position_task.target_world = np.array(
            (px + step * vx, py + step * vy, pz + step * vz)
        )
        self._orientation_task.R_world_frame = pin.exp3(
            np.array((step * wx, step * wy, step * wz))
        ).dot(R)
        self._base_speed_constraint.b = self._base_normals.dot(q[:2]) + self._base_bound
        try:
            dq: FloatArray = self._solver.solve(False)
        except RuntimeError as err:
            raise IKError(f"whole-body QP failed: {err}", q, target.T_W_d, str(err)) from err
        return dq[self._v_idx] * self._inv_dt
