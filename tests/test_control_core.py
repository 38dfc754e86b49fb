"""The control core in closed loop with an ideal kinematic robot: no wind-up, height bounds,
push-and-release without ringing, rest after a release, a bumpless hold.

Each scenario comes from the control-core review; on the code before the fix a 60 N pull for
2 s left x_d 0.7 m above a stalled handle and the robot moving for seconds after the release, a
90 N push and release overshot by 7.8 cm and rang, and a 0.1 s mocap dropout dropped FSA's
support at once.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable

import numpy as np
import pytest

from balancebot.balance.registration import IDENTITY
from balancebot.control.wrench import unloaded_reading_S
from balancebot.core.interfaces import WrenchReading
from balancebot.core.outcomes import Fault, Mode, Note
from balancebot.core.profiles import DEFAULT_SUBJECT, load_robot, load_subject
from balancebot.experiment.bench import synthetic_sample
from balancebot.robot.model import URDF_PATH, base_q_for_handle
from balancebot.runtime.kinematic_robot import KinematicRobot
from balancebot.runtime.loop import ControlTick, TickResult

ROBOT = load_robot()
SUBJECT = load_subject(DEFAULT_SUBJECT)
DT = ROBOT.control.dt
SAFETY = ROBOT.safety

Push = Callable[[float], tuple[float, float, float]]  # t [s] → human force on the handle, N, W


class Loop:
    """ControlTick + kinematic robot; the mocap shows quiet stance (or nothing when stale)."""

    def __init__(self, strategy: str = "transparent"):
        self.tick = ControlTick(ROBOT, SUBJECT, strategy, URDF_PATH, T_W_M=IDENTITY)
        wb = self.tick.wholebody
        arm_q = np.array(ROBOT.ik.preferred_arm_q)
        q0 = np.r_[base_q_for_handle(np.array([0.3, -0.18]), arm_q), arm_q]
        self.robot = KinematicRobot(q0, DT, wb.q_min, wb.q_max)
        self.t, self.k = 0.0, 0
        rest = [self.reading(lambda t: (0.0, 0.0, 0.0)) for _ in range(ROBOT.wrench.bias_samples)]
        self.tick.start(self.robot.read(), rest, 0.0)

    def reading(self, push: Push) -> WrenchReading:
        _, T_W_S = self.tick.wholebody.fk(self.robot.q)
        R_W_S = T_W_S[:3, :3]
        force_S = R_W_S.T @ np.array(push(self.t))
        wrench_S = unloaded_reading_S(R_W_S, ROBOT.wrench) + np.r_[force_S, 0.0, 0.0, 0.0]
        self.k += 1
        return WrenchReading(t=self.t, counter=self.k, wrench_S=wrench_S)

    def run(
        self,
        seconds: float,
        push: Push,
        com: Callable[[float], float] = lambda t: 0.03,
        mocap: Callable[[float], bool] = lambda t: True,
    ) -> list[TickResult]:
        results = []
        for _ in range(round(seconds / DT)):
            self.t += DT
            sample = None
            if mocap(self.t) and self.k % 2 == 0:
                base = synthetic_sample(0.0, self.k)
                com_W = np.array((com(self.t), 0.0, 0.95))
                sample = type(base)(**{**base.__dict__, "t": self.t, "com_W": com_W,
                                       "com_vel_W": None})  # fmt: skip
            result = self.tick.step(sample, self.reading(push), self.robot.read(), self.t)
            self.robot.command(result.qdot)
            results.append(result)
        return results


def handle(results: list[TickResult]) -> np.ndarray:
    return np.array([r.T_W_handle[:3, 3] for r in results])


def x_d(results: list[TickResult]) -> np.ndarray:
    return np.array([r.target.T_W_d[:3, 3] for r in results])


def commands(results: list[TickResult]) -> np.ndarray:
    return np.array([r.qdot for r in results])


def rest_time_s(results: list[TickResult]) -> float:
    """Seconds until the handle and the base's position stay below safety.rest_speed [m/s]:
    what the person holds or stands next to is still (the arm and the base's heading may go
    on settling the posture in the null space, slowly, about the still handle)."""
    speeds = np.linalg.norm(np.diff(handle(results), axis=0), axis=1) / DT
    base = np.linalg.norm(commands(results)[1:, :2], axis=1)
    moving = np.flatnonzero(np.maximum(speeds, base) >= SAFETY.rest_speed)
    return 0.0 if len(moving) == 0 else (moving[-1] + 1) * DT


def test_a_pull_up_then_release_does_not_wind_up_and_the_robot_comes_to_rest() -> None:
    loop = Loop()
    pull = loop.run(2.0, lambda t: (0.0, 0.0, 60.0))
    gap = np.linalg.norm(x_d(pull) - handle(pull), axis=1)
    z_max = loop.tick.admittance.bounds.z_max_m
    above = np.maximum(0.0, handle(pull)[:, 2] - z_max)  # the height bound wins
    assert np.all(gap <= SAFETY.tracking_bound_m + above + 1e-9)  # never more than the bound
    assert np.max(x_d(pull)[:, 2]) <= z_max + 1e-9
    assert z_max == pytest.approx(handle(pull)[0, 2] + SAFETY.handle_rise_max, abs=0.01)
    assert any(r.mode is Mode.HOLD and r.note == Note(Fault.TRACKING) for r in pull)  # → hold
    after = loop.run(3.0, lambda t: (0.0, 0.0, 0.0))
    assert rest_time_s(after) <= SAFETY.stop_time_s
    posture = commands(after)[round(SAFETY.stop_time_s / DT) :]
    assert np.max(np.abs(posture)) < 0.1  # rad/s: only a slow null-space settling goes on
    assert np.ptp(handle(after), axis=0).max() < 0.05


@pytest.mark.parametrize("force_N", [200.0, 90.0])
def test_push_and_release_comes_to_rest_without_ringing(force_N: float) -> None:
    loop = Loop()
    push = loop.run(1.0, lambda t: (force_N, 0.0, 0.0))
    gap = np.linalg.norm(x_d(push) - handle(push), axis=1)
    assert np.max(gap) <= SAFETY.tracking_bound_m + 1e-9
    after = loop.run(3.0, lambda t: (0.0, 0.0, 0.0))
    x = handle(after)[:, 0]
    travel = x - x[0]
    final = travel[-1]
    assert abs(final) < 0.25  # it does not travel on its own after the release
    assert np.max(travel) - final < 0.02  # overshoot past where it comes to rest
    assert np.ptp(x[round(0.8 / DT) :]) < 0.005  # no ringing once stopped
    # braking from the base speed at the base acceleration (0.5 s), then the arm's posture
    assert rest_time_s(after) <= 1.5


def test_a_downward_push_stops_at_the_lowest_handle_height() -> None:
    loop = Loop()
    results = loop.run(3.0, lambda t: (0.0, 0.0, -60.0))
    z_min = loop.tick.admittance.bounds.z_min_m
    assert z_min == pytest.approx(handle(results)[0, 2] - SAFETY.handle_drop_max, abs=0.01)
    assert np.min(x_d(results)[:, 2]) >= z_min - 1e-9
    assert np.min(handle(results)[:, 2]) >= z_min - 0.01


def test_a_short_mocap_dropout_keeps_fsa_support_and_ramps_it_back() -> None:
    """FSA holds a person leaning 10 cm: a 0.1 s dropout keeps the support, no force step."""
    loop = Loop("fsa")
    loop.run(0.5, lambda t: (0.0, 0.0, 0.0))
    lean = loop.run(1.5, lambda t: (100.0, 0.0, 0.0), com=lambda t: 0.2)  # outside the DZ
    t0 = loop.t
    dropout = loop.run(
        1.5, lambda t: (100.0, 0.0, 0.0), com=lambda t: 0.2,
        mocap=lambda t: not t0 + 0.3 < t < t0 + 0.4,
    )  # fmt: skip
    results = lean + dropout
    held = [r for r in dropout if r.mode is Mode.HOLD]
    assert held, "a stale mocap must hold"
    support = np.array([_spring_force_x(r) for r in results])
    assert np.min(support[len(lean) - 1 :]) > 0.8 * support[len(lean) - 1]  # support kept
    assert np.max(np.abs(np.diff(support[len(lean) :]))) < 5.0  # N per tick: no step


def _spring_force_x(r: TickResult) -> float:
    """Support along −x: the setpoints' spring force on the admittance (fades included) [N]."""
    return -float(r.spring_force_W[0])


