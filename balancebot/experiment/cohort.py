"""The people a sweep or a tuning run simulates, and their calibration.

Either the campaign's virtual cohort (drawn from the seed; each person calibrated for their
DZ) or one real subject's calibrated profile (``--subject FILE``: their body and DZ, the
person's parameters from their body as ``run --sim`` makes them). Every grid point and every
evaluation runs the same people through the same trial plan (the same seeds): common random
numbers, so that a difference between points is the parameters' doing.

A person whose parameters a sweep changes is calibrated again (their voluntary oscillations
change); the robot's gains do not enter the calibration, which is done, as in the lab, once
per person before the gains are tried (with the robot profile the run starts from).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from balancebot.core.errors import UsageError
from balancebot.core.profiles import RobotProfile, SubjectProfile
from balancebot.experiment.campaign import (
    CampaignConfig,
    TrialJob,
    TrialTask,
    calibrate_subjects,
    population,
)
from balancebot.experiment.executor import Executor
from balancebot.sim.person_params import PersonParams
from balancebot.sim.population import VirtualSubject, body_gains_person

Progress = Callable[[str, int, int], None]


@dataclass(frozen=True)
class People:
    """Their parameters, their profiles and, for a virtual cohort, the virtual subjects
    (whose profiles have no DZ yet); ``virtual`` is None for one subject's own profile."""

    persons: tuple[PersonParams, ...]
    profiles: tuple[SubjectProfile, ...]
    virtual: tuple[VirtualSubject, ...] | None = None


def drawn_people(config: CampaignConfig) -> People:
    cohort = population(config)
    return People(
        tuple(vs.person for vs in cohort), tuple(vs.profile for vs in cohort), tuple(cohort)
    )


def subject_people(subject: SubjectProfile) -> People:
    if subject.dz is None:
        raise UsageError(f"subject {subject.id!r} has no [dz]: calibrate them first")
    return People((body_gains_person(subject),), (subject,))


def calibrated_profiles(
    people: People,
    variants: Sequence[Sequence[PersonParams]],
    robot: RobotProfile,
    seed: int,
    executor: Executor,
    progress: Progress,
) -> list[tuple[SubjectProfile, ...]]:
    """Per variant (a person list, one per subject), the subjects' calibrated profiles; each
    distinct person is calibrated once. One subject's own profile is used as it is."""
    if people.virtual is None:
        return [people.profiles for _ in variants]
    distinct: dict[tuple[int, str], int] = {}
    work: list[tuple[int, VirtualSubject]] = []
    for persons in variants:
        for i, person in enumerate(persons):
            key = (i, repr(person))
            if key not in distinct:
                distinct[key] = len(work)
                work.append((i, dataclasses.replace(people.virtual[i], person=person)))
    done = calibrate_subjects(work, robot, seed, executor, progress)
    return [
        tuple(done[distinct[i, repr(person)]] for i, person in enumerate(persons))
        for persons in variants
    ]


def trial_jobs(
    tasks: Sequence[TrialTask],
    robot: RobotProfile,
    persons: Sequence[PersonParams],
    profiles: Sequence[SubjectProfile],
) -> list[TrialJob]:
    """The plan's trials for these people and this robot, without their logs."""
    return [
        TrialJob(t, robot, persons[t.subject_index], profiles[t.subject_index], keep_log=False)
        for t in tasks
    ]
