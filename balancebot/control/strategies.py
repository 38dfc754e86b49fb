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
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, TypedDict, Unpack

import numpy as np

from balancebot.core.errors import UsageError
from balancebot.core.interfaces import BalanceState, DzState, Setpoint
from balancebot.core.profiles import AdmittanceSection, RobotProfile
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


def _read_only(values: tuple[float, ...] | list[float] | FloatArray) -> FloatArray:
    array = np.array(values, dtype=float)
    array.flags.writeable = False
    return array


_ZERO6 = _read_only(np.zeros(6))
_IDENTITY3 = _read_only(np.eye(3))


@functools.lru_cache(maxsize=8)
def _law_arrays(
    mass: tuple[float, ...], damping: tuple[float, ...]
) -> tuple[FloatArray, FloatArray]:
    """Read-only ``(m_p, d_p)`` of a stable law, built once per profile."""
    return _read_only(mass), _read_only(damping)


class _Floor(TypedDict, total=False):
    """The optional floor fields of :class:`Setpoint`."""

    floor_z_W: float | None
    floor_stiffness: float
    floor_damping: float


def stable_setpoint(
    T_W_handle: FloatArray, law: AdmittanceSection, **floor: Unpack[_Floor]
) -> Setpoint:
    """The stable-state law: K = 0, the profile's mass and damping per W axis (R_WP = I).

    ``floor`` passes the optional floor fields of :class:`Setpoint` (HWA).
    """
    m_p, d_p = _law_arrays(tuple(law.mass), tuple(law.damping))
    return Setpoint(np.array(T_W_handle, dtype=float), _IDENTITY3, m_p, d_p, _ZERO6, **floor)


def hold_setpoint(T_W_handle: FloatArray, robot: RobotProfile) -> Setpoint:
    """Stiff hold at ``T_W_handle`` (mocap stale during assistance, force cap).

    Translational stiffness ``safety.hold_stiffness`` [N/m]; each axis i gets
    ``k_i = hold_stiffness·m_i/m_1`` (the same natural frequency on all six axes, so the
    rotational stiffness in N·m/rad follows from the rotational inertia) and is critically
    damped, ``d_i = 2·sqrt(k_i·m_i)``. Call once when the hold starts and reuse the result.
    """
    m_p = np.array(robot.admittance.mass, dtype=float)
    k_p = robot.safety.hold_stiffness * m_p / m_p[0]
    return Setpoint(
        T_W_ref=np.array(T_W_handle, dtype=float),
        R_WP=_IDENTITY3,
        m_p=_read_only(m_p),
        d_p=_read_only(2.0 * np.sqrt(k_p * m_p)),
        k_p=_read_only(k_p),
    )


def principal_frame(p1_W: FloatArray) -> FloatArray:
    """``R_WP = [p1 p2 p3]``: p2 = unit(e_z × p1) (e_x × p1 when p1 is near vertical), p3 = p1 × p2.

    For a horizontal p1 this gives p3 = z.

    >>> R_WP = principal_frame(np.array([3.0, 4.0, 0.0]))
    >>> R_WP[:, 0].tolist(), R_WP[:, 1].tolist(), float(R_WP[2, 2])
    ([0.6, 0.8, 0.0], [-0.8, 0.6, 0.0], 1.0)
    """
    x1, y1, z1 = p1_W.tolist()
    n1 = math.sqrt(x1 * x1 + y1 * y1 + z1 * z1)
    x1, y1, z1 = x1 / n1, y1 / n1, z1 / n1
    x2, y2, z2 = (-y1, x1, 0.0) if abs(z1) < 0.9 else (0.0, -z1, y1)  # e_z × p1, e_x × p1
    n2 = math.sqrt(x2 * x2 + y2 * y2 + z2 * z2)
    x2, y2, z2 = x2 / n2, y2 / n2, z2 / n2
    x3, y3, z3 = y1 * z2 - z1 * y2, z1 * x2 - x1 * z2, x1 * y2 - y1 * x2  # p1 × p2
    return np.array(((x1, x2, x3), (y1, y2, y3), (z1, z2, z3)))


class StiffnessRamp:
    """Level s ∈ [0, 1] moving toward 0 or 1 at rate 1/duration_s, shaped by 3φ² − 2φ³.

    Reversing mid-way continues from the current level, so s is continuous and
    ``|Δs| ≤ 1.5·Δt/duration_s`` between any two calls.
    """

    def __init__(self, duration_s: float):
        self.duration_s = duration_s
        self.reset()

    def reset(self) -> None:
        self._phase0, self._t0, self._rising = 0.0, 0.0, False

    @property
    def rising(self) -> bool:
        """Moving toward 1 (or resting there)."""
        return self._rising

    def set_rising(self, rising: bool, t: float) -> None:
        self._phase0, self._t0, self._rising = self._phase(t), t, rising

    def set(self, phase: float, rising: bool, t: float) -> None:
        """Continue from ``phase`` ∈ [0, 1] at time t (a crossfade that starts full)."""
        self._phase0, self._t0, self._rising = phase, t, rising

    def _phase(self, t: float) -> float:
        step = max(0.0, t - self._t0) / self.duration_s
        return min(1.0, self._phase0 + step) if self._rising else max(0.0, self._phase0 - step)

    def level(self, t: float) -> float:
        phase = self._phase(t)
        return phase * phase * (3.0 - 2.0 * phase)


