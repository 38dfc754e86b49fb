"""Admittance: exact discretisation against the closed-form mass–spring–damper, frames, reset."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio
import pytest
import scipy.linalg

from balancebot.control.admittance import Admittance, Bounds, Measured, zoh_gains
from balancebot.core.interfaces import Setpoint

DT = 0.002
M_P = np.array([10.0, 8.0, 12.0, 1.0, 0.8, 1.2])
R_WP = pinocchio.exp3(np.array([0.4, -1.1, 0.7]))  # an arbitrary principal frame


def pose(p_W, rotvec_W=(0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = pinocchio.exp3(np.asarray(rotvec_W, dtype=float))
    T[:3, 3] = p_W
    return T


T_REF = pose([0.6, -0.2, 0.9], [0.3, 0.2, -0.5])


def closed_form_step(m: float, d: float, k: float, force: float, t: np.ndarray) -> np.ndarray:
    """y(t) of m ÿ + d ẏ + k y = force from rest at y = 0."""
    if k == 0.0:
        return force / d * (t - m / d * (1.0 - np.exp(-d * t / m)))
    omega = np.sqrt(k / m)
    zeta = d / (2.0 * np.sqrt(k * m))
    y_ss = force / k
    if np.isclose(zeta, 1.0):
        return y_ss * (1.0 - np.exp(-omega * t) * (1.0 + omega * t))
    if zeta < 1.0:
        omega_d = omega * np.sqrt(1.0 - zeta**2)
        shape = np.cos(omega_d * t) + zeta / np.sqrt(1.0 - zeta**2) * np.sin(omega_d * t)
        return y_ss * (1.0 - np.exp(-zeta * omega * t) * shape)
    root = np.sqrt(zeta**2 - 1.0)
    s1, s2 = -omega * (zeta - root), -omega * (zeta + root)
    return y_ss * (1.0 + (s2 * np.exp(s1 * t) - s1 * np.exp(s2 * t)) / (s1 - s2))


def principal_error(T_W_d: np.ndarray, T_W_ref: np.ndarray, R_WP: np.ndarray) -> np.ndarray:
    """(6,) pose error x_d − x_ref in principal coordinates."""
    error_W = np.concatenate(
        (T_W_d[:3, 3] - T_W_ref[:3, 3], pinocchio.log3(T_W_d[:3, :3] @ T_W_ref[:3, :3].T))
    )
    return np.concatenate((R_WP.T @ error_W[:3], R_WP.T @ error_W[3:]))


def run_step(axis: int, zeta: float, k: float, R_WP: np.ndarray, duration_s: float = 2.0):
    """Step of 20 N (2 N·m) along principal axis ``axis``; returns (t, y along all axes)."""
    k_p = np.full(6, k)
    d_p = 2.0 * zeta * np.sqrt(k_p * M_P) if k > 0 else np.full(6, 100.0)
    setpoint = Setpoint(T_REF, R_WP, M_P, d_p, k_p)
    magnitude = 20.0 if axis < 3 else 2.0
    H = scipy.linalg.block_diag(R_WP, R_WP)
    wrench_W = H @ (magnitude * np.eye(6)[axis])
    admittance = Admittance(DT)
    admittance.reset(T_REF)
    n = int(round(duration_s / DT))
    ys = np.array(
        [principal_error(admittance.step(wrench_W, setpoint).T_W_d, T_REF, R_WP) for _ in range(n)]
    )
    t = DT * np.arange(1, n + 1)
    expected = closed_form_step(M_P[axis], d_p[axis], k_p[axis], magnitude, t)
    return ys, expected


@pytest.mark.parametrize("zeta", [0.3, 1.0, 2.5], ids=["under", "critical", "over"])
@pytest.mark.parametrize("axis", range(6))
def test_step_response_matches_closed_form(axis: int, zeta: float) -> None:
    k = 900.0 if axis < 3 else 90.0
    ys, expected = run_step(axis, zeta, k, R_WP)
    scale = np.max(np.abs(expected))
    # The spec asks for 1 %; the zero-order-hold update is exact, so far tighter holds.
    assert np.max(np.abs(ys[:, axis] - expected)) < 1e-6 * scale
    others = np.delete(ys, axis, axis=1)
    assert np.max(np.abs(others)) < 1e-6 * scale  # the principal axes decouple


def test_same_response_along_p1_in_any_principal_frame() -> None:
    along_identity, expected = run_step(0, 0.7, 900.0, np.eye(3))
    along_rotated, _ = run_step(0, 0.7, 900.0, R_WP)
    np.testing.assert_allclose(along_rotated[:, 0], along_identity[:, 0], atol=1e-9)
    np.testing.assert_allclose(along_rotated[:, 0], expected, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("axis", range(6))
def test_free_axis_reaches_velocity_force_over_damping(axis: int) -> None:
    ys, expected = run_step(axis, 1.0, 0.0, R_WP, duration_s=4.0)
    np.testing.assert_allclose(ys[:, axis], expected, rtol=1e-6, atol=1e-9)
    velocity = (ys[-1, axis] - ys[-2, axis]) / DT
    magnitude = 20.0 if axis < 3 else 2.0
    assert velocity == pytest.approx(magnitude / 100.0, rel=1e-6)


def test_twist_output_is_the_steady_velocity() -> None:
    admittance = Admittance(DT)
    admittance.reset(T_REF)
    d_p = np.array([120.0, 120.0, 120.0, 10.0, 10.0, 10.0])
    setpoint = Setpoint(T_REF, np.eye(3), M_P, d_p, np.zeros(6))
    wrench_W = np.array([12.0, -6.0, 3.0, 0.5, -0.2, 0.1])
    for _ in range(2500):
        target = admittance.step(wrench_W, setpoint)
    np.testing.assert_allclose(target.twist_W, wrench_W / d_p, rtol=1e-9)


@pytest.mark.parametrize(
    ("m", "d", "k"),
    [(10, 120, 0), (10, 120, 900), (10, 2 * np.sqrt(9000), 900), (10, 2000, 900), (1, 0, 0),
     (1, 0, 100), (10, 190, 1e-6), (1, 1e-7, 0), (1, 10, 2e4)],
)  # fmt: skip
def test_zoh_gains_equal_the_matrix_exponential(m: float, d: float, k: float) -> None:
    A = np.array([[0.0, 1.0, 0.0], [-k / m, -d / m, 1.0 / m], [0.0, 0.0, 0.0]])
    E = scipy.linalg.expm(A * DT)
    alpha1, gamma1 = zoh_gains(np.array([m], float), np.array([d], float), np.array([k], float), DT)
    np.testing.assert_allclose(
        [alpha1[0], gamma1[0] / m, alpha1[0] / m], [E[0, 1], E[0, 2], E[1, 2]], rtol=1e-9
    )


def test_stiff_axis_is_stable_at_a_coarse_tick() -> None:
    admittance = Admittance(0.02)
    admittance.reset(np.eye(4))
    setpoint = Setpoint(np.eye(4), np.eye(3), np.ones(6), np.full(6, 10.0), np.full(6, 1e6))
    for _ in range(500):
        target = admittance.step(np.full(6, 100.0), setpoint)
    np.testing.assert_allclose(target.T_W_d[:3, 3], 1e-4, rtol=1e-6)


def test_reset_is_bumpless() -> None:
    T_W_handle = pose([0.5, 0.1, 1.0], [0.1, -0.4, 0.9])
    admittance = Admittance(DT)
    admittance.reset(T_W_handle)
    transparent = Setpoint(T_REF, R_WP, M_P, np.full(6, 50.0), np.zeros(6))
    held = Setpoint(T_W_handle, R_WP, M_P, np.full(6, 50.0), np.full(6, 500.0))
    for setpoint in (transparent, held):
        for _ in range(100):
            target = admittance.step(np.zeros(6), setpoint)
        np.testing.assert_allclose(target.T_W_d, T_W_handle, atol=1e-12)
        np.testing.assert_allclose(target.twist_W, 0.0, atol=1e-12)


def test_reset_clears_the_velocity() -> None:
    admittance = Admittance(DT)
    admittance.reset(T_REF)
    setpoint = Setpoint(T_REF, np.eye(3), M_P, np.full(6, 50.0), np.zeros(6))
    for _ in range(50):
        target = admittance.step(np.full(6, 10.0), setpoint)
    admittance.reset(target.T_W_d)
    after = admittance.step(np.zeros(6), setpoint)
    np.testing.assert_allclose(after.T_W_d, target.T_W_d, atol=1e-12)
    np.testing.assert_allclose(after.twist_W, 0.0, atol=1e-12)


def test_extra_wrench_adds_to_the_human_wrench() -> None:
    setpoint = Setpoint(T_REF, R_WP, M_P, np.full(6, 50.0), np.full(6, 300.0))
    extra = np.array([1.0, -2.0, 3.0, 0.1, 0.2, -0.3])
    human = np.array([4.0, 0.5, -1.0, 0.0, 0.1, 0.2])
    split, summed = Admittance(DT), Admittance(DT)
    split.reset(T_REF)
    summed.reset(T_REF)
    with_extra = dataclasses.replace(setpoint, wrench_extra_W=extra)
    for _ in range(200):
        a = split.step(human, with_extra)
        b = summed.step(human + extra, setpoint)
    np.testing.assert_allclose(a.T_W_d, b.T_W_d, atol=1e-12)


def floor_setpoint(z_floor: float) -> Setpoint:
    return Setpoint(
        np.eye(4),
        np.eye(3),
        M_P,
        np.full(6, 120.0),
        np.zeros(6),
        floor_z_W=z_floor,
        floor_stiffness=2e4,
        floor_damping=400.0,
    )


def test_floor_holds_a_downward_push_at_the_static_depth() -> None:
    admittance = Admittance(DT)
    admittance.reset(pose([0.0, 0.0, 1.0]))
    for _ in range(3000):
        target = admittance.step(np.array([0.0, 0.0, -60.0, 0.0, 0.0, 0.0]), floor_setpoint(0.97))
    assert target.T_W_d[2, 3] == pytest.approx(0.97 - 60.0 / 2e4, abs=1e-7)
    assert abs(target.twist_W[2]) < 1e-7


def test_floor_never_pulls_down() -> None:
    """Above the floor, or leaving it, the motion is the free admittance's."""
    free, floored = Admittance(DT), Admittance(DT)
    start = pose([0.0, 0.0, 0.96])  # starts below a floor at 0.97, pushed up hard
    free.reset(start)
    floored.reset(start)
    no_floor = dataclasses.replace(floor_setpoint(0.97), floor_z_W=None)
    push_up = np.array([0.0, 0.0, 80.0, 0.0, 0.0, 0.0])
    gaps = []
    for _ in range(500):
        z_free = free.step(push_up, no_floor).T_W_d[2, 3]
        z_floored = floored.step(push_up, floor_setpoint(0.97)).T_W_d[2, 3]
        gaps.append(z_floored - z_free)
    assert min(gaps) >= -1e-12  # the floor only ever pushed up