class DelayedOdometry(KinematicRobot):
    """A kinematic robot whose base pose reaches the loop ``delay_s`` late (rosbridge)."""

    def __init__(self, inner: KinematicRobot, delay_s: float):
        self.__dict__.update(inner.__dict__)
        self._history = deque([inner.q[:3].copy()], maxlen=round(delay_s / DT) + 1)

    def command(self, qdot: np.ndarray) -> None:
        super().command(qdot)
        self._history.append(self.q[:3].copy())

    def read(self):
        state = super().read()
        q = state.q.copy()
        q[:3] = self._history[0]  # the oldest kept: delay_s ago
        return type(state)(state.t, q, state.qd)


@pytest.mark.parametrize("tau_s, stable", [(0.5, True), (DT, False)])
def test_a_60_ms_odometry_delay_is_outside_the_loop(tau_s: float, stable: bool) -> None:
    """The IK's feedback closes over the commanded base motion, corrected toward odometry
    over ik.base_odometry_tau_s: a 60 ms odometry delay (twice the 31 ms margin of feedback
    through odometry at k = 50 1/s) leaves a push and release still; with the estimate
    following the odometry at once (τ = dt) the same delay rings."""
    robot = ROBOT.model_copy(
        update={"ik": ROBOT.ik.model_copy(update={"base_odometry_tau_s": tau_s})}
    )
    loop = Loop()
    loop.tick = ControlTick(robot, SUBJECT, "transparent", URDF_PATH, T_W_M=IDENTITY)
    loop.robot = delayed = DelayedOdometry(loop.robot, 0.06)
    rest = [loop.reading(lambda t: (0.0, 0.0, 0.0)) for _ in range(ROBOT.wrench.bias_samples)]
    loop.tick.start(delayed.read(), rest, loop.t)
    loop.run(0.5, lambda t: (30.0, 0.0, 0.0))
    after = loop.run(2.5, lambda t: (0.0, 0.0, 0.0))
    base_x = np.array([r.qdot[0] for r in after])[round(1.5 / DT) :]  # the last second
    assert (np.ptp(base_x) < 0.01) == stable
