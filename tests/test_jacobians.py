"""Hand-written Jacobians and derivatives against central finite differences, and the physics
each one serves: the simulated person's arm, hand stiffness, hand and CoM velocities and lean
reference; the extrapolated CoM; the registration's least-squares fit; the IK's braking gain;
the force deadband's slope.

Finite differences are central, ``(f(x + h) − f(x − h)) / 2h``: truncation ``h²·|f'''|/6`` and
rounding ``ε·|f|/h`` (ε ≈ 2e-16). Each tolerance below is stated against those two and against
the size of the error a wrong term would make.
"""

from __future__ import annotations

import math

import numpy as np
import pybullet as pb
import pytest
from pybullet_utils.bullet_client import BulletClient

from balancebot.balance.estimator import BalanceEstimator
from balancebot.balance.registration import fit_planar, fit_translation, pose2, residual
from balancebot.control.wholebody import WholeBody
from balancebot.control.wrench import smooth_deadband
from balancebot.core.interfaces import HumanSample, RobotState, Target
from balancebot.core.physics import GRAVITY_M_S2 as G
from balancebot.core.profiles import BalanceSection, load_robot, load_subject
from balancebot.robot.model import URDF_PATH, base_q_for_handle
from balancebot.sim.behaviour import PersonCommand
from balancebot.sim.body_kinematics import arm_jacobian
from balancebot.sim.person import Person
from balancebot.sim.population import draw_population

PHYSICS_DT_S = 0.001
CONFIGS = 40  # random configurations per body
# Two women and two men, the lightest to the heaviest body of the seeded cohort.
SUBJECTS = draw_population(0)[::3]


@pytest.fixture(scope="module")
def people():
    """One person per subject, each in its own PyBullet world (gravity on, no robot)."""
    clients, persons = [], []
    for vs in SUBJECTS:
        client = BulletClient(pb.DIRECT)
        client.setGravity(0.0, 0.0, -G)
        client.setTimeStep(PHYSICS_DT_S)
        clients.append(client)
        persons.append(
            Person(client, vs.profile, vs.person, PHYSICS_DT_S, np.random.default_rng(0))
        )
    yield persons
    for client in clients:
        client.disconnect()


def set_state(p: Person, q_rad, qd_rad_s=(0.0, 0.0, 0.0)) -> None:
    """Joint positions (lean, shoulder, elbow) and rates into the world, read back."""
    for joint, (q, qd) in enumerate(zip(q_rad, qd_rad_s, strict=True)):
        p.client.resetJointState(p.id, joint, float(q), float(qd))
    p.read()


def random_configs(rng: np.random.Generator, n: int = CONFIGS) -> np.ndarray:
    """(n, 3) lean ±0.2, shoulder ±0.7, elbow 0.2–2.6 rad: the whole reach short of a
    straight (singular) arm."""
    return rng.uniform((-0.2, -0.7, 0.2), (0.2, 0.7, 2.6), size=(n, 3))


def p_hand_xz_W(p: Person, q_rad) -> np.ndarray:
    """Hand (grip point) x, z [m] in W at the joint positions q."""
    set_state(p, q_rad)
    return np.array(p.hand_W()[0])[[0, 2]]


def com_xz_W(p: Person, q_rad) -> np.ndarray:
    """Whole-body CoM x, z [m] in W at the joint positions q."""
    set_state(p, q_rad)
    return np.array(p.com_xz()[:2])


# -- the person's arm -----------------------------------------------------------------------------

# Positions ~1 m, Jacobians ~0.5 m/rad, curvature ≲ 1 m/rad³: at h = 1e-5 rad truncation ~2e-11
# and rounding ~2e-11 m/rad; a missing or mis-signed term would be ~0.1 m/rad.
H_RAD = 1e-5
ATOL_M_RAD = 1e-8


def test_the_arm_jacobian_is_the_derivative_of_the_hand_position(people) -> None:
    rng = np.random.default_rng(11)
    for p in people:
        for q in random_configs(rng):
            fd = np.column_stack(
                [
                    (p_hand_xz_W(p, q + H_RAD * e) - p_hand_xz_W(p, q - H_RAD * e)) / (2 * H_RAD)
                    for e in np.eye(3)[1:]  # shoulder, elbow
                ]
            )
            j = np.array(arm_jacobian(p.body, *q)).reshape(2, 2)
            np.testing.assert_allclose(j, fd, rtol=0, atol=ATOL_M_RAD)