def test_floor_needs_p3_vertical() -> None:
    admittance = Admittance(DT)
    admittance.reset(pose([0.0, 0.0, 0.9]))
    with pytest.raises(ValueError, match="p3"):
        admittance.step(np.zeros(6), dataclasses.replace(floor_setpoint(1.0), R_WP=R_WP))


def test_step_before_reset_is_an_error() -> None:
    with pytest.raises(RuntimeError):
        Admittance(DT).step(np.zeros(6), floor_setpoint(0.0))


# ---- bumpless crossfade and wind-up bounds ----------------------------------------------------


def _spring(T_ref: np.ndarray, k: float) -> Setpoint:
    m = np.array([10.0, 10.0, 10.0, 1.0, 1.0, 1.0])
    k_p = np.full(6, k) * m / m[0]
    return Setpoint(T_ref, np.eye(3), m, 2.0 * np.sqrt(k_p * m), k_p)


def test_a_crossfade_renders_the_weighted_sum_of_the_two_springs() -> None:
    """With weight w of the old setpoint the spring force is (1 − w)·new + w·old."""
    adm = Admittance(DT)
    adm.reset(pose([0.5, 0.0, 1.0]))
    new, old = _spring(pose([0.5, 0.0, 1.0]), 2000.0), _spring(pose([0.6, 0.0, 1.0]), 1500.0)
    for w in (0.0, 0.25, 0.5, 1.0):
        adm.reset(pose([0.55, 0.0, 1.0]))
        adm.step(np.zeros(6), new, fade=(old, w))
        expected = (1 - w) * 2000.0 * -0.05 + w * 1500.0 * 0.05
        assert adm.spring_force_W[0] == pytest.approx(expected)


