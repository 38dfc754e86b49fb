"""Balance estimator (docs/method.md#balance-state): CoP estimate, support polygon, deadband zone,
condition.

Per tick, in W (floor z = 0), metres:
- CoP estimate ``c_p = (c.x, c.y)``, the ground projection of the CoM; with ``use_xcom`` the
  extrapolated CoM ``ξ = c + v/ω0``, ``ω0 = sqrt(g/l)``, l = CoM height above the floor (Hof 2005),
  v from ``com_vel_W`` or low-passed finite differences of the CoM.
- DZ in W = ``T_W_F`` applied to the subject's DZ (feet frame), recomputed when the feet move.
- Condition with hysteresis h = ``border_tolerance``, d = signed distance of c_p to the DZ:
  STABLE → BORDER ({1}, one tick) when d ≥ 0; then OUTSIDE ({2}) until d < −h → STABLE.
- The edge the CoP is outside of (``edge_W``, by index, so it follows the feet): at {1} the
  edge it left through; while outside, re-anchored to the most violated edge line (largest
  distance outside it) when that exceeds the current edge's by ``EDGE_SWITCH_M`` or when the
  CoP is no longer outside the current edge's line: a CoP sliding around a corner is taken
  against the edge it now violates. Cleared at re-entry.
- Staleness: when more than ``mocap_stale_s`` passed since the last sample arrived the state
  keeps its last values with ``fresh=False`` (a BORDER instant turns into OUTSIDE).
"""

from __future__ import annotations

import math
import operator

import numpy as np

from balancebot.core.errors import UsageError
from balancebot.core.feet import (
    Pose2,
    feet_pose2,
    foot_outline,
    foot_pose2,
    support_hull,
    transform_points,
)
from balancebot.core.geometry import ConvexPolygon
from balancebot.core.interfaces import BalanceState, DzState, HumanSample
from balancebot.core.physics import GRAVITY_M_S2 as G
from balancebot.core.profiles import BalanceSection, SubjectProfile
from balancebot.core.types import FloatArray

MIN_PENDULUM_M = 0.2  # m, floor on the XCoM pendulum length l (guards against bad CoM heights)
VEL_FILTER_TAU_S = 0.03  # s, low-pass time constant of the finite-difference CoM velocity
FEET_MOVE_TOL = 2e-4  # m (ankle x, y) and unitless (foot x axis x, y): below it, same feet
EDGE_SWITCH_M = 0.005  # m, hysteresis of the re-anchoring to another violated edge


def _frozen(arr: FloatArray) -> FloatArray:
    """The array made read-only: successive states share it until it is replaced."""
    arr.flags.writeable = False
    return arr


