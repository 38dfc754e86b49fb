"""Deadband zone calibration from synthetic oscillation traces with known extremes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from balancebot.balance.calibration import CalibrationRecorder, deadband_zone
from balancebot.core.errors import UsageError
from balancebot.core.feet import nominal_support_F
from balancebot.core.geometry import is_convex_ccw, signed_distance
from balancebot.core.interfaces import HumanSample
from balancebot.core.profiles import DzSection, SubjectProfile, load_subject, write_subject

FORWARD, BACKWARD, LATERAL = 0.08, 0.04, 0.06  # m, the known extremes in F
SUBJECT = SubjectProfile(
    id="cal", mass=70.0, height=1.75, sex="m", foot_length=0.26, foot_width=0.10
)
SUPPORT_F = nominal_support_F(SUBJECT)  # x from −0.0598 (heels) to 0.2002 (toes), |y| ≤ 0.25


def oscillation_trace(forward: float = FORWARD, seed: int = 0) -> np.ndarray:
    """CoP (N, 2) in F: sagittal sway between −BACKWARD and +forward, lateral sway ±LATERAL,
    then a slow circle through the four extremes, 1 mm noise and a few large outliers."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 60.0, 6000)
    mid, amp = 0.5 * (forward - BACKWARD), 0.5 * (forward + BACKWARD)
    sag = np.column_stack((mid + amp * np.sin(2 * np.pi * 0.25 * t), 0.0 * t))
    lat = np.column_stack((0.0 * t, LATERAL * np.sin(2 * np.pi * 0.25 * t)))
    a = np.linspace(0.0, 4 * np.pi, 3000)
    circle = np.column_stack((mid + amp * np.cos(a), LATERAL * np.sin(a)))
    cop = np.concatenate((sag, lat, circle)) + rng.normal(0.0, 0.001, (15000, 2))
    outliers = [(0.18, 0.0), (-0.05, 0.02), (0.02, 0.2), (0.03, -0.2), (0.15, 0.1), (-0.05, -0.1)]
    cop[rng.choice(len(cop), len(outliers), replace=False)] = outliers
    return cop


def test_dz_matches_the_known_extremes_despite_outliers() -> None:
    dz = deadband_zone(oscillation_trace(), SUPPORT_F)
    assert is_convex_ccw(dz)
    assert dz[:, 0].max() == pytest.approx(FORWARD, abs=0.005)
    assert dz[:, 0].min() == pytest.approx(-BACKWARD, abs=0.005)
    assert dz[:, 1].max() == pytest.approx(LATERAL, abs=0.005)
    assert dz[:, 1].min() == pytest.approx(-LATERAL, abs=0.005)
    assert all(signed_distance(SUPPORT_F, v) <= 1e-12 for v in dz)


def test_dz_without_robust_quantile_is_pulled_by_outliers() -> None:
    dz = deadband_zone(oscillation_trace(), SUPPORT_F, quantile=1.0)
    assert dz[:, 0].max() > FORWARD + 0.05  # the 0.18 m outlier counts when nothing is robust


def test_excursions_beyond_the_support_are_clipped_to_it() -> None:
    toe = SUPPORT_F[:, 0].max()
    dz = deadband_zone(oscillation_trace(forward=0.30), SUPPORT_F)
    assert dz[:, 0].max() == pytest.approx(toe, abs=1e-12)
    assert all(signed_distance(SUPPORT_F, v) <= 1e-12 for v in dz)
    shrunk = deadband_zone(oscillation_trace(forward=0.30), SUPPORT_F, margin=0.01)
    assert shrunk[:, 0].max() == pytest.approx(toe - 0.01, abs=1e-12)
    assert is_convex_ccw(shrunk)


def test_dz_survives_the_subject_profile(tmp_path) -> None:
    """Written with rounded coordinates and read back, the DZ still validates as convex ccw."""
    for seed in range(5):
        dz = deadband_zone(oscillation_trace(seed=seed), SUPPORT_F, n_directions=32)
        cal = SUBJECT.model_copy(update={"dz": DzSection(polygon=dz.tolist())})
        back = load_subject(write_subject(cal, tmp_path / f"s{seed}.toml"))
        np.testing.assert_allclose(back.dz.polygon_F, dz, atol=1e-5)