def test_a_crossfade_moves_the_state_continuously() -> None:
    adm = Admittance(DT)
    adm.reset(pose([0.55, 0.0, 1.0]))
    new, old = _spring(pose([0.5, 0.0, 1.0]), 2000.0), _spring(pose([0.6, 0.0, 1.0]), 1500.0)
    n = 250
    forces, xs = [], []
    for i in range(2 * n):
        fade = (old, 1.0 - i / n) if i < n else None
        xs.append(adm.step(np.zeros(6), new, fade=fade).T_W_d[0, 3])
        forces.append(adm.spring_force_W[0])
    # N per tick: the fade's share (≈ 175 N over n ticks) plus k·v·dt, no jump at either end
    assert np.max(np.abs(np.diff(forces))) < 2.0
    assert xs[-1] == pytest.approx(0.5, abs=2e-3)


def _free(T_ref: np.ndarray) -> Setpoint:
    """The stable law: M = 10 kg, D = 120 N·s/m, no spring."""
    m = np.array([10.0, 10.0, 10.0, 1.0, 1.0, 1.0])
    return Setpoint(T_ref, np.eye(3), m, np.array([120.0] * 3 + [10.0] * 3), np.zeros(6))


def _bounds(**kw) -> Bounds:
    values = dict(tracking_m=0.05, tracking_rad=0.3, z_min_m=0.7, z_max_m=1.1, reach_m=0.9,
                  acceleration_m_s2=2.0)  # fmt: skip
    return Bounds(**{**values, **kw})


