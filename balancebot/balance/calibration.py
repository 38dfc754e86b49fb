"""Deadband zone (DZ) calibration from the CoP excursions of voluntary oscillations
(docs/method.md#dz-calibration).

All in the feet frame F (origin midway between the ankles on the floor, x forward, y left),
metres. The DZ is the support-function polygon of the robust extremes: for unit directions
``u_k = (cos θ_k, sin θ_k)``, ``h_k`` = the ``quantile`` of the projections ``c_p · u_k``; the DZ
is ``{x : u_k · x ≤ h_k for all k}`` intersected with the support polygon shrunk by ``margin``.
A few outliers beyond the quantile do not move it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from balancebot.core.errors import UsageError
from balancebot.core.feet import (
    compose_pose2,
    feet_pose2,
    foot_outline,
    foot_pose2,
    invert_pose2,
    support_hull,
    transform_points,
)
from balancebot.core.geometry import clip_convex, clip_halfplanes, shrink, simplify
from balancebot.core.interfaces import HumanSample
from balancebot.core.profiles import SubjectProfile
from balancebot.core.types import FloatArray

MIN_SAMPLES = 10
# m: DZ vertices this close to the chord of their neighbours are dropped, so that the polygon
# stays convex when a subject profile stores it rounded to 10 µm
SIMPLIFY_M = 1e-4


def deadband_zone(
    cop_F: FloatArray,
    support_F: FloatArray,
    quantile: float = 0.98,
    n_directions: int = 16,
    margin: float = 0.0,
    lateral_half_width: float | None = None,
) -> FloatArray:
    """DZ (K, 2), convex ccw, in F [m] from calibration CoP samples ``cop_F`` (N, 2), clipped
    to ``support_F`` (M, 2, ccw) shrunk by ``margin`` [m]. ``n_directions`` ≥ 3 evenly spaced
    directions starting at +x; ``quantile`` in (0.5, 1].

    ``lateral_half_width`` [m], for a sagittal-only calibration (the person sways only forward
    and backward): the DZ spans the robust x extremes and ``±lateral_half_width`` about the
    mean lateral CoP instead of the trace's lateral extremes."""
    cop_F = np.asarray(cop_F, dtype=float).reshape(-1, 2)
    if not 0.5 < quantile <= 1.0:
        raise ValueError(f"quantile must be in (0.5, 1], got {quantile}")
    if n_directions < 3:
        raise ValueError(f"n_directions must be at least 3, got {n_directions}")
    cop_F = cop_F[np.isfinite(cop_F).all(axis=1)]
    if len(cop_F) < MIN_SAMPLES:
        raise UsageError(
            f"calibration needs at least {MIN_SAMPLES} CoP samples, got {len(cop_F)}: "
            "record a longer calibration"
        )
    if lateral_half_width is None:
        theta = 2.0 * math.pi * np.arange(n_directions) / n_directions
        u = np.column_stack((np.cos(theta), np.sin(theta)))
        h = np.quantile(cop_F @ u.T, quantile, axis=0)
    else:
        u = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
        h = np.quantile(cop_F @ u.T, quantile, axis=0)
        y_mean = float(np.mean(cop_F[:, 1]))
        h[2:] = (y_mean + lateral_half_width, lateral_half_width - y_mean)
    region = shrink(support_F, margin) if margin > 0.0 else np.asarray(support_F, dtype=float)
    dz_F = simplify(clip_halfplanes(region, u, h.tolist()), SIMPLIFY_M)
    if len(dz_F) < 3:
        raise UsageError(
            "calibration gave an empty deadband zone: the CoP stayed outside the support "
            "polygon (check the feet and the CoM stream) — record the calibration again"
        )
    return dz_F


@dataclass(frozen=True)
class Excursions:
    """Largest CoP excursions so far from the feet-frame origin [cm], signed: max of +x, −x,
    +y, −y (backward is negative while the CoP has stayed in front of the ankles)."""

    forward_cm: float
    backward_cm: float
    left_cm: float
    right_cm: float


@dataclass(frozen=True)
class CalibrationResult:
    """Outcome of a calibration: the DZ and the trace it came from, feet frame F, metres."""

    dz_F: FloatArray  # (K, 2) convex ccw
    support_F: FloatArray  # (M, 2) support polygon common to the whole recording
    t: FloatArray  # (N,) s, sample arrival times
    cop_F: FloatArray  # (N, 2) CoP estimate (CoM ground projection)
    excursions: Excursions


class CalibrationRecorder:
    """Collects CoP samples in the feet frame of each sample while the person oscillates."""

    def __init__(self, subject: SubjectProfile):
        self._outline = foot_outline(subject)
        self._t: list[float] = []
        self._cop_F: list[tuple[float, float]] = []
        self._support_F: FloatArray | None = None
        self._max: tuple[float, ...] | None = None  # largest +x, −x, +y, −y so far, m

    def ingest(self, sample: HumanSample) -> Excursions:
        """Add one sample: c_F = R(ψ)ᵀ (c_W − o_F) with F from the sample's feet; returns the
        excursions so far. The support polygon kept is the one common to all samples. A sample
        whose feet have no horizontal heading (a foot upright) is skipped."""
        try:
            left, right = foot_pose2(sample.T_W_foot_left), foot_pose2(sample.T_W_foot_right)
            T_F_W = invert_pose2(feet_pose2(left, right))
        except ValueError:
            return self.excursions
        x, y = transform_points(T_F_W, [(float(sample.com_W[0]), float(sample.com_W[1]))])[0]
        support = support_hull(
            compose_pose2(T_F_W, left), compose_pose2(T_F_W, right), self._outline
        )
        common = self._support_F
        self._support_F = support if common is None else clip_convex(common, support)
        self._t.append(sample.t)
        self._cop_F.append((x, y))
        extremes = (x, -x, y, -y)
        m = self._max
        self._max = extremes if m is None else tuple(map(max, m, extremes))
        return self.excursions

    @property
    def excursions(self) -> Excursions:
        """Largest excursions so far (zeros before the first sample)."""
        return Excursions(*(100.0 * v for v in self._max or (0.0, 0.0, 0.0, 0.0)))

    def finish(
        self,
        quantile: float = 0.98,
        n_directions: int = 16,
        margin: float = 0.0,
        lateral_half_width: float | None = None,
    ) -> CalibrationResult:
        """The DZ from all samples so far (see :func:`deadband_zone`) and the trace."""
        if self._support_F is None:
            raise UsageError("calibration recorded no samples: is the mocap streaming?")
        cop_F = np.array(self._cop_F, dtype=float)
        dz_F = deadband_zone(
            cop_F, self._support_F, quantile, n_directions, margin, lateral_half_width
        )
        return CalibrationResult(
            dz_F=dz_F,
            support_F=self._support_F,
            t=np.array(self._t, dtype=float),
            cop_F=cop_F,
            excursions=self.excursions,
        )
