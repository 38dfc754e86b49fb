"""Wrench processing: bias, gravity compensation, filter, deadband, frames, faults."""

from __future__ import annotations

import functools

import numpy as np
import pinocchio
import pytest
from hypothesis import given
from hypothesis import strategies as st

from balancebot.control.wrench import WrenchProcessor, smooth_deadband
from balancebot.core.errors import DriverError
from balancebot.core.interfaces import WrenchReading
from balancebot.core.physics import GRAVITY_M_S2 as GRAVITY
from balancebot.core.profiles import WrenchSection

DT = 0.002
SECTION = WrenchSection()
NO_DEADBAND = SECTION.model_copy(update={"deadband_force": 0.0, "deadband_torque": 0.0})
UNFILTERED = NO_DEADBAND.model_copy(update={"filter_cutoff_hz": 1e5})  # α = 1: output = input
P_S_HANDLE = np.array([0.0, 0.0, 0.1])
BIAS_S = np.array([3.0, -2.0, 5.0, 0.2, -0.1, 0.05])
R_TARE = pinocchio.exp3(np.array([0.2, -0.3, 0.1]))
UNLOADED = np.zeros(6)


def sensor_reading(R_W_S: np.ndarray, hand_W: np.ndarray = UNLOADED) -> np.ndarray:
    """What the sensor reads (S): bias + handle weight at its CoM + hand wrench at the handle."""
    weight_S = R_W_S.T @ np.array([0.0, 0.0, -SECTION.handle_mass * GRAVITY])
    hand_force_S = R_W_S.T @ hand_W[:3]
    hand_torque_S = R_W_S.T @ hand_W[3:]
    force_S = weight_S + hand_force_S
    torque_S = (
        np.cross(SECTION.handle_com_S, weight_S)
        + np.cross(P_S_HANDLE, hand_force_S)
        + hand_torque_S
    )
    return BIAS_S + np.concatenate((force_S, torque_S))


def tared(section: WrenchSection = SECTION) -> WrenchProcessor:
    processor = WrenchProcessor(section, DT, P_S_HANDLE)
    rng = np.random.default_rng(1)
    readings_S = sensor_reading(R_TARE) + 0.01 * rng.standard_normal((section.bias_samples, 6))
    processor.set_bias(readings_S, R_TARE)
    return processor


def settle(processor: WrenchProcessor, raw_S: np.ndarray, R_W_S: np.ndarray) -> np.ndarray:
    for i in range(400):
        out = processor.update(WrenchReading(i * DT, i, raw_S), R_W_S)
    return out


def test_bias_accounts_for_the_handle_weight_at_the_tare_orientation() -> None:
    np.testing.assert_allclose(tared().bias_S, BIAS_S, atol=2e-3)


@functools.cache
def unfiltered() -> WrenchProcessor:
    """One tared processor with α = 1 and no deadband: its output depends on the input only."""
    return tared(UNFILTERED)


rotations = st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3).map(
    lambda v: pinocchio.exp3(np.array(v))
)


@given(rotations)
def test_unloaded_handle_reads_zero_in_any_orientation(R_W_S: np.ndarray) -> None:
    out = unfiltered().update(WrenchReading(0.0, 0, sensor_reading(R_W_S)), R_W_S)
    np.testing.assert_allclose(out, 0.0, atol=5e-3)  # only the tare noise remains


@given(rotations, st.lists(st.floats(-50.0, 50.0), min_size=6, max_size=6))
def test_hand_wrench_recovered_in_W_in_any_orientation(R_W_S: np.ndarray, hand: list) -> None:
    hand_W = np.array(hand) * [1, 1, 1, 0.1, 0.1, 0.1]
    out = unfiltered().update(WrenchReading(0.0, 0, sensor_reading(R_W_S, hand_W)), R_W_S)
    np.testing.assert_allclose(out, hand_W, atol=5e-3)