def test_x_d_stays_within_the_tracking_bound_of_a_stalled_handle() -> None:
    T_handle = pose([0.5, 0.0, 1.0])
    adm = Admittance(DT, _bounds())
    adm.reset(T_handle)
    free = _free(T_handle)
    measured = Measured(T_handle, np.zeros(2))
    for _ in range(1000):
        target = adm.step(np.array([200.0, 0, 0, 0, 0, 0]), free, measured)
    assert target.clamped
    assert np.linalg.norm(target.T_W_d[:3, 3] - T_handle[:3, 3]) == pytest.approx(0.05)
    assert target.twist_W[0] == pytest.approx(0.0, abs=1e-12)  # no velocity stored outward


def test_x_d_accelerates_at_most_at_its_bound_and_stops_within_it() -> None:
    adm = Admittance(DT, _bounds(tracking_m=10.0, reach_m=10.0))
    adm.reset(pose([0.5, 0.0, 1.0]))
    free = _free(pose([0.5, 0.0, 1.0]))
    v = []
    for i in range(1000):
        force = 90.0 if i < 500 else 0.0
        T = adm.step(np.array([force, 0, 0, 0, 0, 0]), free,
                     Measured(adm.T_W_d, np.zeros(2))).twist_W  # fmt: skip
        v.append(T[0])
    assert np.max(np.abs(np.diff(v))) <= 2.0 * DT + 1e-12
    assert v[499] == pytest.approx(90.0 / 120.0, rel=1e-3)  # the free law's speed is reached
    assert abs(v[-1]) < 1e-4  # braked within the bound, then the free decay (τ = M/D)


@pytest.mark.parametrize("force_z", [-80.0, 80.0])
def test_x_d_stays_within_the_height_bounds(force_z: float) -> None:
    adm = Admittance(DT, _bounds(tracking_m=10.0))
    adm.reset(pose([0.5, 0.0, 1.0]))
    free = _free(pose([0.5, 0.0, 1.0]))
    for _ in range(2000):
        target = adm.step(np.array([0, 0, force_z, 0, 0, 0]), free,
                          Measured(adm.T_W_d, np.zeros(2)))  # fmt: skip
    assert target.T_W_d[2, 3] == pytest.approx(0.7 if force_z < 0 else 1.1)
    assert target.clamped