def test_the_hand_and_com_velocities_are_the_derivatives_of_their_positions(people) -> None:
    """``hand_W`` and ``com_xz`` velocities at (q, q̇) against ``(x(q + h q̇) − x(q − h q̇))/2h``:
    all three joints, the lean included."""
    rng = np.random.default_rng(12)
    for p in people:
        for q in random_configs(rng):
            qd = rng.uniform(-1.0, 1.0, 3)  # rad/s
            set_state(p, q, qd)
            v_hand = np.array(p.hand_W()[1])
            _, _, vx, vz = p.com_xz()
            fd_hand = (p_hand_xz_W(p, q + H_RAD * qd) - p_hand_xz_W(p, q - H_RAD * qd)) / (
                2 * H_RAD
            )
            fd_com = (com_xz_W(p, q + H_RAD * qd) - com_xz_W(p, q - H_RAD * qd)) / (2 * H_RAD)
            np.testing.assert_allclose(v_hand[[0, 2]], fd_hand, rtol=0, atol=ATOL_M_RAD)
            assert v_hand[1] == 0.0  # sagittal
            np.testing.assert_allclose((vx, vz), fd_com, rtol=0, atol=ATOL_M_RAD)


def test_the_hand_stiffness_is_the_joint_stiffness_seen_through_the_arm_jacobian(people) -> None:
    """``J⁻ᵀ K_q J⁻¹`` is symmetric, positive definite and the inverse of the hand compliance
    ``J K_q⁻¹ Jᵀ`` (a hand force F turns the joints by ``K_q⁻¹ Jᵀ F``, the hand by J times that)."""
    rng = np.random.default_rng(13)
    for p in people:
        a = p.params.arm
        k_q = np.diag([a.shoulder_stiffness_Nm_rad, a.elbow_stiffness_Nm_rad])
        for q in random_configs(rng):
            set_state(p, q)
            k_hand = p.hand_stiffness_W()
            j = np.array(arm_jacobian(p.body, *q)).reshape(2, 2)
            compliance = j @ np.linalg.inv(k_q) @ j.T
            # relative to 1: only the rounding of a 2×2 inverse (condition ≲ 1e3 here)
            np.testing.assert_allclose(k_hand @ compliance, np.eye(2), rtol=0, atol=1e-9)
            np.testing.assert_allclose(k_hand, k_hand.T, rtol=1e-9, atol=0)
            assert np.all(np.linalg.eigvalsh(k_hand) > 0.0)


def arm_spring_force_N(p: Person, q_rad, k_q: np.ndarray) -> np.ndarray:
    """Hand force (x, z) [N] that the arm's joint springs ``k_q`` about its posture hold at
    q = (lean, shoulder, elbow): ``J⁻ᵀ K_q (q − q0)``."""
    a = p.params.arm
    d_arm = np.array(q_rad[1:]) - (a.shoulder_rad, a.elbow_rad)
    j = np.array(arm_jacobian(p.body, *q_rad)).reshape(2, 2)
    return np.linalg.solve(j.T, k_q @ d_arm)


def test_the_hand_stiffness_is_the_derivative_of_the_arm_spring_force(people) -> None:
    """About the posture q0 the relaxed arm holds the hand force ``F(q) = J(q)⁻ᵀ K_q (q − q0)``
    (its joint springs; gravity is compensated). Its finite-difference derivative with respect
    to the hand position, ``(∂F/∂q)(∂x/∂q)⁻¹`` at q0, is ``hand_stiffness_W()``."""
    rng = np.random.default_rng(14)
    for p in people:
        a = p.params.arm
        k_q = np.diag([a.shoulder_stiffness_Nm_rad, a.elbow_stiffness_Nm_rad])
        arm0 = np.array([a.shoulder_rad, a.elbow_rad])
        for lean in rng.uniform(-0.2, 0.2, 10):
            q_plus = [(lean, *(arm0 + d)) for d in H_RAD * np.eye(2)]
            q_minus = [(lean, *(arm0 - d)) for d in H_RAD * np.eye(2)]
            dF_dq = np.column_stack(
                [
                    (arm_spring_force_N(p, qp, k_q) - arm_spring_force_N(p, qm, k_q)) / (2 * H_RAD)
                    for qp, qm in zip(q_plus, q_minus, strict=True)
                ]
            )
            dx_dq = np.column_stack(
                [
                    (p_hand_xz_W(p, qp) - p_hand_xz_W(p, qm)) / (2 * H_RAD)
                    for qp, qm in zip(q_plus, q_minus, strict=True)
                ]
            )
            set_state(p, (lean, *arm0))
            k_hand = p.hand_stiffness_W()
            # the differences' relative rounding ε/h ≈ 1e-11 against rtol 1e-6; a wrong term in
            # J or a missing J⁻ᵀ would be off by tens of per cent
            np.testing.assert_allclose(dF_dq @ np.linalg.inv(dx_dq), k_hand, rtol=1e-6, atol=1e-4)


