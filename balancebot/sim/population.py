"""Virtual subjects drawn, seeded, from the study's population (docs/person.md#variability).

Study (Ruiz-Ruiz et al. 2022): 12 healthy adults, 6 women and 6 men, age 29.3 ± 4.4 y,
mass 65.5 ± 13.2 kg, height 170.7 ± 9.4 cm. Sex-specific values are our choice: men and women
are offset by ± ``sex_*_offset`` from the pooled mean, the within-sex spread follows from the
pooled SD (σ_w² = σ² − offset²), and the 12 drawn values are then rescaled affinely so their
sample mean and SD equal the study's exactly. Balance parameters are drawn per subject from
the distributions in :class:`PopulationParams` (each field names its source, or "chosen", or
"fitted on FSA forward"), ankle gains from a literature set (docs/person.md#ankle-control) scaled to
the subject's body. The fields are plain numbers so that a dotted path
(``population.decision_mean_s``) names each one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from balancebot.core.anthropometry import Sex, foot_size, sagittal_body
from balancebot.core.profiles import SubjectProfile
from balancebot.sim.behaviour import BehaviourParams
from balancebot.sim.body_kinematics import pendulum
from balancebot.sim.person_params import ANKLE_SETS, ArmParams, PersonParams

Normal = tuple[float, float]  # (mean, SD)


@dataclass(frozen=True)
class PopulationParams:
    """The study's population and our chosen spreads of the balance parameters."""

    n_women: int = 6
    n_men: int = 6
    age_y: Normal = (29.3, 4.4)  # study
    mass_kg: Normal = (65.5, 13.2)  # study
    height_m: Normal = (1.707, 0.094)  # study
    sex_mass_offset_kg: float = 8.5  # men +, women − (chosen, typical adult dimorphism)
    sex_height_offset_m: float = 0.063  # chosen
    voluntary_fwd_frac: Normal = (0.60, 0.05)  # of ankle→toe (functional BoS ≈ ½ the BoS)
    voluntary_bwd_frac: Normal = (0.50, 0.06)  # of ankle→heel
    quiet_com_x_m: Normal = (0.04, 0.008)  # quiet-stance CoM a few cm in front of the ankle
    ankle_sets: tuple[str, ...] = ("A", "B")  # literature sets, one drawn per subject
    # ankle stiffness kept in the loss, fractions of m·g·h: intrinsic, from the chordal
    # stiffness of Loram, Maganaris & Lakie 2007 (101 % → 19 % from 0.03° to 7°) read at the
    # 1–5° of these falls; reflex (delayed) chosen, with intrinsic + reflex < 1 (Loram & Lakie
    # 2002: intrinsic stiffness alone cannot hold the body)
    loss_intrinsic_mean: float = 0.40
    loss_intrinsic_sd: float = 0.08
    loss_reflex_mean: float = 0.20  # chosen
    loss_reflex_sd: float = 0.05  # chosen
    # fraction of the lean's voluntary drive withdrawn (fitted on FSA forward; spread chosen)
    fall_depth_mean: float = 0.40
    fall_depth_sd: float = 0.08
    # time held, not returned, before pushing: log-normal across subjects (fitted on FSA fwd)
    decision_mean_s: float = 0.45
    decision_sd_s: float = 0.8
    # relaxed arm's joint stiffness: the defaults of ArmParams × scale × a log-normal factor
    arm_stiffness_scale: float = 1.0
    arm_stiffness_cv: float = 0.25  # chosen


@dataclass(frozen=True)
class VirtualSubject:
    profile: SubjectProfile  # without DZ: calibration finds it
    age_y: float
    ankle_set: str
    person: PersonParams


def _matched(
    rng: np.random.Generator, sexes: list[Sex], pooled: Normal, offset: float
) -> np.ndarray:
    """Sex-offset normal draws rescaled to the pooled sample mean and SD exactly (a single
    subject is the sex-offset mean: one draw has no spread to rescale)."""
    mean, sd = pooled
    within = math.sqrt(max(sd * sd - offset * offset, 1e-12))
    x = np.array([mean + (offset if s == "m" else -offset) for s in sexes])
    if len(x) < 2:
        return x
    x = x + within * rng.standard_normal(len(sexes))
    return mean + sd * (x - x.mean()) / x.std(ddof=1)