class BalanceEstimator:
    """Turns human samples into a :class:`BalanceState` every control tick."""

    def __init__(self, subject: SubjectProfile, balance: BalanceSection, mocap_stale_s: float):
        if subject.dz is None:
            raise UsageError(
                f"subject '{subject.id}' has no deadband zone: run `balancebot calibrate` first"
            )
        self._dz_F = [(float(x), float(y)) for x, y in subject.dz.polygon]
        self._outline = foot_outline(subject)
        self._half_stance = 0.5 * subject.stance_width
        self._use_xcom = balance.use_xcom
        self._hysteresis = balance.border_tolerance
        self._stale_s = mocap_stale_s

        self._feet_key: tuple[float, ...] | None = None
        self._t_arrival: float | None = None
        self._com_prev: tuple[float, float, float] | None = None  # t [s], x, y [m]
        self._vel = (0.0, 0.0)
        self._cop = (0.0, 0.0)
        self._cop_W_arr = _frozen(np.zeros(2))  # _cop as an array, shared by the states
        self._last_inside: tuple[float, float] | None = None
        self._condition = DzState.STABLE
        self._edge: int | None = None
        self._edge_W: tuple[FloatArray, FloatArray] | None = None

        self._place_nominal_feet()
        self._d = self._dz.signed_distance(self._cop)

    def _place_nominal_feet(self) -> None:
        """Before any sample: feet frame at the W origin, nominal parallel stance."""
        h = self._half_stance
        self._place_feet((0.0, 0.0, 1.0, 0.0), (0.0, h, 1.0, 0.0), (0.0, -h, 1.0, 0.0))

    def _place_feet(self, pose_F: Pose2, left: Pose2, right: Pose2) -> None:
        self._pose_F = pose_F
        dz_W = transform_points(pose_F, self._dz_F)
        self._dz = ConvexPolygon(dz_W)
        self._dz_W_arr = _frozen(np.array(dz_W))
        self._support_W_arr = _frozen(support_hull(left, right, self._outline))
        self._edge_W = None if self._edge is None else self._edge_pair(self._edge)

    def _edge_pair(self, i: int) -> tuple[FloatArray, FloatArray]:
        return self._dz_W_arr[i], self._dz_W_arr[(i + 1) % len(self._dz_F)]

    def _update_feet(self, T_left: FloatArray, T_right: FloatArray) -> None:
        """Recompute the DZ and support polygon in W when an ankle or heading moved."""
        key = (
            T_left.item(0, 3),
            T_left.item(1, 3),
            T_left.item(0, 0),
            T_left.item(1, 0),
            T_right.item(0, 3),
            T_right.item(1, 3),
            T_right.item(0, 0),
            T_right.item(1, 0),
        )
        old = self._feet_key
        if old is not None and max(map(abs, map(operator.sub, key, old))) <= FEET_MOVE_TOL:
            return
        try:
            left, right = foot_pose2(T_left), foot_pose2(T_right)
            pose_F = feet_pose2(left, right)
        except ValueError:
            return  # no horizontal heading (a foot upright, feet opposed): keep the last feet
        self._feet_key = key
        self._place_feet(pose_F, left, right)

    def _estimate_cop(self, sample: HumanSample) -> tuple[float, float]:
        """CoM ground projection, or the XCoM ξ = c + v/ω0 with ω0 = sqrt(g/l)."""
        x, y, z = sample.com_W.tolist()
        if not self._use_xcom:
            return x, y
        if sample.com_vel_W is not None:
            vx, vy = sample.com_vel_W.tolist()[:2]
        else:
            vx, vy = self._vel
            prev = self._com_prev
            if prev is not None and sample.t > prev[0]:
                dt = sample.t - prev[0]
                a = dt / (VEL_FILTER_TAU_S + dt)
                vx += a * ((x - prev[1]) / dt - vx)
                vy += a * ((y - prev[2]) / dt - vy)
            self._com_prev = (sample.t, x, y)
        self._vel = (vx, vy)
        k = 1.0 / math.sqrt(G / max(z, MIN_PENDULUM_M))
        return x + vx * k, y + vy * k

    def _step(self) -> None:
        """Advance the DZ condition with the current CoP and its signed distance d."""
        d = self._d
        if self._condition == DzState.STABLE:
            if d < 0.0:
                self._last_inside = self._cop
                return
            i = None
            if self._last_inside is not None:
                i = self._dz.exit_edge(self._last_inside, self._cop)
            self._edge = self._dz.nearest_edge(self._cop) if i is None else i
            self._edge_W = self._edge_pair(self._edge)
            self._condition = DzState.BORDER
        elif d < -self._hysteresis:
            self._condition = DzState.STABLE
            self._edge = self._edge_W = None
            self._last_inside = self._cop
        else:
            self._condition = DzState.OUTSIDE
            self._reanchor()

    def _reanchor(self) -> None:
        """While outside: move ``edge`` to the most violated edge line (module doc)."""
        outside = [-d for d in self._dz.line_distances(self._cop)]  # > 0 outside that line
        worst = max(range(len(outside)), key=outside.__getitem__)
        current = outside[self._edge] if self._edge is not None else -math.inf
        if (
            worst != self._edge
            and outside[worst] > 0.0
            and (current <= 0.0 or outside[worst] > current + EDGE_SWITCH_M)
        ):
            self._edge = worst
            self._edge_W = self._edge_pair(worst)

    def _state(self, t: float, fresh: bool) -> BalanceState:
        return BalanceState(
            t=t,
            cop_W=self._cop_W_arr,
            support_W=self._support_W_arr,
            dz_W=self._dz_W_arr,
            state=self._condition,
            distance_out_m=self._d,
            edge_W=self._edge_W,
            fresh=fresh,
            T_W_F=self._pose_F,
        )

    def update(self, sample: HumanSample | None, t: float) -> BalanceState:
        """Balance state at loop time t [s]; ``sample`` is the newest mocap sample or None
        when nothing new arrived (the last CoP is then carried over)."""
        if sample is not None:
            self._t_arrival = sample.t
        if self._t_arrival is None or t - self._t_arrival > self._stale_s:
            if self._condition == DzState.BORDER:
                self._condition = DzState.OUTSIDE
            return self._state(t, fresh=False)
        if sample is not None:
            self._update_feet(sample.T_W_foot_left, sample.T_W_foot_right)
            self._cop = self._estimate_cop(sample)
            self._cop_W_arr = _frozen(np.array(self._cop))
            self._d = self._dz.signed_distance(self._cop)
        self._step()
        return self._state(t, fresh=True)
