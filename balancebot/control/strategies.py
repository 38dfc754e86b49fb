"""Reference generators (docs/method.md#strategies): from the balance state to the admittance
setpoint.

Each strategy produces only ``(x_ref, R_WP, m_p, d_p, k_p)`` (and, for HWA, a floor) for
:class:`balancebot.control.admittance.Admittance`. Frames: W (z up); poses 4×4 ``T_W_*``;
the principal frame ``R_WP = [p1 p2 p3]``. Stiffness is never switched: it follows a
:class:`StiffnessRamp` in over ``strategy.stiffness_ramp_s`` when {2} starts and out after
re-entry, with ``x_ref`` and ``R_WP`` frozen during the ramp-out. On stale balance data
(``fresh`` False) no state transition is taken.
"""

from __future__ import annotations

import abc
import dataclasses
import math
from collections.abc import Callable
from typing import Protocol

import numpy as np

from balancebot.control.dz_edges import Mirror, crossed_edge, inward_normal, mirror_cop
from balancebot.control.setpoints import (
    IDENTITY3,
    ZERO6,
    StiffnessRamp,
    law_arrays,
    principal_frame,
    read_only,
    stable_setpoint,
)
from balancebot.core.errors import UsageError
from balancebot.core.interfaces import BalanceState, DzState, Setpoint
from balancebot.core.profiles import RobotProfile
from balancebot.core.types import FloatArray

STRATEGIES = ("transparent", "fsa", "mba", "hwa")

P1_MIN_OFFSET_M = 1e-3  # FSA: below this ‖r − r*‖ the direction p1 keeps its last value
SAME_EDGE_COS = 0.99  # inward normals this close (cos) are one DZ edge for a re-exit
_E_X = np.array([1.0, 0.0, 0.0])


class Strategy(Protocol):
    def reset(self, T_W_handle: FloatArray, t: float) -> None:
        """Start (or restart) at the measured handle pose, time t [s]: stable law, no history."""

    def update(self, balance: BalanceState, T_W_handle: FloatArray, t: float) -> Setpoint:
        """Setpoint for this tick from the balance state and the measured handle pose/twist."""


class Transparent:
    """No assistance: always the stable law at the measured pose (stateless)."""

    def __init__(self, robot: RobotProfile):
        self._law = robot.admittance

    def reset(self, T_W_handle: FloatArray, t: float) -> None:
        """Nothing to reset."""

    def update(self, balance: BalanceState, T_W_handle: FloatArray, t: float) -> Setpoint:
        return stable_setpoint(T_W_handle, self._law)


class HorizontalWall:
    """HWA: a unilateral floor at ``z_th = z_start − hwa.threshold_drop`` (our parameters).

    Ignores the human state. Horizontally and above the floor the stable law applies; below it
    the admittance adds ``F_z = max(0, K_w (z_th − z_d) − D_w ż_d)``. The floor acts on the
    admittance state z_d, not on the measured handle height: inside the admittance it is
    integrated implicitly with the state it pushes on, so a 2·10⁴ N/m floor stays stable and
    noise-free whatever the tick, and it does not depend on the robot's tracking lag (the
    measured handle follows z_d through the whole-body IK).
    """

    def __init__(self, robot: RobotProfile):
        self._law = robot.admittance
        self._hwa = robot.strategy.hwa
        self._z_floor_W = 0.0

    def reset(self, T_W_handle: FloatArray, t: float) -> None:
        self._z_floor_W = float(T_W_handle[2, 3]) - self._hwa.threshold_drop

    def update(self, balance: BalanceState, T_W_handle: FloatArray, t: float) -> Setpoint:
        return stable_setpoint(
            T_W_handle,
            self._law,
            floor_z_W=self._z_floor_W,
            floor_stiffness=self._hwa.wall_stiffness,
            floor_damping=self._hwa.wall_damping,
        )


