"""The simulated person's protocol: calibration and trials as a state machine
(docs/person.md#decisions).

The machine sees only what the person has: their own body (CoM projection and its velocity,
the true CoP, what their feet and the force at their hand can hold), their own limits, the
time. It never reads the controller's files (no DZ, no strategy) and never knows which strategy
runs: every strategy meets the same person.

Everything is sagittal, in the feet frame F (x forward from the midpoint of the ankles), metres.
A trial, mechanism by mechanism (sources in the README's table):

- *Onset* (``exit``): the person leans by the ankles toward their own voluntary limit and past
  it, by a fraction of the lean drawn per trial; there they emulate the loss of balance.
- *The loss*: they withdraw a fraction ``fall_depth`` of the voluntary drive that holds the lean
  (the ankle torque beyond quiet stance); intrinsic and reflex stiffness stay (person.Person).
- *Arrest*: the fall is arrested once the body's outward speed is below the perception threshold
  for sway (Fitzpatrick & McCloskey 1994: 0.003 rad at 0.001 rad/s). Only then is the help
  judged.
- *Judgement*: carried back (moved back by a perceptible 0.003 rad), they go with it and the
  clock starts again; held but not returned for their decision time, they push (forward fall:
  extend the arm) or pull (backward: flex it). Back within their own voluntary limit they resume
  their own control (``resume``): the trial is recovered.
- *Stepping*: the extrapolated CoM ξ = x + v/ω0 (Hof 2005) beyond what the feet at their edge and
  the hand's present support can hold (``BodyView.support_*``): the fall cannot be arrested
  in place, they step, and the trial fails.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from balancebot.core.physics import GRAVITY_M_S2 as G


@dataclass(frozen=True)
class BehaviourParams:
    """One person's protocol parameters (SI); population.py draws the ones that vary."""

    quiet_s: float = 2.0  # quiet stance before the lean (chosen)
    lean_speed_m_s: float = 0.03  # CoM-projection speed of the lean, ≈ 1.8 °/s (chosen)
    # onset past the voluntary limit, as a fraction of that limit's distance from quiet stance
    onset_overshoot_frac: float = 0.05  # mean (chosen)
    onset_sd_frac: float = 0.10  # trial-to-trial SD (chosen)
    fall_depth: float = 0.4  # fraction of the lean's voluntary drive withdrawn (fitted)
    decision_time_s: float = 0.45  # held, not returned, for this long → push (fitted, per subject)
    decision_trial_cv: float = 0.25  # trial-to-trial coefficient of variation (chosen)
    perceive_angle_rad: float = 0.003  # sway perception threshold (Fitzpatrick & McCloskey 1994)
    perceive_rate_rad_s: float = 0.001  # the same study's sway speed
    # a push (FWD) or pull (BWD) is an arm extension or flexion, measured as the equivalent
    # elbow rotation: the hand moves rate × forearm length per second (person.Person)
    push_rate_rad_s: float = 0.5  # (chosen)
    push_limit_rad: float = 0.5  # (chosen)
    return_speed_m_s: float = 0.05  # CoM speed back to quiet stance after resuming (chosen)
    calibration_period_s: float = 6.0  # one forward-backward oscillation (chosen)
    calibration_cycles: int = 3
    reference_bandwidth_rad_s: float = 10.0  # motor planning: critically damped smoothing


@dataclass(frozen=True)
class Limits:
    """The person's own sagittal limits in F [m] (x forward, ankle at 0)."""

    heel_x_m: float
    toe_x_m: float
    voluntary_bwd_x_m: float  # widest voluntary oscillation = the real recoverable zone
    voluntary_fwd_x_m: float
    quiet_x_m: float  # CoM projection in quiet stance
    com_height_m: float = 1.0  # CoM height above the ankle: ω0 = √(g/h), sway angle → metres

    @property
    def omega0_rad_s(self) -> float:
        return math.sqrt(G / self.com_height_m)


