"""Virtual subjects drawn, seeded, from the study's population (DESIGN §5).

Study (Ruiz-Ruiz et al. 2022): 12 healthy adults, 6 women and 6 men, age 29.3 ± 4.4 y,
mass 65.5 ± 13.2 kg, height 170.7 ± 9.4 cm. Sex-specific values are our choice: men and women
are offset by ± ``sex_*_offset`` from the pooled mean, the within-sex spread follows from the
pooled SD (σ_w² = σ² − offset²), and the 12 drawn values are then rescaled affinely so their
sample mean and SD equal the study's exactly. Balance parameters are drawn per subject from
the distributions in :class:`PopulationParams` (chosen, see each field), ankle gains from a
literature set (control_sim §4.3) scaled to the subject's body.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from balancebot.profiles import SubjectProfile
from balancebot.sim.anthropometry import Sex, foot_size, sagittal_body
from balancebot.sim.person import ANKLE_SETS, ArmParams, PersonParams, pendulum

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
    los_fwd_frac: Normal = (0.90, 0.03)  # of ankle→toe, near the edge of the feet
    los_bwd_frac: Normal = (0.85, 0.04)  # of ankle→heel
    quiet_com_x_m: Normal = (0.04, 0.008)  # quiet-stance CoM a few cm in front of the ankle
    los_margin_frac: float = 0.10  # LoS at least this fraction beyond the voluntary limit
    ankle_sets: tuple[str, ...] = ("A", "B")  # literature sets, one drawn per subject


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


def body_gains_person(
    subject: SubjectProfile, ankle_set: str = "A", **fields: float
) -> PersonParams:
    """PersonParams for ``subject`` with the literature set's ankle gains scaled to its body
    (arm in the default posture); ``fields`` override the other PersonParams defaults."""
    arm = ArmParams()
    inertia, mass, height = pendulum(sagittal_body(subject.mass, subject.height, subject.sex), arm)
    gains = ANKLE_SETS[ankle_set].scaled(inertia, mass, height)
    return PersonParams(ankle=gains, arm=arm, **fields)


def draw_population(
    seed: int, params: PopulationParams = PopulationParams()
) -> list[VirtualSubject]:
    """The virtual cohort, women first (ids S01…), deterministic for ``seed``."""
    rng = np.random.default_rng(seed)
    sexes: list[Sex] = ["f"] * params.n_women + ["m"] * params.n_men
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
        m = params.los_margin_frac
        ankle_set = params.ankle_sets[int(rng.integers(len(params.ankle_sets)))]
        person = body_gains_person(
            profile,
            ankle_set,
            voluntary_fwd_frac=vol_fwd,
            voluntary_bwd_frac=vol_bwd,
            los_fwd_frac=_draw(rng, params.los_fwd_frac, vol_fwd + m, 0.97),
            los_bwd_frac=_draw(rng, params.los_bwd_frac, vol_bwd + m, 0.97),
            quiet_com_x_m=_draw(rng, params.quiet_com_x_m, 0.02, 0.06),
        )
        cohort.append(VirtualSubject(profile, round(float(ages[i]), 1), ankle_set, person))
    return cohort