def _draw(rng: np.random.Generator, dist: Normal, lo: float, hi: float) -> float:
    return float(np.clip(dist[0] + dist[1] * rng.standard_normal(), lo, hi))


def _lognormal(rng: np.random.Generator, mean: float, sd: float) -> float:
    """A log-normal draw with this mean and SD."""
    sigma2 = math.log1p((sd / mean) ** 2)
    return float(mean * math.exp(math.sqrt(sigma2) * rng.standard_normal() - sigma2 / 2))


def body_gains_person(
    subject: SubjectProfile, ankle_set: str = "A", arm: ArmParams | None = None, **fields: Any
) -> PersonParams:
    """PersonParams for ``subject`` with the literature set's ankle gains scaled to its body
    (arm in ``arm``'s posture); ``fields`` override the other PersonParams defaults."""
    arm = arm or ArmParams()
    inertia, mass, height = pendulum(sagittal_body(subject.mass, subject.height, subject.sex), arm)
    gains = ANKLE_SETS[ankle_set].scaled(inertia, mass, height)
    return PersonParams(ankle=gains, arm=arm, **fields)


def draw_population(
    seed: int, params: PopulationParams = PopulationParams()
) -> list[VirtualSubject]:
    """The virtual cohort, women first (ids S01…), deterministic for ``seed``."""
    rng = np.random.default_rng(seed)
    women: list[Sex] = ["f"] * params.n_women
    men: list[Sex] = ["m"] * params.n_men
    sexes = women + men
    n = len(sexes)
    masses = _matched(rng, sexes, params.mass_kg, params.sex_mass_offset_kg)
    heights = _matched(rng, sexes, params.height_m, params.sex_height_offset_m)
    ages = _matched(rng, sexes, params.age_y, 0.0)
    cohort = []
    for i in range(n):
        sex, height = sexes[i], float(heights[i])
        length, width = foot_size(height, sex)
        profile = SubjectProfile(
            id=f"S{i + 1:02d}",
            mass=round(float(masses[i]), 1),
            height=round(height, 3),
            sex=sex,
            foot_length=round(length, 4),
            foot_width=round(width, 4),
        )
        vol_fwd = _draw(rng, params.voluntary_fwd_frac, 0.35, 0.80)
        vol_bwd = _draw(rng, params.voluntary_bwd_frac, 0.25, 0.75)
        ankle_set = params.ankle_sets[int(rng.integers(len(params.ankle_sets)))]
        intrinsic = _draw(rng, (params.loss_intrinsic_mean, params.loss_intrinsic_sd), 0.1, 0.7)
        reflex = _draw(rng, (params.loss_reflex_mean, params.loss_reflex_sd), 0.0, 0.85 - intrinsic)
        k_arm = _lognormal(rng, params.arm_stiffness_scale, params.arm_stiffness_cv)
        a = ArmParams()
        arm = replace(
            a,
            shoulder_stiffness_Nm_rad=a.shoulder_stiffness_Nm_rad * k_arm,
            elbow_stiffness_Nm_rad=a.elbow_stiffness_Nm_rad * k_arm,
        )
        behaviour = BehaviourParams(
            fall_depth=_draw(rng, (params.fall_depth_mean, params.fall_depth_sd), 0.02, 0.9),
            decision_time_s=_lognormal(rng, params.decision_mean_s, params.decision_sd_s),
        )
        person = body_gains_person(
            profile,
            ankle_set,
            arm,
            voluntary_fwd_frac=vol_fwd,
            voluntary_bwd_frac=vol_bwd,
            quiet_com_x_m=_draw(rng, params.quiet_com_x_m, 0.02, 0.06),
            loss_intrinsic_frac_mgh=intrinsic,
            loss_reflex_frac_mgh=reflex,
            behaviour=behaviour,
        )
        cohort.append(VirtualSubject(profile, round(float(ages[i]), 1), ankle_set, person))
    return cohort
