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

Handle inertia (acceleration forces) is not compensated. The per-tick arithmetic is on 3-vectors
of plain floats (:mod:`balancebot.core.vec3`).
"""

from __future__ import annotations

import math
import operator
from collections.abc import Sequence

import numpy as np

from balancebot.core.errors import DriverError
from balancebot.core.interfaces import WrenchReading
from balancebot.core.physics import GRAVITY_M_S2 as GRAVITY
from balancebot.core.profiles import WrenchSection
from balancebot.core.types import FloatArray
from balancebot.core.vec3 import Rows3, Vec3, cross, rotate, rotate_back, sub

_ZERO3 = (0.0, 0.0, 0.0)


def _low_pass(y: Vec3, x: Vec3, alpha: float) -> Vec3:
    """One step of the first-order filter, y + α (x − y)."""
    return (
        y[0] + alpha * (x[0] - y[0]),
        y[1] + alpha * (x[1] - y[1]),
        y[2] + alpha * (x[2] - y[2]),
    )


def _deadband_scale(norm: float, threshold: float) -> float:
    """The factor :func:`smooth_deadband` scales a vector of norm ``norm`` by."""
    if threshold <= 0.0:
        return 1.0
    if norm <= threshold:
        return 0.0
    if norm < 2.0 * threshold:
        return (norm - threshold) ** 2 / (2.0 * threshold) / norm
    return (norm - 1.5 * threshold) / norm


def _deadband3(v: Vec3, threshold: float) -> Vec3:
    """:func:`smooth_deadband` of a 3-vector of floats."""
    scale = _deadband_scale(math.hypot(*v), threshold)
    return _ZERO3 if scale == 0.0 else (v[0] * scale, v[1] * scale, v[2] * scale)


def smooth_deadband(vector: FloatArray, threshold: float) -> FloatArray:
    """Norm-based C¹ deadband: zero for ‖v‖ ≤ δ, ``(‖v‖ − δ)²/(2δ)`` up to 2δ, ``‖v‖ − 1.5δ`` above.

    The direction is kept; ``threshold`` δ = 0 passes the vector unchanged.

    With δ = 1 N: 0.5 N is dropped, 1.5 N gives 0.5²/2, 3 N gives 3 − 1.5:

    >>> [smooth_deadband(np.array([0.0, 0.0, f]), 1.0)[2].item() for f in (0.5, 1.5, 3.0)]
    [0.0, 0.125, 1.5]
    """
    vector = np.asarray(vector, dtype=float)
    scale = _deadband_scale(math.sqrt(vector.dot(vector)), threshold)
    return np.zeros(vector.shape) if scale == 0.0 else vector * scale


def unloaded_reading_S(R_W_S: FloatArray, wrench: WrenchSection) -> FloatArray:
    """What the sensor reads with the handle unloaded at orientation ``R_W_S`` [N; N·m] in S:
    ``f = R_W_Sᵀ·[0, 0, −m g]`` and ``τ = c_S × f`` (mass and CoM from the profile)."""
    force_S = rotate_back(R_W_S.tolist(), (0.0, 0.0, -wrench.handle_mass * GRAVITY))
    return np.array(force_S + cross(wrench.handle_com_S, force_S))


class WrenchProcessor:
    """Bias, gravity compensation, filter and deadband of the handle F/T sensor (see module)."""

    def __init__(self, wrench: WrenchSection, dt: float, p_S_handle: FloatArray):
        """``dt`` [s] the tick; ``p_S_handle`` (3,) [m] the point the hand wrench is taken about."""
        if dt <= 0.0:
            raise ValueError(f"dt must be > 0, got {dt}")
        self._section = wrench
        self._weight_W = (0.0, 0.0, -wrench.handle_mass * GRAVITY)
        self._com_S = tuple(float(c) for c in wrench.handle_com_S)
        self._p_S = tuple(float(c) for c in p_S_handle)
        self._range_S = (wrench.force_range,) * 3 + (wrench.torque_range,) * 3
        self._alpha = -math.expm1(-2.0 * math.pi * wrench.filter_cutoff_hz * dt)
        self._bias_S: tuple[Vec3, Vec3] | None = None  # force, torque
        self._filtered_W = (_ZERO3, _ZERO3)  # force, torque
        self._output_W = np.zeros(6)
        self.rejected = 0  # non-finite readings dropped
        self.last_good_t: float | None = None  # time stamp of the last accepted reading [s]

    @property
    def bias_S(self) -> FloatArray | None:
        """Sensor offset [N; N·m] in S, None until :meth:`set_bias`."""
        return None if self._bias_S is None else np.array(self._bias_S[0] + self._bias_S[1])

    def gravity_S(self, R_W_S: FloatArray) -> FloatArray:
        """The unloaded handle's reading [N; N·m] in S at orientation ``R_W_S``."""
        return unloaded_reading_S(R_W_S, self._section)

    def _gravity_S(self, R_W_S: Rows3) -> tuple[Vec3, Vec3]:
        """Force ``R_W_Sᵀ·weight_W`` and its moment ``c_S × force`` on plain floats."""
        force_S = rotate_back(R_W_S, self._weight_W)
        return force_S, cross(self._com_S, force_S)

    def set_bias(self, readings_S: Sequence[FloatArray] | FloatArray, R_W_S: FloatArray) -> None:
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
        peak_S = np.abs(samples_S).max(axis=0)
        if not (peak_S <= self._range_S).all():
            self._raise_out_of_range(peak_S)
        bias_S = (samples_S.mean(axis=0) - self.gravity_S(R_W_S)).tolist()
        self._bias_S = tuple(bias_S[:3]), tuple(bias_S[3:])
        self._filtered_W = (_ZERO3, _ZERO3)
        self._output_W = np.zeros(6)

    def update(self, reading: WrenchReading, R_W_S: FloatArray) -> FloatArray:
        """The human's wrench on the handle ``[f (N); τ (N·m)]`` in W about the handle point."""
        if self._bias_S is None:
            raise RuntimeError("WrenchProcessor.update() before set_bias()")
        raw_S = np.asarray(reading.wrench_S, dtype=float)
        if raw_S.shape != (6,):
            self.rejected += 1
            return self._output_W.copy()
        raw = raw_S.tolist()
        if not all(map(operator.le, map(abs, raw), self._range_S)):  # NaN fails it too
            if not all(map(math.isfinite, raw)):
                self.rejected += 1
                return self._output_W.copy()
            self._raise_out_of_range(raw_S)
        R = R_W_S.tolist()
        bias_force_S, bias_torque_S = self._bias_S
        weight_S, weight_torque_S = self._gravity_S(R)
        # the hand alone: w = wrench_S − bias_S − gravity_S(R_W_S), then τ_h = τ − p_S × f
        force_S = sub(sub(raw[:3], bias_force_S), weight_S)
        torque_S = sub(sub(raw[3:], bias_torque_S), weight_torque_S)
        torque_S = sub(torque_S, cross(self._p_S, force_S))
        force_W, torque_W = self._filtered_W
        force_W = _low_pass(force_W, rotate(R, force_S), self._alpha)
        torque_W = _low_pass(torque_W, rotate(R, torque_S), self._alpha)
        self._filtered_W = force_W, torque_W
        self._output_W = np.array(
            _deadband3(force_W, self._section.deadband_force)
            + _deadband3(torque_W, self._section.deadband_torque)
        )
        self.last_good_t = reading.t
        return self._output_W.copy()

    def _raise_out_of_range(self, raw_S: FloatArray) -> None:
        force, torque = np.abs(raw_S[:3]).max(), np.abs(raw_S[3:]).max()
        raise DriverError(
            f"F/T reading out of range: |f| {force:.1f} N (range {self._section.force_range}),"
            f" |τ| {torque:.2f} N·m (range {self._section.torque_range})"
        )
