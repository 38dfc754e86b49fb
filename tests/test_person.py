"""The simulated person alone (no robot): anthropometry, population, balance, behaviour."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pybullet as pb
import pytest
from pybullet_utils.bullet_client import BulletClient

from balancebot.core.anthropometry import DELEVA, PAIRED, foot_size, sagittal_body
from balancebot.sim.behaviour import (
    Behaviour,
    BehaviourParams,
    BodyView,
    Limits,
    PersonCommand,
    must_step,
)
from balancebot.sim.body_kinematics import arm_jacobian, pendulum
from balancebot.sim.person import Person
from balancebot.sim.person_params import ArmParams, PersonParams
from balancebot.sim.population import VirtualSubject, draw_population

DT = 0.001
TICK = 0.002


class Alone:
    """Person + behaviour in their own world; ``hand_force(person)`` [N] (x, y, z) is applied
    to the hand (default: free)."""

    def __init__(self, vs: VirtualSubject, seed: int = 1, person: PersonParams | None = None):
        self.client = BulletClient(pb.DIRECT)
        self.client.setGravity(0, 0, -9.81)
        self.client.setTimeStep(DT)
        params = person or vs.person
        self.person = Person(self.client, vs.profile, params, DT, np.random.default_rng(seed))
        self.behaviour = Behaviour(
            self.person.limits, params.behaviour, np.random.default_rng(seed)
        )
        self.t = 0.0
        self.trace: list[tuple[float, float, float, str]] = []  # t, com x, true CoP x, state

    def run(
        self,
        seconds: float,
        push_N: tuple[float, float, float] | None = None,
        hand_force=None,
    ) -> None:
        """``push_N`` = (force [N], start [s], duration [s]) horizontal at the CoM."""
        p = self.person
        for _ in range(round(seconds / TICK)):
            cmd = self.behaviour.update(p.view(self.t))
            for _ in range(2):
                if push_N is not None and push_N[1] <= self.t < push_N[1] + push_N[2]:
                    com = p.com_W()
                    self.client.applyExternalForce(
                        p.id, 0, [push_N[0], 0, 0], com.tolist(), pb.WORLD_FRAME
                    )
                force = (0.0, 0.0, 0.0) if hand_force is None else hand_force(p)
                if hand_force is not None:
                    hand, _ = p.hand_W()
                    self.client.applyExternalForce(p.id, 2, force, hand, pb.WORLD_FRAME)
                p.control(cmd, force)
                self.client.stepSimulation()
                self.t += DT
                p.read()
            self.trace.append((self.t, p.com_W()[0], p.cop_x_m, self.behaviour.state))

    def events(self) -> dict[str, float]:
        return {e.name: e.t for e in self.behaviour.events}


COHORT = draw_population(0)


def _extremes() -> list[VirtualSubject]:
    by_mass = sorted(COHORT, key=lambda s: s.profile.mass)
    by_height = sorted(COHORT, key=lambda s: s.profile.height)
    return [by_mass[0], by_mass[-1], by_height[0], by_height[-1]]


# -- anthropometry and population ---------------------------------------------------------------


@pytest.mark.parametrize("sex", ["m", "f"])
def test_de_leva_scaled_body_is_plausible(sex: str) -> None:
    body = sagittal_body(70.0, 1.75, sex)  # type: ignore[arg-type]
    arm = body.upper_arm_mass_kg + body.forearm_mass_kg
    assert body.body_mass_kg + arm + body.feet_mass_kg == pytest.approx(70.0)
    assert 0.50 < body.body_com_m / 1.75 < 0.57  # CoM above the ankle ≈ 0.55 H
    inertia, mass, height = pendulum(body, ArmParams())
    assert 1.05 < inertia / (mass * height**2) < 1.25  # J ≈ 1.1 m h² (docs/person.md#body)
    length, width = foot_size(1.75, sex)  # type: ignore[arg-type]
    assert 0.22 < length < 0.27 and 0.08 < width < 0.11
    fractions = sum(s.mass_frac * (2 if n in PAIRED else 1) for n, s in DELEVA[sex].items())
    assert fractions == pytest.approx(1.0, abs=1e-3)


def test_population_matches_the_study_and_is_seeded() -> None:
    masses = [s.profile.mass for s in COHORT]
    heights = [s.profile.height for s in COHORT]
    assert [s.profile.sex for s in COHORT].count("f") == 6 and len(COHORT) == 12
    assert np.mean(masses) == pytest.approx(65.5, abs=0.1)
    assert np.std(masses, ddof=1) == pytest.approx(13.2, abs=0.1)
    assert np.mean(heights) == pytest.approx(1.707, abs=0.001)
    assert np.std(heights, ddof=1) == pytest.approx(0.094, abs=0.001)
    assert np.mean([s.age_y for s in COHORT]) == pytest.approx(29.3, abs=0.1)
    assert all(s.profile.dz is None for s in COHORT)
    for s in COHORT:
        lim = s.person.limits(s.profile)
        assert lim.heel_x_m < lim.voluntary_bwd_x_m < lim.quiet_x_m
        assert lim.quiet_x_m < lim.voluntary_fwd_x_m < lim.toe_x_m
        assert s.person.loss_intrinsic_frac_mgh + s.person.loss_reflex_frac_mgh < 1.0
    for values in (  # what differs between people is drawn per subject
        [s.person.behaviour.decision_time_s for s in COHORT],
        [s.person.behaviour.fall_depth for s in COHORT],
        [s.person.loss_intrinsic_frac_mgh for s in COHORT],
        [s.person.arm.elbow_stiffness_Nm_rad for s in COHORT],
    ):
        assert np.std(values) > 0.05 * np.mean(values) > 0.0
    assert draw_population(0) == COHORT
    assert draw_population(1) != COHORT


# -- physics of the person -------------------------------------------------------------------------


def test_analytic_kinematics_match_pybullet() -> None:
    sim = Alone(COHORT[3])
    c, p = sim.client, sim.person
    for j, (q, qd) in enumerate([(0.1, 0.2), (0.3, -0.5), (1.2, 0.7)]):
        c.resetJointState(p.id, j, q, qd)
    p.read()
    ls = c.getLinkState(p.id, 2, computeLinkVelocity=1, computeForwardKinematics=1)
    R = np.array(c.getMatrixFromQuaternion(ls[5])).reshape(3, 3)
    hand_pb = np.array(ls[4]) + R @ np.array([0.0, 0.0, -p.body.forearm_length_m])
    v_pb = np.array(ls[6]) + np.cross(np.array(ls[7]), hand_pb - np.array(ls[0]))
    hand, vel = p.hand_W()
    np.testing.assert_allclose(hand, hand_pb, atol=1e-6)
    np.testing.assert_allclose(vel, v_pb, atol=1e-6)
    masses = [c.getDynamicsInfo(p.id, link)[0] for link in range(3)]
    states = [c.getLinkState(p.id, k, computeLinkVelocity=1) for k in range(3)]
    com_above = sum(m * np.array(s[0]) for m, s in zip(masses, states, strict=True)) / sum(masses)
    x, _, vx, _ = p.com_xz()
    b = p.body
    x_above = (x * b.mass_kg - b.feet_mass_kg * p.kinematics.feet_com_x_m) / b.mass_above_ankle_kg
    assert x_above == pytest.approx(com_above[0], abs=1e-6)
    vel_above = sum(m * np.array(s[6]) for m, s in zip(masses, states, strict=True)) / sum(masses)
    assert vx * b.mass_kg / b.mass_above_ankle_kg == pytest.approx(vel_above[0], abs=1e-6)
    assert c.getDynamicsInfo(p.id, 0)[2][1] == pytest.approx(p.body.body_inertia_kgm2)


@pytest.mark.parametrize("vs", _extremes(), ids=lambda s: f"{s.profile.mass}kg-{s.profile.height}m")
def test_quiet_stance_is_stable_across_the_population(vs: VirtualSubject) -> None:
    sim = Alone(vs)
    sim.run(12.0)
    xs = np.array([r[1] for r in sim.trace])
    cops = np.array([r[2] for r in sim.trace])
    lim = sim.person.limits
    assert sim.behaviour.events == []
    assert np.max(np.abs(xs - lim.quiet_x_m)) < 0.01  # sway of a few mm
    assert 0.0005 < np.std(xs) < 0.005  # the person does sway
    assert np.all((cops > lim.heel_x_m) & (cops < lim.toe_x_m))


def test_a_50N_push_is_recovered() -> None:
    vs = COHORT[8]
    sim = Alone(vs, person=replace(vs.person, sway_torque_frac_mgh=0.0))
    sim.run(8.0, push_N=(50.0, 1.0, 0.1))
    xs = np.array([r[1] for r in sim.trace])
    quiet = sim.person.limits.quiet_x_m
    assert np.max(xs) - quiet > 0.003  # the push moved the body
    assert np.max(xs) - quiet < 0.03
    assert abs(xs[-1] - quiet) < 0.002  # back upright
    assert sim.behaviour.events == []


def test_true_cop_is_bounded_by_the_foot() -> None:
    sim = Alone(COHORT[0])
    p, lim = sim.person, sim.person.limits
    for target in (0.5, -0.5):  # a reference far beyond the toe, then the heel
        cmd = PersonCommand(target)
        cops = []
        for _ in range(300):
            p.control(cmd, (0.0, 0.0, 0.0))
            sim.client.stepSimulation()
            p.read()
            cops.append(p.cop_x_m)
        assert min(cops) >= lim.heel_x_m - 1e-9 and max(cops) <= lim.toe_x_m + 1e-9
        assert p.cop_bound_active
        assert max(cops) == pytest.approx(lim.toe_x_m) or min(cops) == pytest.approx(lim.heel_x_m)


# -- behaviour -------------------------------------------------------------------------------


@pytest.mark.parametrize("direction", [1, -1])
def test_the_lean_passes_the_own_limit_and_without_help_the_person_steps(direction: int) -> None:
    sim = Alone(COHORT[2])
    sim.behaviour.start_trial(direction, 0.0)
    sim.run(8.0)
    ev = sim.events()
    assert "exit" in ev and "step" in ev and 0.0 < ev["step"] - ev["exit"] < 3.0
    assert "arrest" not in ev  # the fall is never arrested
    assert sim.behaviour.outcome == "stepped"
    lim = sim.person.limits
    limit = lim.voluntary_fwd_x_m if direction > 0 else lim.voluntary_bwd_x_m
    at_exit = next(r for r in sim.trace if r[0] >= ev["exit"])
    assert direction * (at_exit[1] - limit) >= 0.0  # past their own voluntary limit
    before_step = [r for r in sim.trace if r[0] < ev["step"]]
    assert all(lim.heel_x_m - 1e-9 <= r[2] <= lim.toe_x_m + 1e-9 for r in before_step)
    during_lean = [r for r in sim.trace if r[3] == "lean"]
    assert direction * (during_lean[-1][1] - during_lean[0][1]) > 0.03


def test_calibration_oscillates_to_the_voluntary_limits_without_stepping() -> None:
    vs = COHORT[7]
    sim = Alone(vs)
    sim.behaviour.start_calibration(0.0)
    p = vs.person.behaviour
    sim.run(p.calibration_cycles * p.calibration_period_s + 1.0)
    xs = np.array([r[1] for r in sim.trace])
    lim = sim.person.limits
    assert sim.behaviour.events == [] and sim.behaviour.state == "idle"
    assert xs.max() == pytest.approx(lim.voluntary_fwd_x_m, abs=0.01)
    assert xs.min() == pytest.approx(lim.voluntary_bwd_x_m, abs=0.01)


# -- the loss of balance and the arm: physics --------------------------------------------------


def _loss_torque(p: Person, onset_x: float, w: float) -> float:
    """The ankle torque of a loss that began at ``onset_x``, at the onset posture, at rest: no
    error now, and none delayed (a person who has not moved yet)."""
    lean, _ = p.lean_reference(onset_x, 0.0)
    for j, q in enumerate((lean, p.params.arm.shoulder_rad, p.params.arm.elbow_rad)):
        p.client.resetJointState(p.id, j, q, 0.0)
    p.read()
    return p.ankle_torque(PersonCommand(onset_x, onset_x_m=onset_x, fall_depth=w))


def test_the_withdrawn_drive_is_the_same_forward_and_backward() -> None:
    """Deficit = w × the drive that holds the lean beyond quiet stance = w·m_a·g·Δx (closed
    form, Δx = the lean of the above-ankle CoM from quiet stance), whatever the direction —
    not a fraction of the distance from the ankle."""
    sim = Alone(COHORT[4])
    p, arm = sim.person, sim.person.params.arm
    q, w, d = p.limits.quiet_x_m, 0.3, 0.06
    for sign in (1, -1):
        onset = q + sign * d
        lean, _ = p.lean_reference(onset, 0.0)
        hold = p.kinematics.holding_torque_Nm(lean, arm.shoulder_rad, arm.elbow_rad)
        deficit = sign * (_loss_torque(p, onset, w) - hold)  # > 0: less restoring torque
        closed = w * p.weight_N * d * p.body.mass_kg / p.body.mass_above_ankle_kg  # x_a: m/m_a·d
        assert deficit == pytest.approx(closed, rel=0.03)


def test_the_held_person_rests_where_the_moments_about_the_ankle_balance() -> None:
    """A loss of balance held by a horizontal spring at the hand (an FSA-like catch): at rest,
    gravity (from PyBullet's link CoMs), the hand force and the ankle torque sum to zero about
    the ankle, and the ankle torque is the loss law's closed form at the rest lean."""
    vs = COHORT[5]
    arm = replace(vs.person.arm, shoulder_stiffness_Nm_rad=300.0, elbow_stiffness_Nm_rad=200.0)
    person = replace(vs.person, sway_torque_frac_mgh=0.0, arm=arm)  # an arm that holds
    sim = Alone(vs, person=person)
    p, c = sim.person, sim.client
    onset = p.limits.voluntary_fwd_x_m
    lean0, _ = p.lean_reference(onset, 0.0)
    for j, q in enumerate((lean0, p.params.arm.shoulder_rad, p.params.arm.elbow_rad)):
        c.resetJointState(p.id, j, q, 0.0)
    p.read()
    anchor = p.hand_W()[0][0]
    k = 2000.0

    def spring(pp: Person) -> tuple[float, float, float]:
        (x, _, _), (vx, _, _) = pp.hand_W()
        return (-k * (x - anchor) - 100.0 * vx, 0.0, 0.0)

    cmd = PersonCommand(onset, onset_x_m=onset, fall_depth=0.3)
    for _ in range(8000):
        force = spring(p)
        c.applyExternalForce(p.id, 2, force, p.hand_W()[0], pb.WORLD_FRAME)
        p.control(cmd, force)
        c.stepSimulation()
        p.read()
    assert max(abs(v) for v in p.qd) < 1e-3  # at rest
    states = [c.getLinkState(p.id, link, computeForwardKinematics=1) for link in range(3)]
    masses = [c.getDynamicsInfo(p.id, link)[0] for link in range(3)]
    gravity = 9.81 * sum(m * s[0][0] for m, s in zip(masses, states, strict=True))
    hand, _ = p.hand_W()
    force = spring(p)
    hand_moment = (hand[2] - p.body.ankle_height_m) * force[0]
    assert gravity + hand_moment + p.ankle_torque_Nm == pytest.approx(0.0, abs=0.01 * p.mgh_Nm)
    e = p.q[0] - lean0
    sh, el = p.q[1], p.q[2]
    quiet, _ = p.lean_reference(p.limits.quiet_x_m, 0.0)
    hold = p.kinematics.holding_torque_Nm
    closed = 0.7 * hold(lean0, sh, el) + 0.3 * hold(quiet, sh, el)
    closed -= (person.loss_intrinsic_frac_mgh + person.loss_reflex_frac_mgh) * p.mgh_Nm * e
    assert p.ankle_torque_Nm == pytest.approx(closed, rel=1e-3)
    assert p.com_xz()[0] > onset + 0.005  # the deficit carried the person past the onset


def test_the_support_bounds_are_the_moment_balance_with_the_hand() -> None:
    """``support_x_m``: with the true CoP at the toe (heel) and the hand's force, the static
    CoM projection. Checked against the moments of a body placed there, from PyBullet."""
    vs = COHORT[1]
    sim = Alone(vs)
    p, c = sim.person, sim.client
    force = (-40.0, 0.0, 15.0)  # the handle pushes the hand back and up
    for edge in (p.limits.toe_x_m, p.limits.heel_x_m):
        for _ in range(20):  # the hand moves with the lean: iterate to the fixed point
            x = p.support_x_m(edge, force)
            lean, _ = p.lean_reference(x, 0.0)
            c.resetJointState(p.id, 0, lean, 0.0)
            p.read()
        assert p.com_xz()[0] == pytest.approx(x, abs=1e-6)
        states = [c.getLinkState(p.id, link, computeForwardKinematics=1) for link in range(3)]
        masses = [c.getDynamicsInfo(p.id, link)[0] for link in range(3)]
        gravity = 9.81 * sum(m * s[0][0] for m, s in zip(masses, states, strict=True))
        hand, _ = p.hand_W()
        hand_moment = (hand[2] - p.body.ankle_height_m) * force[0] - hand[0] * force[2]
        foot = -edge * (p.weight_N - force[2])  # ankle torque of a CoP at the edge
        assert gravity + hand_moment + foot == pytest.approx(0.0, abs=1e-6 * p.mgh_Nm)
    # without the hand the feet hold less forward
    assert p.support_x_m(p.limits.toe_x_m, (0.0, 0.0, 0.0)) < p.limits.toe_x_m


def test_the_step_rule_is_the_xcom_against_the_support() -> None:
    """Hof (2005): step exactly when ξ = x + v/ω0 leaves [support_bwd, support_fwd]."""
    omega0 = 3.2
    for x, v, lo, hi, step in [
        (0.10, 0.0, -0.05, 0.18, False),
        (0.17, 0.031, -0.05, 0.18, False),  # ξ ≈ 0.1797: just inside
        (0.17, 0.04, -0.05, 0.18, True),  # ξ = 0.1825
        (0.17, 0.04, -0.05, 0.25, False),  # the hand holds what the foot alone cannot
        (-0.04, -0.04, -0.05, 0.18, True),  # backward: ξ = −0.0525
    ]:
        assert must_step(BodyView(0.0, x, v, x, lo, hi), omega0) is step
    lim = Limits(-0.06, 0.2, -0.03, 0.12, 0.04, com_height_m=9.81 / omega0**2)
    b = Behaviour(lim, BehaviourParams())
    b.update(BodyView(0.002, 0.17, 0.04, 0.15, -0.05, 0.18))
    assert b.outcome == "stepped" and [e.name for e in b.events] == ["step"]


def test_a_hand_force_deflects_the_arm_by_its_joint_compliance() -> None:
    """A steady hand force F: Δq = K_q⁻¹ Jᵀ F at the joints, and the hand stiffness
    J⁻ᵀ K_q J⁻¹ maps the hand's displacement relative to the shoulder back to F."""
    vs = COHORT[6]
    person = replace(vs.person, sway_torque_frac_mgh=0.0)
    force = np.array([-8.0, 0.0, 3.0])
    runs = []
    for f in (np.zeros(3), force):
        sim = Alone(vs, person=person)
        sim.run(4.0, hand_force=lambda p, f=f: tuple(f))
        runs.append(sim.person)
    free, held = runs
    a = person.arm
    lean, sh, el = held.q
    j = np.array(arm_jacobian(held.body, lean, sh, el)).reshape(2, 2)
    tau = j.T @ force[[0, 2]]
    dq = np.array([held.q[1] - free.q[1], held.q[2] - free.q[2]])
    expected = tau / np.array([a.shoulder_stiffness_Nm_rad, a.elbow_stiffness_Nm_rad])
    np.testing.assert_allclose(dq, expected, rtol=0.08, atol=2e-4)
    assert abs(np.degrees(dq[1])) > 0.5  # a relaxed elbow moves
    k_hand = held.hand_stiffness_W()
    np.testing.assert_allclose(k_hand @ (j @ dq), force[[0, 2]], rtol=0.1, atol=0.3)


# -- decisions --------------------------------------------------------------------------------

LIM = Limits(-0.06, 0.2, -0.03, 0.12, 0.04, com_height_m=1.0)
QUICK = BehaviourParams(quiet_s=0.0, onset_sd_frac=0.0, decision_trial_cv=0.0, decision_time_s=1.0)


def _feed(b: Behaviour, xs: list[tuple[float, float, float]]) -> list[PersonCommand]:
    return [b.update(BodyView(t, x, v, x)) for t, x, v in xs]


def _to_arrest(direction: int = 1) -> tuple[Behaviour, float]:
    b = Behaviour(LIM, QUICK)
    b.start_trial(direction, 0.0)
    onset = b.trial.onset_x_m
    _feed(b, [(0.002, 0.04, 0.0), (0.004, onset - direction * 0.001, direction * 0.03)])
    assert b.state == "lean"
    (cmd,) = _feed(b, [(0.006, onset + direction * 0.001, direction * 0.03)])
    assert b.state == "fall" and cmd.onset_x_m == onset and cmd.fall_depth == QUICK.fall_depth
    _feed(b, [(0.3, onset + direction * 0.02, direction * 0.02)])  # still falling
    assert b.state == "fall"
    _feed(b, [(0.5, onset + direction * 0.03, 0.0)])  # stopped: arrested
    assert b.state == "held" and [e.name for e in b.events] == ["exit", "arrest"]
    return b, onset + direction * 0.03


def test_the_onset_is_past_the_own_limit_never_the_dz() -> None:
    b = Behaviour(LIM, QUICK)
    b.start_trial(+1, 0.0)
    assert b.trial.onset_x_m == pytest.approx(0.12 + 0.05 * (0.12 - 0.04))
    b.start_trial(-1, 0.0)
    assert b.trial.onset_x_m == pytest.approx(-0.03 - 0.05 * (0.04 + 0.03))
    varied = Behaviour(LIM, BehaviourParams(), np.random.default_rng(3))
    onsets = []
    for _ in range(50):
        varied.start_trial(+1, 0.0)
        onsets.append(varied.trial.onset_x_m)
    assert min(onsets) >= 0.12 and np.std(onsets) > 0.002  # trial-to-trial variability


def test_held_but_not_returned_the_person_pushes_after_their_decision_time() -> None:
    b, x = _to_arrest(+1)
    t = 0.5
    while t < 0.5 + 0.99:
        t += 0.01
        (cmd,) = _feed(b, [(t, x + 0.001 * math.sin(20 * t), 0.0)])  # sway below 3 mm
    assert b.state == "held" and cmd.elbow_offset_rad == 0.0
    for _ in range(10):
        t += 0.01
        (cmd,) = _feed(b, [(t, x, 0.0)])
    assert b.state == "push"
    for _ in range(50):
        t += 0.01
        (cmd,) = _feed(b, [(t, x, 0.0)])
    assert cmd.elbow_offset_rad < -0.2  # forward fall: the arm extends
    assert math.isfinite(cmd.onset_x_m)  # still without their own drive
    (cmd,) = _feed(b, [(t + 0.01, 0.119, -0.02)])  # back within their own limit
    assert [e.name for e in b.events] == ["exit", "arrest", "push", "resume"]
    assert b.outcome == "recovered" and not math.isfinite(cmd.onset_x_m)


def test_carried_back_the_person_goes_with_it_and_never_pushes() -> None:
    b, x = _to_arrest(-1)
    t = 0.5
    while x < -0.03:  # the robot carries them back at 1 cm/s
        t += 0.01
        x += 0.0001
        _feed(b, [(t, x, 0.01)])
    _feed(b, [(t + 0.01, -0.0295, 0.01)])
    assert t - 0.5 > QUICK.decision_time_s  # longer than their decision time, yet no push
    assert [e.name for e in b.events] == ["exit", "arrest", "resume"]
    assert b.outcome == "recovered"


def test_decision_times_vary_between_trials_around_the_persons_own() -> None:
    b = Behaviour(LIM, BehaviourParams(decision_time_s=2.0), np.random.default_rng(1))
    draws = []
    for _ in range(400):
        b.start_trial(1, 0.0)
        draws.append(b.trial.decision_s)
    assert np.mean(draws) == pytest.approx(2.0, rel=0.05)
    assert np.std(draws) / np.mean(draws) == pytest.approx(0.25, rel=0.15)


@pytest.mark.parametrize("lean", [0.0, 0.05, -0.05])
def test_a_push_moves_the_hand_across_the_ankle_to_hand_line(lean: float) -> None:
    """A push of e (equivalent elbow rotation) moves the posture's hand by |e|·l2 at right angles
    to the ankle → hand line, forward-down; a pull mirrors it."""
    sim = Alone(COHORT[2])
    c, p, arm = sim.client, sim.person, sim.person.params.arm

    def hand_and_ankle(d_shoulder: float, d_elbow: float) -> tuple[np.ndarray, np.ndarray]:
        for j, q in enumerate((lean, arm.shoulder_rad + d_shoulder, arm.elbow_rad + d_elbow)):
            c.resetJointState(p.id, j, q, 0.0)
        p.read()
        ankle = c.getLinkState(p.id, 0, computeForwardKinematics=1)[4]
        return np.array(p.hand_W()[0])[[0, 2]], np.array(ankle)[[0, 2]]

    hand, ankle = hand_and_ankle(0.0, 0.0)
    for e in (-0.01, 0.01):
        moved, _ = hand_and_ankle(*p.kinematics.push_offsets(lean, e))
        step = moved - hand
        assert np.linalg.norm(step) == pytest.approx(abs(e) * p.body.forearm_length_m, rel=0.02)
        assert abs(step @ (hand - ankle)) < 0.02 * np.linalg.norm(step) * np.linalg.norm(
            hand - ankle
        )
        assert np.sign(step[0]) == -np.sign(e) and np.sign(step[1]) == np.sign(e)
