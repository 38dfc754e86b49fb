"""The simulated person's parameters: the ankle-control gain sets from the literature, the
holding arm and the whole person's record (docs/person.md; population.py draws them per
subject). Angles in rad, stiffnesses in N·m/rad, dampings in N·m·s/rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from balancebot.core.profiles import SubjectProfile
from balancebot.sim.behaviour import BehaviourParams, Limits

ELBOW_STRAIGHT_RAD = 0.05  # the elbow does not extend beyond straight
ELBOW_STOP_NM_RAD = 500.0  # passive stop stiffness and damping (chosen)
ELBOW_STOP_NMS_RAD = 5.0


@dataclass(frozen=True)
class AnkleGains:
    """Ankle controller: intrinsic k_int [N·m/rad], b_int [N·m·s/rad]; neural PD k_p, k_d
    with delay ``delay_s`` [s]."""

    k_int: float
    b_int: float
    k_p: float
    k_d: float
    delay_s: float


@dataclass(frozen=True)
class LiteratureSet:
    """An identified ankle-control fit for a body of inertia J about the ankle, mass m, CoM
    height h (docs/person.md#ankle-control)."""

    name: str
    inertia_kgm2: float
    mass_kg: float
    com_height_m: float
    gains: AnkleGains

    def scaled(self, inertia_kgm2: float, mass_kg: float, com_height_m: float) -> AnkleGains:
        """Gains for another body: stiffnesses ∝ m·g·h (same fraction of the gravity load),
        dampings ∝ √(J·m·g·h) (same damping ratio), same delay."""
        k = mass_kg * com_height_m / (self.mass_kg * self.com_height_m)
        d = math.sqrt(
            inertia_kgm2
            * mass_kg
            * com_height_m
            / (self.inertia_kgm2 * self.mass_kg * self.com_height_m)
        )
        g = self.gains
        return AnkleGains(g.k_int * k, g.b_int * d, g.k_p * k, g.k_d * d, g.delay_s)


ANKLE_SETS: dict[str, LiteratureSet] = {
    # PMC5664365 Table 1
    "A": LiteratureSet("A", 66.0, 75.0, 0.83, AnkleGains(40.5, 68.8, 943.9, 313.5, 0.097)),
    # JNER 2017, 10.1186/s12984-017-0299-x, Table 3
    "B": LiteratureSet("B", 80.8, 70.1, 0.99, AnkleGains(94.4, 10.9, 908.2, 591.7, 0.104)),
}


@dataclass(frozen=True)
class ArmParams:
    """Holding arm: posture and a relaxed grasp's joint impedance.

    Posture (chosen): the elbow a little behind the shoulder, the forearm 6° above horizontal,
    the hand in front at about 0.68 H (the highest the robot reaches for the tallest subject).
    Stiffness: tens of N·m/rad for a relaxed arm (Mussa-Ivaldi, Hogan & Bizzi 1985; Gomi & Osu
    1998); population.py draws it per subject. Damping (chosen) gives the forearm a damping
    ratio of about 0.5. The elbow stops when straight (ELBOW_STRAIGHT_RAD).
    """

    shoulder_rad: float = -0.1  # slight extension: the elbow a little behind the shoulder
    elbow_rad: float = 1.78  # flexion: the hand a little above the elbow
    shoulder_stiffness_Nm_rad: float = 40.0
    shoulder_damping_Nms_rad: float = 3.0
    elbow_stiffness_Nm_rad: float = 12.0
    elbow_damping_Nms_rad: float = 1.0


@dataclass(frozen=True)
class PersonParams:
    """A person's balance parameters. Fractions of the voluntary limits are of the ankle→toe
    (forward) or ankle→heel (backward) distance; see population.py for how they are drawn."""

    ankle: AnkleGains
    voluntary_fwd_frac: float = 0.60  # widest voluntary oscillation (real recoverable zone)
    voluntary_bwd_frac: float = 0.50
    quiet_com_x_m: float = 0.04  # CoM projection in quiet stance, in front of the ankle [m]
    # ankle stiffness kept in a loss of balance, in m·g·h: intrinsic (undelayed) and reflex
    loss_intrinsic_frac_mgh: float = 0.40
    loss_reflex_frac_mgh: float = 0.20
    arm: ArmParams = field(default_factory=ArmParams)
    grip_stiffness_N_m: float = 3000.0  # hand–handle spring (chosen: docs/person.md#the-grip)
    grip_damping_Ns_m: float = 100.0
    sway_torque_frac_mgh: float = 0.002  # rms ankle torque noise / (m·g·h)
    sway_corr_s: float = 0.5  # correlation time of that noise [s]
    behaviour: BehaviourParams = field(default_factory=BehaviourParams)

    def limits(self, subject: SubjectProfile, com_height_m: float = 1.0) -> Limits:
        """The person's limits in F [m] for this subject's feet (and the CoM height above the
        ankle of their body, for ω0 and the sway perception threshold)."""
        heel = -subject.heel_offset_frac * subject.foot_length
        toe = heel + subject.foot_length
        return Limits(
            heel_x_m=heel,
            toe_x_m=toe,
            voluntary_bwd_x_m=self.voluntary_bwd_frac * heel,
            voluntary_fwd_x_m=self.voluntary_fwd_frac * toe,
            quiet_x_m=self.quiet_com_x_m,
            com_height_m=com_height_m,
        )