def test_frame_transform_and_moment_shift_by_hand() -> None:
    """S turned 90° about z; 10 N along +x_W at the handle 0.1 m along z_S, 0.5 N·m about z."""
    section = NO_DEADBAND.model_copy(update={"handle_mass": 0.0})
    processor = WrenchProcessor(section, DT, P_S_HANDLE)
    R_W_S = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    processor.set_bias([np.zeros(6)] * section.bias_samples, R_W_S)
    # In S: f = (0, −10, 0); τ about the sensor = p × f + τ_h = (1, 0, 0) + (0, 0, 0.5).
    raw_S = np.array([0.0, -10.0, 0.0, 1.0, 0.0, 0.5])
    np.testing.assert_allclose(settle(processor, raw_S, R_W_S), [10, 0, 0, 0, 0, 0.5], atol=1e-12)


def test_filter_step_is_first_order_with_the_cutoff_time_constant() -> None:
    processor = tared(NO_DEADBAND)
    step_W = np.array([0.0, 20.0, 0.0, 0.0, 0.0, 0.0])
    raw_S = sensor_reading(R_TARE, step_W)
    tau = 1.0 / (2.0 * np.pi * SECTION.filter_cutoff_hz)
    ys = [processor.update(WrenchReading(n * DT, n, raw_S), R_TARE)[1] for n in range(1, 101)]
    expected = 20.0 * (1.0 - np.exp(-DT * np.arange(1, 101) / tau))
    np.testing.assert_allclose(ys, expected, atol=2e-3)  # tare noise only


@pytest.mark.parametrize(
    ("norm", "expected"),
    [(0.0, 0.0), (0.5, 0.0), (1.0, 0.0), (1.5, 0.125), (2.0, 0.5), (5.0, 3.5)],
)
def test_smooth_deadband_values(norm: float, expected: float) -> None:
    direction = np.array([0.6, 0.0, -0.8])
    np.testing.assert_allclose(smooth_deadband(norm * direction, 1.0), expected * direction)


def test_smooth_deadband_is_continuous_with_a_continuous_slope() -> None:
    norms = np.linspace(0.0, 4.0, 4001)
    out = np.array([smooth_deadband(np.array([n, 0.0, 0.0]), 1.0)[0] for n in norms])
    slope = np.diff(out) / np.diff(norms)
    assert np.max(np.abs(np.diff(out))) < 2e-3
    assert np.max(np.abs(np.diff(slope))) < 2e-3
    np.testing.assert_array_equal(smooth_deadband(np.array([1.0, 2.0]), 0.0), [1.0, 2.0])


def test_deadband_applies_to_force_and_torque_separately() -> None:
    processor = tared(SECTION.model_copy(update={"handle_mass": 0.0}))
    hand_W = np.array([0.0, 0.0, 0.8, 0.0, 0.5, 0.0])  # force inside 1 N, torque outside 0.2
    out = settle(processor, sensor_reading(R_TARE, hand_W), R_TARE)
    np.testing.assert_allclose(out[:3], 0.0)
    assert out[4] == pytest.approx(0.5 - 1.5 * SECTION.deadband_torque, abs=3e-3)


def test_out_of_range_is_a_driver_error() -> None:
    processor = tared()
    raw_S = sensor_reading(R_TARE)
    raw_S[2] = SECTION.force_range + 1.0
    with pytest.raises(DriverError, match="out of range"):
        processor.update(WrenchReading(0.0, 0, raw_S), R_TARE)
    raw_S = sensor_reading(R_TARE)
    raw_S[4] = -SECTION.torque_range - 1.0
    with pytest.raises(DriverError, match="out of range"):
        processor.update(WrenchReading(0.0, 0, raw_S), R_TARE)


def test_non_finite_reading_is_rejected_and_counted() -> None:
    processor = tared(NO_DEADBAND)
    good = processor.update(WrenchReading(1.0, 1, sensor_reading(R_TARE, np.full(6, 3.0))), R_TARE)
    bad_S = np.full(6, np.nan)
    held = processor.update(WrenchReading(1.002, 2, bad_S), R_TARE)
    np.testing.assert_array_equal(held, good)
    assert processor.rejected == 1
    assert processor.last_good_t == 1.0


def test_tare_needs_enough_samples_and_update_needs_a_tare() -> None:
    processor = WrenchProcessor(SECTION, DT, P_S_HANDLE)
    with pytest.raises(RuntimeError):
        processor.update(WrenchReading(0.0, 0, np.zeros(6)), np.eye(3))
    with pytest.raises(ValueError, match="readings at rest"):
        processor.set_bias([np.zeros(6)], np.eye(3))