def test_bad_calibrations_are_refused() -> None:
    with pytest.raises(UsageError, match="at least"):
        deadband_zone(np.zeros((3, 2)), SUPPORT_F)
    with pytest.raises(UsageError, match="empty deadband zone"):
        deadband_zone(np.full((100, 2), 1.0), SUPPORT_F)
    with pytest.raises(ValueError, match="quantile"):
        deadband_zone(oscillation_trace(), SUPPORT_F, quantile=0.3)
    with pytest.raises(UsageError, match="no samples"):
        CalibrationRecorder(SUBJECT).finish()


def assert_same_polygon(a: np.ndarray, b: np.ndarray) -> None:
    """Same vertices in the same cyclic (ccw) order, whichever vertex comes first."""
    assert a.shape == b.shape
    start = int(np.argmin(np.hypot(*(b - a[0]).T)))
    np.testing.assert_allclose(np.roll(b, -start, axis=0), a, atol=1e-9)


def _foot(x: float, y: float, yaw: float) -> np.ndarray:
    T = np.eye(4)
    c, s = math.cos(yaw), math.sin(yaw)
    T[:2, :2] = ((c, -s), (s, c))
    T[:3, 3] = (x, y, 0.08)
    return T


def test_recorder_converts_into_the_feet_frame_of_each_sample() -> None:
    """The person stands rotated and shifted in W and shuffles once: the DZ in F is the same."""
    cop_F = oscillation_trace()
    rec = CalibrationRecorder(SUBJECT)
    for k, (x, y) in enumerate(cop_F):
        ox, oy, yaw = (1.0, -0.5, 0.6) if k < 7000 else (1.02, -0.49, 0.65)
        c, s = math.cos(yaw), math.sin(yaw)
        left = _foot(ox - s * 0.1, oy + c * 0.1, yaw)
        right = _foot(ox + s * 0.1, oy - c * 0.1, yaw)
        com_W = np.array((ox + c * x - s * y, oy + s * x + c * y, 0.95))
        excursions = rec.ingest(HumanSample(0.004 * k, k, com_W, left, right))
    result = rec.finish()
    np.testing.assert_allclose(result.cop_F, cop_F, atol=1e-12)
    assert_same_polygon(result.support_F, SUPPORT_F)
    assert_same_polygon(result.dz_F, deadband_zone(cop_F, SUPPORT_F))
    assert result.t.shape == (len(cop_F),)
    # live feedback: raw maxima so far, outliers included, in cm
    assert excursions.forward_cm == pytest.approx(100 * cop_F[:, 0].max())
    assert excursions.backward_cm == pytest.approx(-100 * cop_F[:, 0].min())
    assert excursions.left_cm == pytest.approx(100 * cop_F[:, 1].max())
    assert excursions.right_cm == pytest.approx(-100 * cop_F[:, 1].min())
    assert result.excursions == excursions


def test_sagittal_calibration_takes_the_lateral_extent_given() -> None:
    """A forward/backward-only sway (+8 cm, −4 cm) with a 5 cm lateral half-width."""
    t = np.linspace(0.0, 30.0, 3000)
    cop_F = np.column_stack((0.02 + 0.06 * np.sin(t), np.full_like(t, 0.01)))
    support_F = np.array([[-0.06, -0.15], [0.2, -0.15], [0.2, 0.15], [-0.06, 0.15]])
    dz_F = deadband_zone(cop_F, support_F, quantile=1.0, lateral_half_width=0.05)
    assert dz_F[:, 0].max() == pytest.approx(0.08, abs=1e-4)
    assert dz_F[:, 0].min() == pytest.approx(-0.04, abs=1e-4)
    assert dz_F[:, 1].max() == pytest.approx(0.06, abs=1e-9)
    assert dz_F[:, 1].min() == pytest.approx(-0.04, abs=1e-9)