def test_the_velocities_are_the_time_derivatives_along_a_simulated_motion(people) -> None:
    """The person leans toward a new reference and a hand force bends the arm: at every physics
    step the hand's and the CoM's displacement over the step equals the velocity PyBullet
    integrated it with (semi-implicit Euler: ``q⁺ = q + dt·q̇⁺``)."""
    p = people[1]
    cmd = PersonCommand(com_x_ref_m=p.limits.quiet_x_m + 0.03)
    force_N = (-6.0, 0.0, 2.0)
    a = p.params.arm
    set_state(p, (p.lean_reference(p.limits.quiet_x_m, 0.0)[0], a.shoulder_rad, a.elbow_rad))
    positions, velocities, rates = [], [], []
    for step in range(800):
        held = step >= 200
        if held:
            p.client.applyExternalForce(p.id, 2, force_N, p.hand_W()[0], pb.WORLD_FRAME)
        p.control(cmd, force_N if held else (0.0, 0.0, 0.0))
        p.client.stepSimulation()
        p.read()
        (hx, _, hz), (hvx, _, hvz) = p.hand_W()
        x, z, vx, vz = p.com_xz()
        positions.append((hx, hz, x, z))
        velocities.append((hvx, hvz, vx, vz))
        rates.append(np.abs(p.qd).sum())
    positions, velocities = np.array(positions), np.array(velocities)
    per_step = np.diff(positions, axis=0) / PHYSICS_DT_S
    # The step's chord against the end-point Jacobian: ≤ dt·L·|q̇|² (L ≈ 1.5 m, the body and arm
    # lengths); a wrong velocity term would be off by the order of the speed itself.
    bound = PHYSICS_DT_S * 1.5 * max(rates) ** 2
    assert np.max(np.abs(velocities)) > 50 * bound  # the motion is not trivial
    np.testing.assert_allclose(per_step, velocities[1:], rtol=0, atol=bound)


def test_the_lean_rate_is_the_derivative_of_the_lean_for_the_com(people) -> None:
    """``lean_reference(x, v)``: the rate is ``(∂θ/∂x)·v``, and the body placed there with that
    rate (arm still) has its CoM at x moving at v."""
    rng = np.random.default_rng(15)
    h_m = 1e-6  # θ ≈ x/0.9 m: truncation ~1e-13, rounding ~1e-10 rad/m
    for p in people:
        lim = p.limits
        a = p.params.arm
        for x in rng.uniform(lim.heel_x_m, lim.toe_x_m, 20):
            v = rng.uniform(-0.2, 0.2)
            lean, rate = p.lean_reference(x, v)
            dlean_dx = (p.lean_reference(x + h_m, 0.0)[0] - p.lean_reference(x - h_m, 0.0)[0]) / (
                2 * h_m
            )
            assert rate == pytest.approx(dlean_dx * v, rel=1e-7, abs=1e-10)
            set_state(p, (lean, a.shoulder_rad, a.elbow_rad), (rate, 0.0, 0.0))
            com_x, _, com_vx, _ = p.com_xz()
            assert (com_x, com_vx) == pytest.approx((x, v), abs=1e-12)


# -- the extrapolated CoM -------------------------------------------------------------------------


def xcom_estimator() -> BalanceEstimator:
    """The demo subject's estimator with the extrapolated CoM on."""
    return BalanceEstimator(load_subject(), BalanceSection(use_xcom=True), mocap_stale_s=1.0)


def sample(t: float, com_W, com_vel_W=None) -> HumanSample:
    left, right = np.eye(4), np.eye(4)
    left[:3, 3], right[:3, 3] = (0.0, 0.1, 0.08), (0.0, -0.1, 0.08)
    vel = None if com_vel_W is None else np.asarray(com_vel_W, dtype=float)
    return HumanSample(t, round(t * 240), np.asarray(com_W, dtype=float), left, right, vel)