class BodyView(NamedTuple):  # a tuple: built every control tick, cheaper than a dataclass
    """What the person perceives of their body at time ``t`` [s], in F.

    ``support_bwd_x_m`` / ``support_fwd_x_m``: the CoM projections that the feet (true CoP at
    the heel / toe) together with the present hand force can hold statically.
    """

    t: float
    com_x_m: float  # CoM ground projection
    com_vel_x_m_s: float
    cop_x_m: float  # true CoP (pressure under the feet)
    support_bwd_x_m: float = -math.inf
    support_fwd_x_m: float = math.inf


class PersonCommand(NamedTuple):  # a tuple: built every control tick
    """Behaviour → body: CoM-projection reference (F; m, m/s, m/s²) and the mode of the moment.

    ``onset_x_m``: finite while the voluntary drive is withdrawn (the loss of balance), the CoM
    projection where it began; ``fall_depth`` the fraction withdrawn. ``feet_bound``: the ankle
    torque keeps the true CoP under the foot (False after a step: the person stands on the new
    support). ``elbow_offset_rad``: a push (< 0) or pull (> 0) as the equivalent elbow
    rotation; the person turns it into an arm motion in hand space.
    """

    com_x_ref_m: float
    com_vel_ref_m_s: float = 0.0
    com_acc_ref_m_s2: float = 0.0
    onset_x_m: float = math.nan
    fall_depth: float = 0.0
    elbow_offset_rad: float = 0.0
    feet_bound: bool = True


@dataclass(frozen=True)
class Event:
    name: str  # exit (loss of balance), arrest, push, resume, step
    t: float


def must_step(view: BodyView, omega0_rad_s: float) -> bool:
    """Hof (2005) with the hand: ξ = x + v/ω0 outside what feet and hand can hold."""
    xcom = view.com_x_m + view.com_vel_x_m_s / omega0_rad_s
    return not view.support_bwd_x_m <= xcom <= view.support_fwd_x_m


class TrialDraw(NamedTuple):
    """What an attempt drew at its start: its direction (+1 FWD, −1 BWD), the CoM projection in
    F where the loss of balance begins [m], and the decision time [s] held, not returned,
    before pushing."""

    direction: int
    onset_x_m: float
    decision_s: float


@dataclass
class _Trial:
    direction: int
    onset_x_m: float
    decision_s: float
    t_state: float
    t_still: float = 0.0  # last perceptible return (or the arrest) [s]
    anchor_x_m: float = 0.0  # outermost CoM since then [m]
    push_start: float | None = None


