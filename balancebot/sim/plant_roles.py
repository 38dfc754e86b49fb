"""The plant's four roles (mocap, wrench source, robot, clock): what the loop sees of the
simulated world, each in the frame its real counterpart reports in (:mod:`balancebot.sim.plant`).
"""

from __future__ import annotations

import math
from collections import deque
from typing import Protocol

import numpy as np

from balancebot.core.feet import Pose2, compose_pose2, invert_pose2
from balancebot.core.interfaces import HumanSample, RobotState, WrenchReading
from balancebot.core.vec3 import rotate
from balancebot.robot.model import N_JOINTS
from balancebot.sim.person import Person


class RolesHost(Protocol):
    """What the roles read of the plant: its time [s], the person, the robot's joint state
    in P, and the two ways to act on it (joint rate targets, one control tick)."""

    t: float
    person: Person

    def joint_state_P(self) -> tuple[list[float], list[float]]: ...
    def set_qdot_target(self, rates: list[float]) -> None: ...
    def tick(self) -> None: ...


class PlantMocap:
    """MocapSource: samples taken at ``rate_hz`` (on the first physics step at or after each
    period), delivered ``latency_s`` later; ``t`` = arrival time."""

    def __init__(self, plant: RolesHost, rate_hz: float, latency_s: float, T_P_M: Pose2):
        self._plant, self._period, self._latency = plant, 1.0 / rate_hz, latency_s
        self._queue: deque[HumanSample] = deque()
        self._count = 0
        self._due_t = 0.0  # instant of sample ``_count`` [s]
        x, y, c, s = invert_pose2(T_P_M)  # T_M_P: plant positions into the MVN world
        self._R_MP = ((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0))
        self._t_MP = (x, y, 0.0)
        T_M_P = np.eye(4)
        T_M_P[:3, :3], T_M_P[:3, 3] = self._R_MP, self._t_MP
        self._feet = (T_M_P @ plant.person.T_W_foot(+1), T_M_P @ plant.person.T_W_foot(-1))
        for T in self._feet:  # the feet are fixed: every sample shares these poses
            T.flags.writeable = False

    def _in_M(self, p: tuple[float, float, float]) -> np.ndarray:
        x, y, z = rotate(self._R_MP, p)
        return np.array((x + self._t_MP[0], y + self._t_MP[1], z))

    def capture(self, t: float) -> None:
        """Take a sample if one is due at ``t`` [s]."""
        if t + 1e-9 < self._due_t:
            return
        p = self._plant.person
        x, z, vx, vz = p.com_xz()
        hand, _ = p.hand_W()
        self._queue.append(
            HumanSample(
                t=t + self._latency,
                counter=self._count,
                com_W=self._in_M((x, p.com_y_m, z)),
                T_W_foot_left=self._feet[0],
                T_W_foot_right=self._feet[1],
                com_vel_W=np.array(rotate(self._R_MP, (vx, 0.0, vz))),
                elbow_rad=p.elbow_rad,
                hand_W=self._in_M(hand),
            )
        )
        self._count += 1
        self._due_t = self._count * self._period

    def latest(self) -> HumanSample | None:
        now, newest = self._plant.t, None
        while self._queue and self._queue[0].t <= now + 1e-9:
            newest = self._queue.popleft()
        return newest


class PlantWrench:
    """WrenchSource: one reading per control tick."""

    def __init__(self, plant: RolesHost):
        self._plant = plant
        self.reading: WrenchReading | None = None
        self._delivered = False

    def publish(self, reading: WrenchReading) -> None:
        self.reading, self._delivered = reading, False

    def latest(self) -> WrenchReading | None:
        if self._delivered:
            return None
        self._delivered = True
        return self.reading


class PlantRobot:
    """Robot: the 9 joints (base_x, base_y, base_yaw, 6 arm joints) of the URDF, the base in
    its odometry frame O (its pose in P at the start, ``T_P_O``); base rates are taken in O."""

    def __init__(self, plant: RolesHost, T_P_O: Pose2):
        self._plant = plant
        self.T_P_O = T_P_O
        self._T_O_P = invert_pose2(T_P_O)
        self.yaw_P_O = math.atan2(T_P_O[3], T_P_O[2])

    def read(self) -> RobotState:
        p = self._plant
        q, qd = p.joint_state_P()
        x, y, c, s = compose_pose2(self._T_O_P, (q[0], q[1], 1.0, 0.0))
        q[0], q[1], q[2] = x, y, q[2] - self.yaw_P_O
        _, _, c, s = self._T_O_P
        qd[0], qd[1] = c * qd[0] - s * qd[1], s * qd[0] + c * qd[1]
        return RobotState(t=p.t, q=np.array(q), qd=np.array(qd))

    def command(self, qdot: np.ndarray) -> None:
        rates = np.asarray(qdot, dtype=float).tolist()
        if len(rates) != N_JOINTS or not all(map(math.isfinite, rates)):
            raise ValueError(f"robot command must be {N_JOINTS} finite joint rates, got {qdot!r}")
        _, _, c, s = self.T_P_O
        rates[0], rates[1] = c * rates[0] - s * rates[1], s * rates[0] + c * rates[1]
        self._plant.set_qdot_target(rates)

    def stop(self) -> None:
        self._plant.set_qdot_target([0.0] * N_JOINTS)


class PlantClock:
    """Clock: the plant's time; ``wait`` steps the plant by one control tick."""

    def __init__(self, plant: RolesHost):
        self._plant = plant

    def now(self) -> float:
        return self._plant.t

    def wait(self) -> None:
        self._plant.tick()