def test_the_xcom_follows_the_linear_inverted_pendulum() -> None:
    """Hof (2005): along the linear inverted pendulum ``ẍ = ω0²(x − p)`` (CoM height l fixed,
    CoP p fixed) the estimator's ξ = x + v/ω0 obeys ``ξ̇ = ω0 (ξ − p)``, checked by a central
    difference in time of the estimator's own output."""
    rng = np.random.default_rng(16)
    for _ in range(10):
        l_m = rng.uniform(0.8, 1.1)
        w = math.sqrt(G / l_m)
        p = rng.uniform(-0.03, 0.06, 2)
        x0, v0 = rng.uniform(-0.02, 0.05, 2), rng.uniform(-0.05, 0.05, 2)

        def xcom(t: float, l_m=l_m, w=w, p=p, x0=x0, v0=v0) -> np.ndarray:
            x = p + (x0 - p) * math.cosh(w * t) + v0 / w * math.sinh(w * t)
            v = (x0 - p) * w * math.sinh(w * t) + v0 * math.cosh(w * t)
            est = xcom_estimator()
            return est.update(sample(t, (*x, l_m), (*v, 0.0)), t).cop_W.copy()

        t, h_s = rng.uniform(0.0, 0.5), 1e-5  # ξ ~ 0.1 m growing at ω0 ≈ 3/s: errors ~1e-11 m/s
        d_xi = (xcom(t + h_s) - xcom(t - h_s)) / (2 * h_s)
        np.testing.assert_allclose(d_xi, w * (xcom(t) - p), rtol=0, atol=1e-8)


def test_the_xcom_without_a_velocity_uses_the_cop_trajectory_s_slope() -> None:
    """A CoM moving at constant velocity with no velocity in the stream: the low-passed finite
    difference is exact for a straight line, so ξ settles at x + v·√(l/g)."""
    est, v, l_m = xcom_estimator(), np.array([0.04, -0.02]), 0.95
    for n in range(240):  # 1 s at 240 Hz: the filter's pole τ/(τ + dt) ≈ 0.88 has decayed to 1e-14
        t = n / 240
        state = est.update(sample(t, (*(v * t), l_m)), t)
    expected = v * t + v * math.sqrt(l_m / G)
    np.testing.assert_allclose(state.cop_W, expected, rtol=0, atol=1e-9)


# -- the registration's least-squares fit ---------------------------------------------------------


def test_the_registration_fit_is_a_stationary_point_of_its_squared_misfit() -> None:
    """``fit_planar`` minimises Σ‖r − (R h + t)‖²: the finite-difference gradient in (x, y, ψ)
    vanishes there and a step away from it raises the misfit; ``fit_translation`` likewise in
    (x, y) at its fixed heading."""
    rng = np.random.default_rng(17)
    for _ in range(20):
        n = int(rng.integers(5, 60))
        h_M = rng.uniform(-0.3, 0.3, (n, 2)) * (1.0, rng.uniform(0.05, 1.0))
        x, y, yaw = rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-math.pi, math.pi)
        c, s = math.cos(yaw), math.sin(yaw)
        r_W = h_M @ np.array(((c, -s), (s, c))).T + (x, y) + rng.normal(0.0, 0.005, (n, 2))

        def cost(pose: np.ndarray, h_M=h_M, r_W=r_W, n=n) -> float:
            return n * residual(pose2(*pose), h_M, r_W) ** 2

        def gradient(pose: np.ndarray, step: float = 1e-6) -> np.ndarray:
            e = step * np.eye(3)
            return np.array([(cost(pose + d) - cost(pose - d)) / (2 * step) for d in e])

        fit = fit_planar(h_M, r_W)
        best = np.array([*fit.T_W_M[:2], fit.yaw_rad])
        # gradient ~ n·0.3 m per metre of offset: one of 1 mm is ~1e-2, the fit's is rounding
        away = np.linalg.norm(gradient(best + (1e-3, -1e-3, 1e-3)))
        assert np.linalg.norm(gradient(best)) < 1e-6 * away
        for d in 1e-3 * np.vstack([np.eye(3), -np.eye(3)]):
            assert cost(best + d) > cost(best)
        fixed = fit_translation(pose2(0.0, 0.0, yaw + 0.05), h_M, r_W)
        at = np.array([*fixed.T_W_M[:2], yaw + 0.05])
        assert np.linalg.norm(gradient(at)[:2]) < 1e-6 * away