@dataclass
class Behaviour:
    """State machine of the person's protocol. ``update`` once per control tick.

    States: idle, calibration, quiet, lean, fall, held, push, return, rest, stepped.
    ``rng`` draws what differs between attempts (onset, decision time).
    """

    limits: Limits
    params: BehaviourParams = field(default_factory=BehaviourParams)
    rng: np.random.Generator = field(default_factory=lambda: np.random.default_rng(0))
    state: str = "idle"
    events: list[Event] = field(default_factory=list)
    outcome: str | None = None  # recovered | stepped, once a trial is over
    _x_ref: float = field(init=False, default=math.nan)
    _x_smooth: float = field(init=False, default=math.nan)
    _v_smooth: float = field(init=False, default=0.0)
    _elbow: float = field(init=False, default=0.0)
    _t0: float = field(init=False, default=0.0)
    _t_last: float = field(init=False, default=0.0)
    _trial: _Trial | None = field(init=False, default=None)

    def __post_init__(self) -> None:
        self._x_ref = self._x_smooth = self.limits.quiet_x_m

    @property
    def trial(self) -> TrialDraw | None:
        """The present trial's draws (``start_trial``); None before one or in calibration."""
        tr = self._trial
        return None if tr is None else TrialDraw(tr.direction, tr.onset_x_m, tr.decision_s)

    def start_calibration(self, t: float) -> None:
        """Widest voluntary oscillations forward and backward, from quiet stance, then idle."""
        self.state, self._t0, self._trial, self.outcome = "calibration", t, None, None

    def start_trial(self, direction: int, t: float) -> None:
        """One trial toward ``direction`` (+1 FWD, −1 BWD): quiet, lean, loss of balance.
        Draws this attempt's onset and decision time."""
        d = 1 if direction > 0 else -1
        lim, p = self.limits, self.params
        limit = lim.voluntary_fwd_x_m if d > 0 else lim.voluntary_bwd_x_m
        past = p.onset_overshoot_frac + p.onset_sd_frac * self.rng.standard_normal()
        onset = limit + max(past, 0.0) * (limit - lim.quiet_x_m)
        sigma = math.sqrt(math.log1p(p.decision_trial_cv**2))  # log-normal, mean = the person's
        decision = p.decision_time_s * math.exp(sigma * self.rng.standard_normal() - sigma**2 / 2)
        self._trial = _Trial(d, onset, decision, t)
        self.state, self.outcome = "quiet", None

    def update(self, view: BodyView) -> PersonCommand:
        dt = max(view.t - self._t_last, 0.0)
        self._t_last = view.t
        if self.state != "stepped" and must_step(view, self.limits.omega0_rad_s):
            self._enter("stepped", view.t)
            self.events.append(Event("step", view.t))
            if self.outcome is None:  # a step after a recovery does not undo it
                self.outcome = "stepped"
            self._restart_reference(view)
        handler = getattr(self, "_" + self.state)
        return self._smooth(handler(view, dt), dt)

    def _smooth(self, raw: PersonCommand, dt: float) -> PersonCommand:
        """Critically damped 2nd-order smoothing of the raw target position (motor planning):
        a smooth reference with its velocity and acceleration, so steps and rate jumps of the
        target do not kick the ankle (a ramp lags by 2·speed/bandwidth)."""
        w = self.params.reference_bandwidth_rad_s
        acc = w * w * (raw.com_x_ref_m - self._x_smooth) - 2.0 * w * self._v_smooth
        self._v_smooth += acc * dt
        self._x_smooth += self._v_smooth * dt
        return raw._replace(
            com_x_ref_m=self._x_smooth, com_vel_ref_m_s=self._v_smooth, com_acc_ref_m_s2=acc
        )

    def _restart_reference(self, v: BodyView) -> None:
        """Own control takes over from where the body is, as it moves."""
        self._x_ref = self._x_smooth = v.com_x_m
        self._v_smooth = v.com_vel_x_m_s

    # -- rules ------------------------------------------------------------------------------

    def _enter(self, state: str, t: float) -> None:
        self.state = state
        if self._trial is not None:
            self._trial.t_state = t

    def _toward(self, target: float, speed: float, dt: float) -> float:
        """Move the raw target toward ``target`` at ``speed`` [m/s]; returns it."""
        step = target - self._x_ref
        self._x_ref = (
            target if abs(step) <= speed * dt else self._x_ref + math.copysign(speed * dt, step)
        )
        return self._x_ref

    def _release_elbow(self, dt: float) -> float:
        r = self.params.push_rate_rad_s * dt
        self._elbow = 0.0 if abs(self._elbow) <= r else self._elbow - math.copysign(r, self._elbow)
        return self._elbow

    def _hold_quiet(self, dt: float) -> PersonCommand:
        x = self._toward(self.limits.quiet_x_m, self.params.return_speed_m_s, dt)
        return PersonCommand(x, elbow_offset_rad=self._release_elbow(dt))

    def _loss(self, tr: _Trial, elbow: float = 0.0) -> PersonCommand:
        return PersonCommand(
            self._x_ref,
            onset_x_m=tr.onset_x_m,
            fall_depth=self.params.fall_depth,
            elbow_offset_rad=elbow,
        )

    def _back_within_limit(self, tr: _Trial, v: BodyView) -> bool:
        """Back inside their own voluntary limit: resume their own control (recovered)."""
        lim = self.limits
        limit = lim.voluntary_fwd_x_m if tr.direction > 0 else lim.voluntary_bwd_x_m
        if tr.direction * (v.com_x_m - limit) > 0.0:
            return False
        self.events.append(Event("resume", v.t))
        self.outcome = "recovered"
        self._restart_reference(v)
        self._enter("return", v.t)
        return True

    # -- states -----------------------------------------------------------------------------

    def _idle(self, v: BodyView, dt: float) -> PersonCommand:
        return self._hold_quiet(dt)

    def _rest(self, v: BodyView, dt: float) -> PersonCommand:
        return self._hold_quiet(dt)

    def _calibration(self, v: BodyView, dt: float) -> PersonCommand:
        lim, p = self.limits, self.params
        centre = 0.5 * (lim.voluntary_fwd_x_m + lim.voluntary_bwd_x_m)
        amp = 0.5 * (lim.voluntary_fwd_x_m - lim.voluntary_bwd_x_m)
        omega = 2.0 * math.pi / p.calibration_period_s
        phase0 = math.asin(max(-1.0, min(1.0, (lim.quiet_x_m - centre) / amp)))
        elapsed = v.t - self._t0
        if elapsed >= p.calibration_cycles * p.calibration_period_s:
            self.state = "idle"
            return self._hold_quiet(dt)
        self._x_ref = centre + amp * math.sin(omega * elapsed + phase0)
        return PersonCommand(self._x_ref)

    def _quiet(self, v: BodyView, dt: float) -> PersonCommand:
        tr = self._trial
        assert tr is not None
        if v.t - tr.t_state >= self.params.quiet_s:
            self._enter("lean", v.t)
        return self._hold_quiet(dt)

    def _lean(self, v: BodyView, dt: float) -> PersonCommand:
        tr = self._trial
        assert tr is not None
        if tr.direction * (v.com_x_m - tr.onset_x_m) >= 0.0:
            self.events.append(Event("exit", v.t))
            self._enter("fall", v.t)
            return self._fall(v, dt)
        self._x_ref += tr.direction * self.params.lean_speed_m_s * dt
        return PersonCommand(self._x_ref)

    def _fall(self, v: BodyView, dt: float) -> PersonCommand:
        """Drive withdrawn; waiting for the fall to be arrested."""
        tr = self._trial
        assert tr is not None
        p, h = self.params, self.limits.com_height_m
        if tr.direction * v.com_vel_x_m_s <= p.perceive_rate_rad_s * h:
            self.events.append(Event("arrest", v.t))
            tr.t_still, tr.anchor_x_m = v.t, v.com_x_m
            self._enter("held", v.t)
            return self._held(v, dt)
        return self._loss(tr)

    def _held(self, v: BodyView, dt: float) -> PersonCommand:
        """Arrested: judging whether the robot brings them back."""
        tr = self._trial
        assert tr is not None
        if self._back_within_limit(tr, v):
            return self._return(v, dt)
        self._track_return(tr, v)
        if v.t - tr.t_still >= tr.decision_s:
            self.events.append(Event("push", v.t))
            self._enter("push", v.t)
            tr.push_start = v.t
        return self._loss(tr)

    def _track_return(self, tr: _Trial, v: BodyView) -> None:
        """A perceptible return (0.003 rad of sway back) restarts the decision clock."""
        out = tr.direction * (v.com_x_m - tr.anchor_x_m)
        if out > 0.0:
            tr.anchor_x_m = v.com_x_m
        elif -out >= self.params.perceive_angle_rad * self.limits.com_height_m:
            tr.anchor_x_m, tr.t_still = v.com_x_m, v.t

    def _push(self, v: BodyView, dt: float) -> PersonCommand:
        tr = self._trial
        assert tr is not None and tr.push_start is not None
        if self._back_within_limit(tr, v):
            return self._return(v, dt)
        p = self.params
        self._elbow = -tr.direction * min(
            p.push_limit_rad, p.push_rate_rad_s * (v.t - tr.push_start)
        )
        return self._loss(tr, self._elbow)

    def _return(self, v: BodyView, dt: float) -> PersonCommand:
        """Own control back to quiet stance; the arm keeps its push until there (letting go
        at once would throw the hand against the handle), and lets go at rest."""
        x = self._toward(self.limits.quiet_x_m, self.params.return_speed_m_s, dt)
        if x == self.limits.quiet_x_m:
            self._enter("rest", v.t)
        return PersonCommand(x, elbow_offset_rad=self._elbow)

    def _stepped(self, v: BodyView, dt: float) -> PersonCommand:
        x = self._toward(self.limits.quiet_x_m, self.params.return_speed_m_s, dt)
        if x == self.limits.quiet_x_m and abs(v.com_x_m - x) < 0.01:
            self.state = "rest"
        return PersonCommand(x, elbow_offset_rad=self._release_elbow(dt), feet_bound=False)