@dataclass(frozen=True)
class Mirror:
    """MBA geometry in W: the CoP mirrored across the mirror line, outside the DZ only."""

    cop_mirrored_W: FloatArray  # (2,) m; the CoP itself when it is not outside the line
    distance_m: float  # Δc_p = max(0, distance of the CoP outside the line) [m]
    p1_W: FloatArray  # (3,) the line's horizontal inward unit normal (toward the DZ)


def inward_normal(edge_W: tuple[FloatArray, FloatArray], dz_W: FloatArray) -> FloatArray:
    """(2,) unit normal of the edge line pointing toward the DZ (its vertex mean).

    The right edge of the unit square: inward is −x:

    >>> square = np.array([(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)])
    >>> inward_normal((square[1], square[2]), square).tolist()
    [-1.0, 0.0]
    """
    (ax, ay), (bx, by) = edge_W[0].tolist(), edge_W[1].tolist()
    length = math.hypot(bx - ax, by - ay)
    nx, ny = -(by - ay) / length, (bx - ax) / length
    xs, ys = zip(*np.asarray(dz_W).tolist(), strict=True)
    cx, cy = sum(xs) / len(xs), sum(ys) / len(ys)
    sign = 1.0 if (cx - ax) * nx + (cy - ay) * ny >= 0.0 else -1.0
    return np.array((sign * nx, sign * ny))


def mirror_cop(cop_W: FloatArray, point_W: FloatArray, normal_in_W: FloatArray) -> Mirror:
    """Mirror the CoP across the line through ``point_W`` with unit inward normal ``n`` (W, m).

    ``Δc_p = max(0, −(c_p − a)·n)``: only the distance *outside* the line counts, so a CoP on
    the DZ side of the line (back inside, or inside the border tolerance) yields Δc_p = 0 and
    no push; p1 is always n, the inward normal, never its opposite.

    A CoP 0.2 m below the x axis, the DZ above it:

    >>> m = mirror_cop(np.array([0.5, -0.2]), np.zeros(2), np.array([0.0, 1.0]))
    >>> m.cop_mirrored_W.tolist(), m.distance_m, m.p1_W.tolist()
    ([0.5, 0.2], 0.2, [0.0, 1.0, 0.0])
    """
    cx, cy = float(cop_W[0]), float(cop_W[1])
    nx, ny = float(normal_in_W[0]), float(normal_in_W[1])
    outside = max(0.0, -((cx - float(point_W[0])) * nx + (cy - float(point_W[1])) * ny))
    mirrored = np.array((cx + 2.0 * outside * nx, cy + 2.0 * outside * ny))
    return Mirror(mirrored, outside, np.array((nx, ny, 0.0)))


def crossed_edge(balance: BalanceState) -> tuple[FloatArray, FloatArray]:
    """The DZ edge crossed at {1}: ``balance.edge_W``, else the DZ edge nearest to the CoP."""
    if balance.edge_W is not None:
        return balance.edge_W
    dz = np.asarray(balance.dz_W, dtype=float)
    ends = np.roll(dz, -1, axis=0)
    seg = ends - dz
    along = np.clip(np.einsum("ij,ij->i", balance.cop_W - dz, seg) / np.sum(seg**2, axis=1), 0, 1)
    gaps = np.linalg.norm(dz + along[:, None] * seg - balance.cop_W, axis=1)
    i = int(np.argmin(gaps))
    return dz[i], ends[i]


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
        self._m_p, d_p = _law_arrays(tuple(self._law.mass), tuple(self._law.damping))
        self._k_p1 = robot.strategy.k_p1
        self._d_p1_critical = 2.0 * math.sqrt(self._k_p1 * self._m_p[0])
        self._spring_level = 0.0
        self._spring_gains = (d_p, _ZERO6)  # read-only (d_p, k_p) at _spring_level
        self._ramp = StiffnessRamp(robot.strategy.stiffness_ramp_s)
        self._anchor_normal = np.zeros(2)  # inward normal of the edge of the last anchor
        self._assisting = False
        self._previous_state = DzState.STABLE
        self._frozen: tuple[FloatArray, FloatArray] = (np.eye(4), _E_X)
        self._p1_cached: list[float] | None = None  # p1_W of the read-only principal frame _R_WP
        self._R_WP = _IDENTITY3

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
            self._spring_gains = (_read_only(damping), _read_only(stiffness))
        d_p, k_p = self._spring_gains
        p1 = p1_W.tolist()
        if p1 != self._p1_cached:  # p1 is constant during an MBA assistance
            self._p1_cached, self._R_WP = p1, _read_only(principal_frame(p1_W))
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
        return dataclasses.replace(setpoint, k_p=_ZERO6, wrench_extra_W=extra_W)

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
