"""Handle wrench processing: raw F/T reading in S → the human's wrench on the handle in W.

Sensor convention: ``wrench_S`` is the wrench the handle (tool side) exerts on the sensor, in S,
moments about the sensor origin: an unloaded handle reads its weight ``R_W_Sᵀ·[0, 0, −m g]`` at
its CoM ``c_S``, and a hand force f at the handle point ``p_S`` adds ``[f; p_S × f]``. Per tick:

1. reject non-finite readings (counted in ``rejected``; the last output is returned and
   ``last_good_t`` is not advanced, so the loop's F/T staleness watchdog sees them as missing);
2. range check of the raw reading per channel against ``force_range``/``torque_range``: beyond
   it the sensor is saturated or faulty and :class:`DriverError` is raised (controlled stop);
3. ``w = wrench_S − bias_S − gravity_S(R_W_S)`` (handle weight at the current orientation);
4. moment shifted to the handle point, ``τ_h = τ − p_S × f``, and rotated to W;
5. first-order low-pass at ``filter_cutoff_hz`` (exact discretisation, per W component);
6. :func:`smooth_deadband` on the force and torque norms separately.

Handle inertia (acceleration forces) is not compensated.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pinocchio
from scipy.constants import g as GRAVITY

from balancebot.errors import DriverError
from balancebot.interfaces import WrenchReading
from balancebot.profiles import WrenchSection


def smooth_deadband(vector: np.ndarray, threshold: float) -> np.ndarray:
    """Norm-based C¹ deadband: zero for ‖v‖ ≤ δ, ``(‖v‖ − δ)²/(2δ)`` up to 2δ, ``‖v‖ − 1.5δ`` above.

    The direction is kept; ``threshold`` δ = 0 passes the vector unchanged.
    """
    if threshold <= 0.0:
        return np.array(vector, dtype=float)
    norm = math.sqrt(vector.dot(vector))
    if norm <= threshold:
        return np.zeros_like(vector)
    if norm < 2.0 * threshold:
        shrunk = (norm - threshold) ** 2 / (2.0 * threshold)
    else:
        shrunk = norm - 1.5 * threshold
    return vector * (shrunk / norm)


class WrenchProcessor:
    """Bias, gravity compensation, filter and deadband of the handle F/T sensor (see module)."""

    def __init__(self, wrench: WrenchSection, dt: float, p_S_handle: np.ndarray):
        """``dt`` [s] the tick; ``p_S_handle`` (3,) [m] the point the hand wrench is taken about."""
        if dt <= 0.0:
            raise ValueError(f"dt must be > 0, got {dt}")
        self._section = wrench
        self._weight_W = np.array([0.0, 0.0, -wrench.handle_mass * GRAVITY])
        self._com_skew_S = pinocchio.skew(np.array(wrench.handle_com_S, dtype=float))
        self._p_skew_S = pinocchio.skew(np.array(p_S_handle, dtype=float))
        self._range_S = np.repeat([wrench.force_range, wrench.torque_range], 3)
        self._alpha = -np.expm1(-2.0 * np.pi * wrench.filter_cutoff_hz * dt)
        self._bias_S: np.ndarray | None = None
        self._filtered_W = np.zeros(6)
        self._output_W = np.zeros(6)
        self.rejected = 0  # non-finite readings dropped
        self.last_good_t: float | None = None  # time stamp of the last accepted reading [s]

    @property
    def bias_S(self) -> np.ndarray | None:
        """Sensor offset [N; N·m] in S, None until :meth:`set_bias`."""
        return None if self._bias_S is None else self._bias_S.copy()

    def gravity_S(self, R_W_S: np.ndarray) -> np.ndarray:
        """The unloaded handle's reading [N; N·m] in S at orientation ``R_W_S``."""
        force_S = R_W_S.T.dot(self._weight_W)
        return np.concatenate((force_S, self._com_skew_S.dot(force_S)))

    def set_bias(self, readings_S: Sequence[np.ndarray] | np.ndarray, R_W_S: np.ndarray) -> None:
        """Tare from ≥ ``bias_samples`` raw ``wrench_S`` (6,) taken at rest, handle unloaded.

        ``bias_S = mean(wrench_S) − gravity_S(R_W_S)``; the filter restarts from zero.
        """
        samples_S = np.asarray(readings_S, dtype=float).reshape(-1, 6)
        if len(samples_S) < self._section.bias_samples:
            raise ValueError(
                f"bias needs {self._section.bias_samples} readings at rest, got {len(samples_S)}"
            )
        if not np.all(np.isfinite(samples_S)):
            raise DriverError("non-finite F/T readings while taring the handle sensor")
        self._check_range(np.abs(samples_S).max(axis=0))
        self._bias_S = samples_S.mean(axis=0) - self.gravity_S(R_W_S)
        self._filtered_W = np.zeros(6)
        self._output_W = np.zeros(6)

    def update(self, reading: WrenchReading, R_W_S: np.ndarray) -> np.ndarray:
        """The human's wrench on the handle ``[f (N); τ (N·m)]`` in W about the handle point."""
        if self._bias_S is None:
            raise RuntimeError("WrenchProcessor.update() before set_bias()")
        raw_S = np.asarray(reading.wrench_S, dtype=float)
        if raw_S.shape != (6,) or not np.isfinite(raw_S).all():
            self.rejected += 1
            return self._output_W.copy()
        self._check_range(raw_S)
        human_S = raw_S - self._bias_S - self.gravity_S(R_W_S)
        force_S = human_S[:3]
        torque_S = human_S[3:] - self._p_skew_S.dot(force_S)
        wrench_W = np.concatenate((R_W_S.dot(force_S), R_W_S.dot(torque_S)))
        self._filtered_W += self._alpha * (wrench_W - self._filtered_W)
        self._output_W = np.concatenate(
            (
                smooth_deadband(self._filtered_W[:3], self._section.deadband_force),
                smooth_deadband(self._filtered_W[3:], self._section.deadband_torque),
            )
        )
        self.last_good_t = reading.t
        return self._output_W.copy()

    def _check_range(self, raw_S: np.ndarray) -> None:
        if (np.abs(raw_S) > self._range_S).any():
            force, torque = np.abs(raw_S[:3]).max(), np.abs(raw_S[3:]).max()
            raise DriverError(
                f"F/T reading out of range: |f| {force:.1f} N (range {self._section.force_range}),"
                f" |τ| {torque:.2f} N·m (range {self._section.torque_range})"
            )
