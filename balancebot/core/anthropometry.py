"""Segment parameters of de Leva (1996) scaled to a subject, lumped into the sagittal body.

Source: P. de Leva, "Adjustments to Zatsiorsky-Seluyanov's segment inertia parameters",
J. Biomech. 29(9):1223-1230, 1996, Table 4 (reference subjects: male 1.741 m / 73.0 kg, female
1.735 m / 61.9 kg). Mass = fraction of body mass; CoM = fraction of the segment length from the
proximal end point; radius of gyration = fraction of the length, about the transverse
(medio-lateral) axis through the segment CoM, i.e. for rotation in the sagittal plane.
Heights not in de Leva's table come from D. A. Winter, "Biomechanics and Motor Control of Human
Movement", Fig. 4.1 (fractions of body height H): ankle 0.039 H, shoulder 0.818 H, shoulder
width 0.259 H, foot width 0.055 H.

The lumped body (all lengths in metres, measured along the straight body from the ankle axis):
feet (fixed to the floor); one straight body link pivoting at the ankle (both legs, trunk, head
and the free arm hanging at the side); the holding arm as two links, the upper arm and the
forearm + hand, whose distal end point is the grip (the hand's CoM).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

Sex = Literal["f", "m"]


@dataclass(frozen=True)
class Segment:
    """de Leva row: mass fraction, CoM fraction from proximal, reference length [m], radius of
    gyration fraction (transverse axis)."""

    mass_frac: float
    com_frac: float
    length_ref_m: float
    gyration_frac: float


DELEVA: dict[Sex, dict[str, Segment]] = {
    "m": {
        "head": Segment(0.0694, 0.5976, 0.2033, 0.376),  # vertex → mid-gonion
        "trunk": Segment(0.4346, 0.4486, 0.5319, 0.347),  # suprasternale → mid hip JC
        "upper_arm": Segment(0.0271, 0.5772, 0.2817, 0.269),  # shoulder JC → elbow JC
        "forearm": Segment(0.0162, 0.4574, 0.2689, 0.265),  # elbow JC → wrist JC
        "hand": Segment(0.0061, 0.7900, 0.0862, 0.513),  # wrist JC → 3rd metacarpale
        "thigh": Segment(0.1416, 0.4095, 0.4222, 0.329),  # hip JC → knee JC
        "shank": Segment(0.0433, 0.4459, 0.4340, 0.249),  # knee JC → lateral malleolus
        "foot": Segment(0.0137, 0.4415, 0.2581, 0.245),  # heel → toe tip
    },
    "f": {
        "head": Segment(0.0668, 0.5894, 0.2002, 0.359),
        "trunk": Segment(0.4257, 0.4151, 0.5293, 0.339),
        "upper_arm": Segment(0.0255, 0.5754, 0.2751, 0.260),
        "forearm": Segment(0.0138, 0.4559, 0.2643, 0.257),
        "hand": Segment(0.0056, 0.7474, 0.0780, 0.454),
        "thigh": Segment(0.1478, 0.3612, 0.3685, 0.364),
        "shank": Segment(0.0481, 0.4416, 0.4323, 0.267),
        "foot": Segment(0.0129, 0.4014, 0.2283, 0.279),
    },
}
REFERENCE_HEIGHT_M: dict[Sex, float] = {"m": 1.741, "f": 1.735}
PAIRED = ("upper_arm", "forearm", "hand", "thigh", "shank", "foot")

# Winter, Fig. 4.1, fractions of body height.
ANKLE_HEIGHT_FRAC = 0.039
SHOULDER_HEIGHT_FRAC = 0.818
SHOULDER_WIDTH_FRAC = 0.259
FOOT_WIDTH_FRAC = 0.055


@dataclass(frozen=True)
class SagittalBody:
    """Lumped sagittal body of one subject. Masses kg, lengths m, inertias kg·m² about each
    link's own CoM for rotation about the medio-lateral axis.

    Heights (``*_m`` of the body link) are measured from the ankle axis along the body; arm
    CoM distances from the link's proximal joint; the grip is the forearm link's distal point.
    ``shoulder_y_m`` is the holding (right) shoulder's lateral offset (it is at −y).
    """

    mass_kg: float
    feet_mass_kg: float
    ankle_height_m: float
    body_mass_kg: float
    body_com_m: float
    body_com_y_m: float
    body_inertia_kgm2: float
    shoulder_m: float
    shoulder_y_m: float
    upper_arm_mass_kg: float
    upper_arm_length_m: float
    upper_arm_com_m: float
    upper_arm_inertia_kgm2: float
    forearm_mass_kg: float
    forearm_length_m: float
    forearm_com_m: float
    forearm_inertia_kgm2: float

    @property
    def mass_above_ankle_kg(self) -> float:
        """Mass carried by the ankles: body link + holding arm [kg]."""
        return self.body_mass_kg + self.upper_arm_mass_kg + self.forearm_mass_kg


def foot_size(height_m: float, sex: Sex) -> tuple[float, float]:
    """Foot length (heel → toe tip, de Leva length / reference height) and width (Winter
    0.055 H) [m] for a subject of ``height_m``."""
    length = DELEVA[sex]["foot"].length_ref_m / REFERENCE_HEIGHT_M[sex] * height_m
    return length, FOOT_WIDTH_FRAC * height_m


def _lump(parts: list[tuple[float, float, float]]) -> tuple[float, float, float]:
    """Combine (mass, position along the line, own inertia) → (mass, CoM, inertia about it)."""
    mass = sum(m for m, _, _ in parts)
    com = sum(m * z for m, z, _ in parts) / mass
    inertia = sum(i + m * (z - com) ** 2 for m, z, i in parts)
    return mass, com, inertia


def sagittal_body(mass_kg: float, height_m: float, sex: Sex) -> SagittalBody:
    """Scale de Leva's table to ``mass_kg`` and ``height_m`` and lump it (module docstring).

    Masses are renormalised so the segments sum exactly to ``mass_kg``; lengths scale with
    height / reference height. The segment stack from the ankle up: shank, thigh, trunk; the head
    hangs down from the vertex (H − ankle height); the free arm hangs from the shoulder.
    """
    table = DELEVA[sex]
    total_frac = sum(s.mass_frac * (2 if n in PAIRED else 1) for n, s in table.items())
    scale = height_m / REFERENCE_HEIGHT_M[sex]

    def mass(name: str) -> float:
        return table[name].mass_frac / total_frac * mass_kg

    def length(name: str) -> float:
        return table[name].length_ref_m * scale

    def own_inertia(name: str) -> float:
        return mass(name) * (table[name].gyration_frac * length(name)) ** 2

    def part(name: str, proximal_m: float, downward: bool) -> tuple[float, float, float]:
        offset = table[name].com_frac * length(name)
        z = proximal_m - offset if downward else proximal_m + offset
        return mass(name), z, own_inertia(name)

    ankle_h = ANKLE_HEIGHT_FRAC * height_m
    knee = length("shank")
    hip = knee + length("thigh")
    suprasternale = hip + length("trunk")
    vertex = height_m - ankle_h
    shoulder = SHOULDER_HEIGHT_FRAC * height_m - ankle_h
    elbow = shoulder - length("upper_arm")
    wrist = elbow - length("forearm")
    legs = [part("shank", knee, True), part("thigh", hip, True)]
    free_arm = [
        part("upper_arm", shoulder, True),
        part("forearm", elbow, True),
        part("hand", wrist, True),
    ]
    parts = [
        *[(2 * m, z, 2 * i) for m, z, i in legs],
        part("trunk", suprasternale, True),
        part("head", vertex, True),
        *free_arm,
    ]
    body_m, body_com, body_i = _lump(parts)
    shoulder_y = 0.5 * SHOULDER_WIDTH_FRAC * height_m
    free_arm_m = sum(m for m, _, _ in free_arm)

    grip = length("forearm") + table["hand"].com_frac * length("hand")
    fore_m, fore_com, fore_i = _lump(
        [
            (
                mass("forearm"),
                table["forearm"].com_frac * length("forearm"),
                own_inertia("forearm"),
            ),
            (mass("hand"), grip, own_inertia("hand")),
        ]
    )
    return SagittalBody(
        mass_kg=mass_kg,
        feet_mass_kg=2 * mass("foot"),
        ankle_height_m=ankle_h,
        body_mass_kg=body_m,
        body_com_m=body_com,
        body_com_y_m=free_arm_m * shoulder_y / body_m,
        body_inertia_kgm2=body_i,
        shoulder_m=shoulder,
        shoulder_y_m=shoulder_y,
        upper_arm_mass_kg=mass("upper_arm"),
        upper_arm_length_m=length("upper_arm"),
        upper_arm_com_m=table["upper_arm"].com_frac * length("upper_arm"),
        upper_arm_inertia_kgm2=own_inertia("upper_arm"),
        forearm_mass_kg=fore_m,
        forearm_length_m=grip,
        forearm_com_m=fore_com,
        forearm_inertia_kgm2=fore_i,
    )
