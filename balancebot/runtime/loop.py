"""The one synchronous control loop (docs/architecture.md#one-tick), shared by hardware, dry runs
and simulation.

Each tick: read the newest mocap sample, F/T reading and joint state → balance estimate →
strategy setpoint → admittance → whole-body IK → safety filter → command → log → wait.
Only the objects behind the four roles (mocap, wrench source, robot, clock) differ between
``run``, ``run --dry-run`` and ``sim``. Stop behaviours follow docs/architecture.md#stop-behaviours:

- mocap stale → ``hold`` around the strategy's current reference (the support the person
  leans on is kept), no new decisions;
- force above the cap, the strategy pushing with no hand force, registration residual above its
  bound, x_d held at a wind-up bound → ``hold`` around the measured handle;
- F/T stale, stuck or out of range, IK failure, Ctrl-C → ``stop``: controlled deceleration to
  rest, then the loop ends; a driver error ends the loop at once and the drivers stop the arm
  and the base by their own means (:mod:`balancebot.runtime.runner`); the log is always
  closed complete.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from balancebot.balance.estimator import BalanceEstimator
from balancebot.balance.registration import Registration, RegistrationFit, to_robot_world
from balancebot.control.admittance import Admittance, Bounds, Measured
from balancebot.control.base_observer import BaseObserver
from balancebot.control.dz_edges import inward_normal
from balancebot.control.grip import GripMonitor
from balancebot.control.safety import SafetyFilter
from balancebot.control.setpoints import StiffnessRamp, hold_setpoint
from balancebot.control.strategies import make_strategy
from balancebot.control.wholebody import WholeBody
from balancebot.control.wrench import WrenchProcessor
from balancebot.core.errors import DriverError, IKError
from balancebot.core.feet import Pose2
from balancebot.core.interfaces import (
    BalanceState,
    HumanSample,
    RobotState,
    Setpoint,
    Target,
    WrenchReading,
)
from balancebot.core.outcomes import HOLD_EVENTS, Fault, Mode, Note
from balancebot.core.physics import GRAVITY_M_S2 as GRAVITY
from balancebot.core.profiles import RobotProfile, SubjectProfile
from balancebot.robot.model import ARM_MOUNT_B, BASE, N_JOINTS, T_S_HANDLE


@dataclass(frozen=True)
class TickResult:
    """What one control tick decided, for the robot and the log."""

    qdot: np.ndarray  # (9,) command after the safety filter
    balance: BalanceState
    setpoint: Setpoint
    target: Target
    wrench_W: np.ndarray  # (6,) human wrench on the handle in W
    T_W_handle: np.ndarray  # measured handle pose
    mode: Mode
    note: Note | None  # the fault or hold event of this tick, None if none
    spring_force_W: np.ndarray  # (3,) N: the setpoints' springs and fields on x_d (no damping)
    assist_N: float = math.nan  # the setpoint's force on the handle along the DZ's inward
    # normal of the edge the CoP is outside of (> 0 inward), NaN inside the DZ
    registration: RegistrationFit | None = None  # T_W_M and its residual
    sample_W: HumanSample | None = None  # this tick's mocap sample in W, None when none came


class ControlTick:
    """Registration + estimator + strategy + admittance + IK + safety: one tick's computation.

    Phases: ``register`` (start-up: the handle moves fore-aft by registration.amplitude_m along
    the base's forward axis for registration.duration_s while the person holds it, and the
    mocap world M is fitted to the robot world W; the run is refused when the residual exceeds
    registration.residual_max_m), then ``run``. Every mocap sample crosses into W through the
    one current fit (:func:`to_robot_world`). With ``T_W_M`` given the transform is known and the
    start-up phase is skipped (tests, benchmarks).

    Holds (mode ``hold``), each entered and left through a crossfade of
    strategy.stiffness_ramp_s (bumpless): mocap stale — around the strategy's current reference
    (the support the person leans on is kept); force above the cap, the strategy pushing with no
    hand force (:mod:`balancebot.control.grip`), registration residual above its bound (also:
    the hand has left the handle) or x_d held at a wind-up bound for safety.tracking_hold_s —
    around the measured handle (the robot adds nothing and stays).
    """

    def __init__(
        self,
        robot: RobotProfile,
        subject: SubjectProfile,
        strategy: str,
        urdf_path: Path | str,
        T_W_M: Pose2 | None = None,
    ):
        self.robot = robot
        self.dt = robot.control.dt
        self.estimator = BalanceEstimator(subject, robot.balance, robot.safety.mocap_stale_s)
        self.strategy = make_strategy(strategy, robot)
        self.admittance = Admittance(self.dt)
        self.wholebody = WholeBody(urdf_path, robot)
        self.base_observer = BaseObserver(self.dt, robot.ik.base_odometry_tau_s)
        self.safety = SafetyFilter(robot)
        self.wrench = WrenchProcessor(robot.wrench, self.dt, T_S_HANDLE[:3, 3])
        self.force_cap_N = robot.safety.force_cap_body_weight * subject.mass * GRAVITY
        reg = robot.registration
        self.registration = Registration(reg.window_s, reg.min_spread_m, reg.refit_period_s)
        self._known_T_W_M = T_W_M
        self._ft_stale_s = robot.safety.ft_stale_s
        self._wrench_W = np.zeros(6)
        self._last_reading_t = -math.inf
        self._stuck_key, self._stuck_since = b"", 0.0
        self._fade = StiffnessRamp(robot.strategy.stiffness_ramp_s)  # level = the hold's weight
        self._hold: Setpoint | None = None
        self._clamped_since: float | None = None
        self._grip = GripMonitor(robot.safety)
        self._last_clamped = False  # the last admittance step held x_d at a bound
        self._T_W_handle = np.eye(4)  # measured this tick
        self._edge_W: tuple[np.ndarray, np.ndarray] | None = None  # of the cached normal
        self._normal_in_W = [1.0, 0.0]
        self._phase = Mode.RUN  # REGISTER at start-up, STOP once the registration refused
        self._last_raw: HumanSample | None = None  # newest sample of the start-up motion
        self._register_until = 0.0
        self._excitation: tuple[np.ndarray, np.ndarray] = (np.eye(4), np.zeros(3))

    def start(self, state: RobotState, rest_readings: list[WrenchReading], t: float) -> None:
        """Bias the F/T sensor from readings at rest, reset every stage at the measured pose and
        begin with the registration motion (unless the transform is known)."""
        self.base_observer.reset(state.q)
        T_W_handle, T_W_S = self.wholebody.fk(state.q)
        if rest_readings:
            self.wrench.set_bias([r.wrench_S for r in rest_readings], T_W_S[:3, :3])
            self._last_reading_t = t
        self.admittance.reset(T_W_handle)
        self.admittance.bounds = self._bounds(float(T_W_handle[2, 3]))
        self.strategy.reset(T_W_handle, t)
        self.safety.reset()
        self._hold = None
        self._fade.reset()
        yaw = float(state.q[2])
        self._excitation = (np.array(T_W_handle), np.array((math.cos(yaw), math.sin(yaw), 0.0)))
        if self._known_T_W_M is None:
            self._phase = Mode.REGISTER
            self._register_until = t + self.robot.registration.duration_s
        else:
            self._phase = Mode.RUN

    def _with_base_estimate(self, state: RobotState) -> RobotState:
        """The state with the base pose from :class:`BaseObserver` (odometry corrected, not
        delayed): what the kinematics and the IK's feedback use."""
        q = state.q.copy()
        q[BASE] = self.base_observer.update(state.q)
        return RobotState(state.t, q, state.qd)

    def _bounds(self, z_start_m: float) -> Bounds:
        """The admittance's wind-up bounds for a handle that starts ``z_start_m`` high: heights
        from safety.handle_drop_max below to safety.handle_rise_max above it, within the
        absolute safety.handle_z_min and handle_z_max."""
        sa = self.robot.safety
        return Bounds(
            tracking_m=sa.tracking_bound_m,
            tracking_rad=sa.tracking_bound_rad,
            z_min_m=max(sa.handle_z_min, z_start_m - sa.handle_drop_max),
            z_max_m=min(sa.handle_z_max, z_start_m + sa.handle_rise_max),
            reach_m=sa.reach_max,
            acceleration_m_s2=self.robot.limits.hand_acceleration,
        )

    def _stuck(self, reading: WrenchReading, t: float) -> bool:
        """True once new readings have repeated one bit-identical wrench for longer than
        safety.ft_stuck_s: a live sensor's noise changes its counts every sample, so only a
        frozen sensor (or its driver) repeats them (out-of-range values are caught earlier)."""
        key = reading.wrench_S.tobytes()
        if key != self._stuck_key:
            self._stuck_key, self._stuck_since = key, t
            return False
        return t - self._stuck_since > self.robot.safety.ft_stuck_s

    def begin_stop(self) -> None:
        self.safety.begin_stop()

    @property
    def stopped(self) -> bool:
        return self.safety.stopped

    def _wrench_fault(
        self, reading: WrenchReading | None, R_W_S: np.ndarray, t: float
    ) -> Note | None:
        """The human wrench in W from ``reading``; the F/T fault it shows, if any."""
        fault = None
        if reading is not None:
            try:
                self._wrench_W = self.wrench.update(reading, R_W_S)
            except DriverError as err:
                fault = Note(Fault.FT_FAULT, str(err))
            if self.wrench.last_good_t == reading.t:
                self._last_reading_t = t
            if fault is None and self._stuck(reading, t):
                fault = Note(Fault.FT_STUCK)
        if fault is None and t - self._last_reading_t > self._ft_stale_s:
            fault = Note(Fault.FT_STALE)
        return fault

    def _to_robot_world(
        self, sample: HumanSample | None, T_W_handle: np.ndarray, t: float
    ) -> HumanSample | None:
        """The sample in W, and its hand/handle pair for the registration."""
        if sample is None:
            return None
        if sample.hand_W is not None:
            self.registration.add(t, sample.hand_W, T_W_handle[:3, 3])
        if self._known_T_W_M is not None:
            return to_robot_world(sample, self._known_T_W_M)
        fit = self.registration.update(t)
        return None if fit is None else to_robot_world(sample, fit.T_W_M)

    def _excitation_setpoint(self, t: float) -> Setpoint:
        """Start-up motion: a stiff spring to x0 + A·sin(2π τ/T)·u, u the base's forward axis."""
        T0, u = self._excitation
        T_ref = T0.copy()
        duration = self.robot.registration.duration_s
        phase = min(1.0, (t - self._register_until) / duration + 1.0)
        T_ref[:3, 3] += self.robot.registration.amplitude_m * math.sin(2 * math.pi * phase) * u
        return hold_setpoint(T_ref, self.robot)

    def _finish_registration(self) -> Note | None:
        """End of the start-up motion: the fit, or the reason to refuse the run."""
        fit = self.registration.fit_window()
        reg = self.robot.registration
        if fit is None:
            refused = "no hand positions from the mocap during the start-up motion"
        elif fit.spread_m < reg.min_spread_m:
            refused = (
                f"the handle moved {100 * fit.spread_m:.2f} cm RMS, below "
                f"registration.min_spread_m = {100 * reg.min_spread_m:.2f} cm"
            )
        elif fit.residual_m > reg.residual_max_m:
            refused = (
                f"residual {100 * fit.residual_m:.2f} cm RMS above "
                f"registration.residual_max_m = {100 * reg.residual_max_m:.2f} cm"
            )
        else:
            self._phase = Mode.RUN
            return None
        self._phase = Mode.STOP
        return Note(Fault.REGISTRATION, refused)

    def _hold_reason(
        self, balance: BalanceState, strategy_setpoint: Setpoint, target_clamped: bool, t: float
    ) -> Fault | None:
        """Why the loop must hold now (None for no reason); see the class doc."""
        if not target_clamped:
            self._clamped_since = None
        elif self._clamped_since is None:
            self._clamped_since = t
        fit = self.registration.fit
        reg_max_m = self.robot.registration.residual_max_m
        force_N = math.hypot(*self._wrench_W[:3].tolist())
        field_W = strategy_setpoint.wrench_extra_W
        field_N = 0.0 if field_W is None else math.hypot(*field_W[:3].tolist())
        reasons = (
            (Fault.FORCE_CAP, force_N > self.force_cap_N),
            (Fault.GRIP, self._grip.update(force_N, field_N, t)),
            (Fault.REGISTRATION, self._known_T_W_M is None and fit is not None
             and fit.residual_m > reg_max_m),
            (Fault.TRACKING, self._clamped_since is not None
             and t - self._clamped_since >= self.robot.safety.tracking_hold_s),
            (Fault.MOCAP_STALE, not balance.fresh),
        )  # fmt: skip
        return next((name for name, active in reasons if active), None)

    def step(
        self,
        sample: HumanSample | None,
        reading: WrenchReading | None,
        state: RobotState,
        t: float,
    ) -> TickResult:
        state = self._with_base_estimate(state)
        T_W_handle, T_W_S = self.wholebody.fk(state.q)
        self._T_W_handle = T_W_handle
        note = self._wrench_fault(reading, T_W_S[:3, :3], t)
        if note is not None and not self.safety.stopping:
            self.safety.begin_stop()

        if self._phase is not Mode.RUN:
            setpoint, fade, mode = self._excitation_setpoint(t), None, Mode.REGISTER
            if sample is not None:
                self._last_raw = sample
            if self._phase is Mode.REGISTER and t >= self._register_until:
                refused = self._finish_registration()
                if refused is not None:
                    note = note or refused
                    self.safety.begin_stop()
                else:  # fade from the start-up spring into the strategy, from the last sample
                    self._hold = setpoint
                    self._fade.set(1.0, False, t)
                    sample = sample or self._last_raw
        sample_W = self._to_robot_world(sample, T_W_handle, t)
        balance = self.estimator.update(sample_W, t)
        strategy_setpoint = self.strategy.update(balance, T_W_handle, t)
        if self._phase is Mode.RUN:
            setpoint, fade, mode, event = self._run_setpoint(balance, strategy_setpoint, t)
            note = note or event

        measured = Measured(T_W_handle, self._arm_base_xy(state.q))
        target = self.admittance.step(self._wrench_W, setpoint, measured, fade)
        self._last_clamped = target.clamped
        try:
            unloaded = math.hypot(*self._wrench_W[:3].tolist()) < self.robot.ik.posture_load_N
            self.wholebody.hold_posture(mode is Mode.HOLD or unloaded)
            qdot = self.wholebody.solve(target, state)
        except IKError as err:
            note = note or Note(Fault.IK, str(err))
            self.safety.begin_stop()
            qdot = np.zeros(N_JOINTS)
        if self.safety.stopping:
            mode = Mode.STOP
        qdot = self.safety.filter(qdot, self.dt, state.q)
        self.base_observer.commanded(qdot)
        return TickResult(
            qdot, balance, setpoint, target, self._wrench_W, T_W_handle, mode, note,
            self.admittance.spring_force_W.copy(),
            self._assist_force_N(balance), self.registration.fit, sample_W,
        )  # fmt: skip

    def _run_setpoint(
        self, balance: BalanceState, strategy_setpoint: Setpoint, t: float
    ) -> tuple[Setpoint, tuple[Setpoint, float] | None, Mode, Note | None]:
        """``(setpoint, fade, mode, event)`` of the run phase: the strategy, a hold, or a
        crossfade between them (the hold's weight ramps in and out)."""
        reason = self._hold_reason(balance, strategy_setpoint, self._last_clamped, t)
        holding = self._fade.rising
        if reason is not None and not holding:
            self._hold = hold_setpoint(self._hold_anchor(reason, strategy_setpoint), self.robot)
            self._fade.set_rising(True, t)
            holding = True
        elif reason is None and holding:
            self._fade.set_rising(False, t)
            holding = False
        weight = self._fade.level(t)
        event = Note(reason) if reason is not None and reason in HOLD_EVENTS else None
        if self._hold is None or (weight == 0.0 and not holding):
            self._hold = None
            return strategy_setpoint, None, Mode.RUN, event
        mode = Mode.HOLD if holding else Mode.RUN
        if weight == 1.0:
            return self._hold, None, mode, event
        return self._hold, (strategy_setpoint, 1.0 - weight), mode, event

    def _assist_force_N(self, balance: BalanceState) -> float:
        """The setpoints' spring and field force on the admittance (crossfades included) along
        the inward normal of the DZ edge the CoP is outside of [N] (> 0 pushes back into the
        DZ); NaN when the CoP is inside (no edge)."""
        if balance.edge_W is None:
            return math.nan
        if balance.edge_W is not self._edge_W:  # the estimator keeps one tuple per edge
            self._edge_W = balance.edge_W
            self._normal_in_W = inward_normal(balance.edge_W, balance.dz_W).tolist()
        nx, ny = self._normal_in_W
        fx, fy, _ = self.admittance.spring_force_W.tolist()
        return fx * nx + fy * ny

    def _hold_anchor(self, reason: Fault, strategy_setpoint: Setpoint) -> np.ndarray:
        """Where a hold holds: the strategy's reference when the mocap is stale (the support the
        person leans on is kept), else the measured handle (the robot stays where it is and
        adds nothing; x_d may be out of reach)."""
        if reason is Fault.MOCAP_STALE:
            return strategy_setpoint.T_W_ref
        bounds = self.admittance.bounds
        T = np.array(self._T_W_handle)
        if bounds is not None:  # a handle dragged past a height bound is held at the bound
            T[2, 3] = min(max(T[2, 3], bounds.z_min_m), bounds.z_max_m)
        return T

    @staticmethod
    def _arm_base_xy(q: np.ndarray) -> np.ndarray:
        """Horizontal position (2,) [m] in W of the arm's base (the mount on the base)."""
        x, y, yaw = q[BASE].tolist()
        c, s = math.cos(yaw), math.sin(yaw)
        mx, my = ARM_MOUNT_B[0], ARM_MOUNT_B[1]
        return np.array((x + c * mx - s * my, y + s * mx + c * my))