class _SpringAssistance(abc.ABC):
    """Shared FSA/MBA logic: anchor at {1}, spring k_p1 along p1 in {2}, ramps in and out.

    The spring setpoint at ramp level s: ``k_p = diag(s·k_p1, 0, …)``,
    ``d_p1 = d_1 + s·(2·sqrt(k_p1·m_p1) − d_1)`` (d_1 the stable damping), the rest stable.
    A new exit ({1} after stable) takes a new anchor once the previous ramp-out finished, or at
    once when it is through another DZ edge (the old anchor belongs to the other side: its
    spring would now pull outward; the ramp continues from its level); leaving again through
    the same edge during a ramp-out resumes the previous assistance.
    """

    def __init__(self, robot: RobotProfile):
        self._law = robot.admittance
        self._m_p, d_p = law_arrays(tuple(self._law.mass), tuple(self._law.damping))
        self._k_p1 = robot.strategy.k_p1
        self._d_p1_critical = 2.0 * math.sqrt(self._k_p1 * self._m_p[0])
        self._spring_level = 0.0
        self._spring_gains = (d_p, ZERO6)  # read-only (d_p, k_p) at _spring_level
        self._ramp = StiffnessRamp(robot.strategy.stiffness_ramp_s)
        self._anchor_normal = np.zeros(2)  # inward normal of the edge of the last anchor
        self._assisting = False
        self._previous_state = DzState.STABLE
        self._frozen: tuple[FloatArray, FloatArray] = (np.eye(4), _E_X)
        self._p1_cached: list[float] | None = None  # p1_W of the read-only principal frame _R_WP
        self._R_WP = IDENTITY3

    def reset(self, T_W_handle: FloatArray, t: float) -> None:
        self._ramp.reset()
        self._assisting = False
        self._previous_state = DzState.STABLE

    def update(self, balance: BalanceState, T_W_handle: FloatArray, t: float) -> Setpoint:
        if balance.fresh:
            self._decide(balance, T_W_handle, t)
        level = self._ramp.level(t)
        if self._assisting:
            self._frozen = self._reference(balance, T_W_handle)
        elif level == 0.0:
            return stable_setpoint(T_W_handle, self._law)
        T_W_ref, p1_W = self._frozen
        return self._spring_setpoint(T_W_ref, p1_W, level)

    def _decide(self, balance: BalanceState, T_W_handle: FloatArray, t: float) -> None:
        exited = self._previous_state == DzState.STABLE and balance.state != DzState.STABLE
        self._previous_state = balance.state
        if exited:
            normal = inward_normal(crossed_edge(balance), balance.dz_W)
            other_edge = float(normal.dot(self._anchor_normal)) < SAME_EDGE_COS
            if self._ramp.level(t) == 0.0 or other_edge:
                self._anchor(balance, T_W_handle)
                self._anchor_normal = normal
                self._frozen = self._reference(balance, T_W_handle)
        if balance.state == DzState.OUTSIDE and not self._assisting:
            self._assisting = True
            self._ramp.set_rising(True, t)
        elif balance.state == DzState.STABLE and self._assisting:
            self._assisting = False
            self._ramp.set_rising(False, t)

    def _spring_setpoint(self, T_W_ref: FloatArray, p1_W: FloatArray, level: float) -> Setpoint:
        if level != self._spring_level:  # kept while the level holds (at 1 during assistance)
            damping = list(self._law.damping)
            damping[0] += level * (self._d_p1_critical - damping[0])
            stiffness = (level * self._k_p1, 0.0, 0.0, 0.0, 0.0, 0.0)
            self._spring_level = level
            self._spring_gains = (read_only(damping), read_only(stiffness))
        d_p, k_p = self._spring_gains
        p1 = p1_W.tolist()
        if p1 != self._p1_cached:  # p1 is constant during an MBA assistance
            self._p1_cached, self._R_WP = p1, read_only(principal_frame(p1_W))
        return Setpoint(T_W_ref, self._R_WP, self._m_p, d_p, k_p)

    @abc.abstractmethod
    def _anchor(self, balance: BalanceState, T_W_handle: FloatArray) -> None:
        """Condition {1}: store what the assistance refers to."""

    @abc.abstractmethod
    def _reference(
        self, balance: BalanceState, T_W_handle: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Condition {2}: ``(T_W_ref, p1_W)`` for this tick."""


class FixedSpring(_SpringAssistance):
    """FSA: a spring at ``x* `` (the handle pose at {1}) along ``p1 = (r − x_ref)/‖r − x_ref‖``.

    Unilateral along the exit edge's inward normal n (a safety deviation from the paper's
    bilateral spring): once the handle is inward of x* along n (the person has pushed or pulled
    themselves back past where balance was lost), the reference follows the handle along n,
    ``x_ref = x* + max(0, (r − x*)·n)·n``, so the spring holds against the fall and never pulls
    the person back outward; across n it still holds toward x*. While ``‖r − x_ref‖ <
    P1_MIN_OFFSET_M`` p1 keeps its last value; at the exit instant it is n.
    """

    def __init__(self, robot: RobotProfile):
        super().__init__(robot)
        self._T_W_star = np.eye(4)
        self._T_W_ref = np.eye(4)
        self._n_in_W = _E_X
        self._p1_W = _E_X

    def _anchor(self, balance: BalanceState, T_W_handle: FloatArray) -> None:
        self._T_W_star = np.array(T_W_handle, dtype=float)
        normal = inward_normal(crossed_edge(balance), balance.dz_W)
        self._n_in_W = self._p1_W = np.array([normal[0], normal[1], 0.0])

    def _reference(
        self, balance: BalanceState, T_W_handle: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        r, star = T_W_handle[:3, 3], self._T_W_star[:3, 3]
        inward = float((r - star).dot(self._n_in_W))
        T_W_ref = self._T_W_star
        if inward > 0.0:
            T_W_ref = self._T_W_ref
            T_W_ref[:] = self._T_W_star
            T_W_ref[:3, 3] += inward * self._n_in_W
        offset_W = r - T_W_ref[:3, 3]
        norm = math.sqrt(offset_W.dot(offset_W))
        if norm >= P1_MIN_OFFSET_M:
            self._p1_W = offset_W / norm
        return T_W_ref.copy(), self._p1_W


class MirroredBalance(_SpringAssistance):
    """MBA: the CoP mirrored across the DZ edge it is outside of: ``x_ref = [r + 2·Δc_p·p1; θ]``.

    The rule, so that the robot only ever pushes inward and only as hard as the current
    excursion calls for:

    - the mirror line is the DZ edge the estimator reports the CoP outside of
      (``BalanceState.edge_W``): the exit edge at {1}, re-anchored whenever the CoP leaves
      through another edge, also during a ramp-out, and, around a corner, the edge being
      violated;
    - ``Δc_p`` is the distance *outside* that line, never negative (:func:`mirror_cop`), and
      ``p1`` its inward normal, horizontal;
    - the push is rendered as the force the paper's spring gives when the handle tracks its
      reference, ``F = s·k_p1·2·Δc_p·p1`` (``Setpoint.wrench_extra_W``, s the stiffness ramp),
      with the critically damped ``d_p1`` along p1 and no spring on the admittance state: so
      ``F·p1 ≥ 0`` at every tick by construction, F = 0 once the CoP is back on the DZ side of
      the line, and no tracking lag of the handle can turn it outward.

    ``T_W_ref = [r + 2·Δc_p·p1; θ]`` (r, θ the measured handle position and orientation) is the
    paper's reference, reported for the log and the live view and used as the anchor of a hold.
    With stale mocap the last Δc_p and p1 are kept (the loop holds meanwhile).
    """

    def __init__(self, robot: RobotProfile):
        super().__init__(robot)
        self._mirror = Mirror(np.zeros(2), 0.0, _E_X)
        self._shift_W = np.zeros((4, 4))  # x_ref − x as a pose offset: 2·Δc_p·p1 in column 3
        self._edge_W: tuple[FloatArray, FloatArray] | None = None  # of the cached normal
        self._normal_in_W = _E_X[:2]

    def reset(self, T_W_handle: FloatArray, t: float) -> None:
        super().reset(T_W_handle, t)
        self._mirror = Mirror(np.zeros(2), 0.0, _E_X)
        self._shift_W[:] = 0.0

    def update(self, balance: BalanceState, T_W_handle: FloatArray, t: float) -> Setpoint:
        if balance.fresh:
            self._decide(balance, T_W_handle, t)
            self._mirror = self._mirror_of(balance)
            self._shift_W[:3, 3] = 2.0 * self._mirror.distance_m * self._mirror.p1_W
        level = self._ramp.level(t)
        if level == 0.0:
            return stable_setpoint(T_W_handle, self._law)
        setpoint = self._spring_setpoint(T_W_handle + self._shift_W, self._mirror.p1_W, level)
        push_N = level * self._k_p1 * 2.0 * self._mirror.distance_m
        px, py, pz = self._mirror.p1_W.tolist()
        extra_W = np.array((push_N * px, push_N * py, push_N * pz, 0.0, 0.0, 0.0))
        return dataclasses.replace(setpoint, k_p=ZERO6, wrench_extra_W=extra_W)

    def _mirror_of(self, balance: BalanceState) -> Mirror:
        """The mirror across the edge the CoP is outside of; inside (no edge), Δc_p = 0."""
        if balance.edge_W is None:
            return Mirror(balance.cop_W, 0.0, self._mirror.p1_W)
        if balance.edge_W is not self._edge_W:  # the estimator keeps one tuple per edge
            self._edge_W = balance.edge_W
            self._normal_in_W = inward_normal(balance.edge_W, balance.dz_W)
        return mirror_cop(balance.cop_W, balance.edge_W[0], self._normal_in_W)

    def _anchor(self, balance: BalanceState, T_W_handle: FloatArray) -> None:
        """Nothing to store: the line is the estimator's current edge at every tick."""

    def _reference(
        self, balance: BalanceState, T_W_handle: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        return T_W_handle + self._shift_W, self._mirror.p1_W


_CLASSES: dict[str, Callable[[RobotProfile], Strategy]] = {
    "transparent": Transparent,
    "fsa": FixedSpring,
    "mba": MirroredBalance,
    "hwa": HorizontalWall,
}


def make_strategy(name: str, robot: RobotProfile) -> Strategy:
    """The strategy called ``name`` (one of ``STRATEGIES``) with the robot profile's gains."""
    try:
        cls = _CLASSES[name]
    except KeyError:
        raise UsageError(
            f"unknown strategy {name!r}; choose one of: {', '.join(STRATEGIES)}"
        ) from None
    return cls(robot)
