"""The study's performance indices per trial (Ruiz-Ruiz et al. 2022).

- ``dt_out_s``: time the CoP stays outside the DZ, exit → re-entry (None for a failed trial);
- ``dmax_cm``: the largest distance of the CoP beyond the DZ border (``dist_out``, m → cm);
- ``fmax_x_pct``, ``fmax_z_pct``: the largest |human force| on the handle along x and along z
  during the out period, in % of the subject's body weight m·g.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from balancebot.analysis.runlog import RunLogData
from balancebot.analysis.trials import Direction, Trial
from balancebot.core.physics import GRAVITY_M_S2

INDEX_NAMES: tuple[str, ...] = ("dt_out_s", "dmax_cm", "fmax_x_pct", "fmax_z_pct")
INDEX_LABELS: dict[str, str] = {
    "dt_out_s": "Δt_out [s]",
    "dmax_cm": "D_max [cm]",
    "fmax_x_pct": "F_max,X [% BW]",
    "fmax_z_pct": "F_max,Z [% BW]",
}


@dataclass(frozen=True)
class SubjectInfo:
    """Who was assisted: id, sex ("f" | "m"), body mass [kg], height [m]."""

    subject: str
    sex: str
    mass_kg: float
    height_m: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.mass_kg) and self.mass_kg > 0):
            raise ValueError(f"subject {self.subject!r}: body mass must be > 0 kg")


@dataclass(frozen=True)
class TrialResult:
    """One trial's outcome and indices; an index is None where it is undefined."""

    subject: str
    sex: str
    mass_kg: float
    height_m: float
    strategy: str
    direction: Direction
    trial: int
    success: bool
    dt_out_s: float | None
    dmax_cm: float | None
    fmax_x_pct: float | None
    fmax_z_pct: float | None


def dmax_cm(log: RunLogData, trial: Trial) -> float | None:
    """Deepest excursion beyond the border [cm]; 0 when the CoP never got past it."""
    dist = log["dist_out"][trial.rows]
    finite = dist[np.isfinite(dist)]
    return 100.0 * max(float(np.max(finite)), 0.0) if finite.size else None


def fmax_pct(log: RunLogData, trial: Trial, column: str, mass_kg: float) -> float | None:
    """Largest |force| in ``column`` over the out period, in % of body weight."""
    force = log[column][trial.rows]
    finite = force[np.isfinite(force)]
    if not finite.size:
        return None
    return 100.0 * float(np.max(np.abs(finite))) / (mass_kg * GRAVITY_M_S2)


def trial_result(
    log: RunLogData, trial: Trial, subject: SubjectInfo, strategy: str, number: int
) -> TrialResult:
    """The indices of ``trial`` in ``log`` as a :class:`TrialResult` numbered ``number``."""
    return TrialResult(
        subject=subject.subject,
        sex=subject.sex,
        mass_kg=subject.mass_kg,
        height_m=subject.height_m,
        strategy=strategy,
        direction=trial.direction,
        trial=number,
        success=trial.success,
        dt_out_s=trial.dt_out_s,
        dmax_cm=dmax_cm(log, trial),
        fmax_x_pct=fmax_pct(log, trial, "f_x", subject.mass_kg),
        fmax_z_pct=fmax_pct(log, trial, "f_z", subject.mass_kg),
    )