# -- the IK's braking gain ------------------------------------------------------------------------

ROBOT = load_robot()


def test_the_ik_closes_a_large_error_at_the_speed_that_brakes_at_the_hand_acceleration() -> None:
    """``WholeBody.solve`` on a pose error e with no feed-forward: the handle moves along e at
    ``k·|e|`` for a small error and at ``v(e) = √(2a|e|)`` beyond ``2a/k²``, whose deceleration
    as the error closes (ė = −v) is ``v·dv/de = a``, the hand's acceleration bound. The handle
    velocity is the finite difference of ``fk`` along the returned q̇, the deceleration a
    finite difference over e."""
    wb = WholeBody(URDF_PATH, ROBOT)
    arm_q = np.array(ROBOT.ik.preferred_arm_q)
    q = np.r_[base_q_for_handle(np.array([0.3, 0.0]), arm_q), arm_q]
    T_W_handle = np.array(wb.fk(q)[0])
    a, k = ROBOT.limits.hand_acceleration, ROBOT.ik.clik_gain

    def handle_velocity(error_W: np.ndarray) -> np.ndarray:
        T_W_d = T_W_handle.copy()
        T_W_d[:3, 3] += error_W
        qd = wb.solve(Target(T_W_d, np.zeros(6)), RobotState(0.0, q, np.zeros(9)))
        h_s = 1e-6  # q̇ ≲ 2 rad/s over ≲ 1 m of lever: FD error ≲ 1e-11 m/s
        p_plus, p_minus = wb.fk(q + h_s * qd)[0][:3, 3], wb.fk(q - h_s * qd)[0][:3, 3]
        return (p_plus - p_minus) / (2 * h_s)

    rng = np.random.default_rng(18)
    knee_m = 2.0 * a / k**2
    for _ in range(12):
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        # below the hand speed bound: v = √(2a e) < hand_speed
        for e in (0.5 * knee_m, rng.uniform(2 * knee_m, 0.2)):
            v = handle_velocity(e * u)
            speed = np.linalg.norm(v)
            assert v @ u > 0.9999 * speed  # along the error
            # Horizontal errors are closed exactly (≤ 1e-9); a vertical one by the arm alone
            # gives up ≲ 0.2 % to the soft posture and regularisation costs.
            expected = k * e if e < knee_m else math.sqrt(2.0 * a * e)
            assert speed == pytest.approx(expected, rel=5e-3)
        de = 1e-4 * e
        dv_de = (np.linalg.norm(handle_velocity((e + de) * u)) - np.linalg.norm(
            handle_velocity((e - de) * u))) / (2 * de)  # fmt: skip
        assert speed * dv_de == pytest.approx(a, rel=1e-2)  # the same 0.2 %, twice


# -- the force deadband ---------------------------------------------------------------------------


def test_the_smooth_deadband_is_continuously_differentiable() -> None:
    """Output norm g(n) = 0, (n − δ)²/2δ, n − 1.5δ: its finite-difference slope is 0, (n − δ)/δ,
    1, and the one-sided slopes agree at the knees δ and 2δ (C¹)."""
    rng = np.random.default_rng(19)
    for _ in range(20):
        delta = rng.uniform(0.5, 5.0)  # N
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)

        def g(n: float, delta=delta, u=u) -> float:
            return float(np.linalg.norm(smooth_deadband(n * u, delta)))

        h_N = 1e-6 * delta  # g'' ≤ 1/δ: truncation 0 (piecewise quadratic), rounding ~1e-9
        for n in rng.uniform(0.0, 4.0 * delta, 20):
            if min(abs(n - delta), abs(n - 2 * delta)) < 2 * h_N:
                continue
            slope = 0.0 if n < delta else (n - delta) / delta if n < 2 * delta else 1.0
            assert (g(n + h_N) - g(n - h_N)) / (2 * h_N) == pytest.approx(slope, abs=1e-6)
        for knee in (delta, 2 * delta):
            left = (g(knee) - g(knee - h_N)) / h_N
            right = (g(knee + h_N) - g(knee)) / h_N
            assert right == pytest.approx(left, abs=1e-5)  # one-sided: O(h/δ) = 1e-6
