"""Registration of the mocap world M to the robot world W (the base's odometry frame).

The two instruments never share a frame (docs/conventions.md#frames): MVN reports the person in its
own world, set at its last reset; the base reports itself in its odometry frame, where it booted,
usually facing the person (turned by π). The planar transform ``T_W_M = (x, y, ψ)`` is fitted
from paired horizontal positions of the same point seen by both: MVN's hand segment ``h_M`` and
the handle ``r_W`` from the robot's kinematics, while the person holds the handle.

Fit (2-D Kabsch, least squares): with centroids ``h̄, r̄`` and centred pairs ``a_i = h_i − h̄``,
``b_i = r_i − r̄``, ``ψ = atan2(Σ a_i × b_i, Σ a_i · b_i)``, ``t = r̄ − R(ψ) h̄``. The residual is
the RMS of ``r_i − (R h_i + t)``. The heading is observable once the pairs spread along a line
(the order of the points along it fixes the sign); the constant offset between the hand segment's
origin and the grip only shifts ``t``, which the balance state does not depend on (the CoP and the
DZ come from the same sample and move together).

:class:`Registration` keeps a window of recent pairs: a full fit when they spread enough, else a
translation-only update at the current heading (quiet stance excites no heading), and the residual
of the current transform on the window, which the loop compares with its bound (a degraded fit
puts the loop on hold).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from balancebot.core.feet import Pose2
from balancebot.core.interfaces import HumanSample
from balancebot.core.types import FloatArray

IDENTITY: Pose2 = (0.0, 0.0, 1.0, 0.0)
#: A full refit replaces the heading only when it leaves at most this fraction of the
#: translation-only misfit: pairs from a window over which the transform drifted must not turn
#: a translation drift into a heading error.
FULL_FIT_GAIN = 0.5


@dataclass(frozen=True)
class RegistrationFit:
    """``T_W_M`` as (x [m], y [m], cos ψ, sin ψ) with its evidence."""

    T_W_M: Pose2
    residual_m: float  # RMS of the fitted pairs' misfit
    spread_m: float  # RMS distance of the pairs from their centroid along their main axis
    pairs: int

    @property
    def yaw_rad(self) -> float:
        return math.atan2(self.T_W_M[3], self.T_W_M[2])


def pose2(x: float, y: float, yaw_rad: float) -> Pose2:
    """The planar pose (x, y, cos ψ, sin ψ).

    >>> pose2(1.0, 2.0, 0.0)
    (1.0, 2.0, 1.0, 0.0)
    """
    return x, y, math.cos(yaw_rad), math.sin(yaw_rad)


def principal_spread(points: FloatArray) -> float:
    """RMS distance [m] of (N, 2) points from their centroid along their main axis.

    >>> principal_spread(np.array([(-1.0, 0.0), (1.0, 0.0)]))
    1.0
    """
    centred = points - points.mean(axis=0)
    return float(math.sqrt(max(np.linalg.eigvalsh(centred.T @ centred / len(points)))))


def residual(T_W_M: Pose2, h_M: FloatArray, r_W: FloatArray) -> float:
    """RMS [m] of ``r_W − T_W_M(h_M)`` over (N, 2) pairs.

    Every pair 0.1 m apart in y under the identity:

    >>> residual(pose2(0.0, 0.0, 0.0), np.array([(0.0, 0.0), (1.0, 0.0)]),
    ...          np.array([(0.0, 0.1), (1.0, 0.1)]))
    0.1
    """
    x, y, c, s = T_W_M
    R = np.array(((c, -s), (s, c)))
    misfit = r_W - (h_M @ R.T + (x, y))
    return float(math.sqrt(np.mean(np.sum(misfit * misfit, axis=1))))


def fit_planar(h_M: FloatArray, r_W: FloatArray) -> RegistrationFit:
    """Least-squares ``T_W_M`` mapping the (N, 2) points ``h_M`` onto ``r_W`` (module doc).

    A segment along x seen along y from (1, 1): turned by π/2, moved by (1, 1):

    >>> fit = fit_planar(np.array([(0.0, 0.0), (1.0, 0.0)]), np.array([(1.0, 1.0), (1.0, 2.0)]))
    >>> [round(v, 9) for v in fit.T_W_M], fit.yaw_rad, fit.residual_m
    ([1.0, 1.0, 0.0, 1.0], 1.5707963267948966, 0.0)
    """
    h_M, r_W = np.asarray(h_M, dtype=float), np.asarray(r_W, dtype=float)
    if h_M.shape != r_W.shape or h_M.ndim != 2 or h_M.shape[1] != 2 or len(h_M) < 2:
        raise ValueError(f"fit_planar needs two (N ≥ 2, 2) arrays, got {h_M.shape}, {r_W.shape}")
    h_bar, r_bar = h_M.mean(axis=0), r_W.mean(axis=0)
    a, b = h_M - h_bar, r_W - r_bar
    yaw = math.atan2(float(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])), float(np.sum(a * b)))
    c, s = math.cos(yaw), math.sin(yaw)
    t = r_bar - (c * h_bar[0] - s * h_bar[1], s * h_bar[0] + c * h_bar[1])
    T_W_M = (float(t[0]), float(t[1]), c, s)
    return RegistrationFit(T_W_M, residual(T_W_M, h_M, r_W), principal_spread(h_M), len(h_M))


def fit_translation(T_W_M: Pose2, h_M: FloatArray, r_W: FloatArray) -> RegistrationFit:
    """Least-squares translation at the heading of ``T_W_M``: ``t = mean(r − R h)``.

    >>> fit = fit_translation(pose2(0.0, 0.0, 0.0), np.array([(0.0, 0.0), (1.0, 0.0)]),
    ...                       np.array([(0.0, 0.2), (1.0, 0.2)]))
    >>> fit.T_W_M, fit.residual_m
    ((0.0, 0.2, 1.0, 0.0), 0.0)
    """
    _, _, c, s = T_W_M
    rotated = h_M @ np.array(((c, -s), (s, c))).T
    t = np.mean(r_W - rotated, axis=0)
    fit = (float(t[0]), float(t[1]), c, s)
    return RegistrationFit(fit, residual(fit, h_M, r_W), principal_spread(h_M), len(h_M))


def to_robot_world(sample: HumanSample, T_W_M: Pose2) -> HumanSample:
    """The sample expressed in W: every position and pose of the mocap world M through
    ``T_W_M`` (z unchanged), velocities rotated. The one place where M crosses into W."""
    x, y, c, s = T_W_M
    R = np.array(((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0)))
    t = np.array((x, y, 0.0))
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t

    def point(p: FloatArray, shift: bool = True) -> FloatArray:  # floats: no GIL release
        px, py, pz = p.tolist()
        dx, dy = (x, y) if shift else (0.0, 0.0)
        return np.array((c * px - s * py + dx, s * px + c * py + dy, pz))

    return HumanSample(
        t=sample.t,
        counter=sample.counter,
        com_W=point(sample.com_W),
        T_W_foot_left=T.dot(sample.T_W_foot_left),
        T_W_foot_right=T.dot(sample.T_W_foot_right),
        com_vel_W=None if sample.com_vel_W is None else point(sample.com_vel_W, shift=False),
        elbow_rad=sample.elbow_rad,
        hand_W=None if sample.hand_W is None else point(sample.hand_W),
        segments_W=None if sample.segments_W is None else sample.segments_W.dot(R.T) + t,
    )


class Registration:
    """Windowed, re-estimated ``T_W_M`` from hand/handle pairs (module doc).

    ``window_s`` [s] of pairs; refitted at most every ``refit_period_s`` [s]: the translation at
    the current heading, or a full fit when the pairs spread at least ``min_spread_m`` [m] and it
    explains the pairs clearly better (``FULL_FIT_GAIN``).
    """

    def __init__(self, window_s: float, min_spread_m: float, refit_period_s: float):
        self._window_s, self._min_spread_m = window_s, min_spread_m
        self._refit_period_s = refit_period_s
        self._pairs: deque[tuple[float, float, float, float, float]] = deque()
        self._fit: RegistrationFit | None = None
        self._last_refit_t = -math.inf

    @property
    def fit(self) -> RegistrationFit | None:
        """The current fit (None before the first full fit)."""
        return self._fit

    def add(self, t: float, hand_M: FloatArray, handle_W: FloatArray) -> None:
        """One pair at loop time t [s]: hand (3,) in M and handle (3,) in W, metres."""
        self._pairs.append((t, float(hand_M[0]), float(hand_M[1]), float(handle_W[0]),
                            float(handle_W[1])))  # fmt: skip
        while self._pairs and self._pairs[0][0] < t - self._window_s:
            self._pairs.popleft()

    def _arrays(self) -> tuple[FloatArray, FloatArray]:
        pairs = np.array(self._pairs)
        return pairs[:, 1:3], pairs[:, 3:5]

    def fit_window(self) -> RegistrationFit | None:
        """A full fit of the window's pairs (None with fewer than two)."""
        if len(self._pairs) < 2:
            return None
        self._fit = fit_planar(*self._arrays())
        return self._fit

    def update(self, t: float) -> RegistrationFit | None:
        """Refit (at most every refit period): full when the pairs spread enough, else the
        translation at the current heading. Returns the current fit."""
        if (
            self._fit is None
            or len(self._pairs) < 2
            or t - self._last_refit_t < self._refit_period_s
        ):
            return self._fit
        self._last_refit_t = t
        h_M, r_W = self._arrays()
        translated = fit_translation(self._fit.T_W_M, h_M, r_W)
        self._fit = translated
        if principal_spread(h_M) >= self._min_spread_m:
            full = fit_planar(h_M, r_W)
            if full.residual_m <= FULL_FIT_GAIN * translated.residual_m:
                self._fit = full
        return self._fit
