"""Benchmarks: the control tick against the 500 Hz budget, the simulation's real-time factor,
and a campaign's throughput on 1 and 2 workers (local pool and Dask).

Figures are printed as ratios against a budget measured in the same run, because the machines
these run on are shared and noisy.
"""

from __future__ import annotations

import contextlib
import math
import os
import statistics
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from balancebot.balance.registration import IDENTITY
from balancebot.control.wholebody import WholeBody
from balancebot.control.wrench import unloaded_reading_S
from balancebot.core.interfaces import HumanSample, WrenchReading
from balancebot.core.profiles import RobotProfile, SubjectProfile
from balancebot.experiment.campaign import (
    CampaignConfig,
    RepeatingTrials,
    calibrate,
    plan_trials,
    population,
    run_trial_job,
    run_trials,
    subject_meta,
)
from balancebot.experiment.cohort import calibrated_profiles, drawn_people, trial_jobs
from balancebot.experiment.executor import (
    DaskCluster,
    Executor,
    InProcess,
    LocalPool,
    local_cluster,
    run_ordered,
)
from balancebot.robot.model import URDF_PATH, base_q_for_handle
from balancebot.runtime.kinematic_robot import KinematicRobot
from balancebot.runtime.loop import ControlTick

BLOCKS = 5  # the ticks are also summarised in this many consecutive blocks


@dataclass(frozen=True)
class TickBench:
    """Control-tick times [µs] over ``ticks`` ticks; ``block_medians_us`` = the median of each
    of BLOCKS consecutive blocks, whose spread shows how much the machine's load moved."""

    ticks: int
    median_us: float
    p99_us: float
    budget_us: float
    block_medians_us: tuple[float, ...]

    def as_json(self) -> dict:
        return {
            "tick_us": {"median": self.median_us, "p99": self.p99_us},
            "budget_us": self.budget_us,
            "median_share": self.median_us / self.budget_us,
            "p99_share": self.p99_us / self.budget_us,
            "block_medians_us": list(self.block_medians_us),
            "ticks": self.ticks,
        }


def synthetic_sample(t: float, counter: int) -> HumanSample:
    """A standing person swaying forward and backward out of the demo DZ at 0.25 Hz, W frame."""
    com_x = 0.03 + 0.08 * np.sin(2 * np.pi * 0.25 * t)
    com_vx = 0.08 * 2 * np.pi * 0.25 * np.cos(2 * np.pi * 0.25 * t)
    feet = []
    for y in (0.1, -0.1):
        T = np.eye(4)
        T[:3, 3] = (0.0, y, 0.08)
        feet.append(T)
    return HumanSample(
        t=t,
        counter=counter,
        com_W=np.array([com_x, 0.0, 0.95]),
        T_W_foot_left=feet[0],
        T_W_foot_right=feet[1],
        com_vel_W=np.array([com_vx, 0.0, 0.0]),
        elbow_rad=1.5,
    )


def bench_tick(
    robot: RobotProfile, subject: SubjectProfile, strategy: str, ticks: int
) -> TickBench:
    """Time ``ControlTick.step`` on a synthetic human stream with a kinematic robot."""
    dt = robot.control.dt
    tick = ControlTick(robot, subject, strategy, URDF_PATH, T_W_M=IDENTITY)  # one frame
    wb = WholeBody(URDF_PATH, robot)  # the sensor's own kinematics: the tick's are not pre-warmed
    arm_q = np.array(robot.ik.preferred_arm_q)
    q0 = np.r_[base_q_for_handle(np.array([0.3, -0.18]), arm_q), arm_q]
    sim_robot = KinematicRobot(q0, dt, wb.q_min, wb.q_max)

    def reading(t: float, k: int) -> WrenchReading:
        """The handle's weight plus an 8 N, 0.5 Hz push along x_W at the sensor origin."""
        _, T_W_S = wb.fk(sim_robot.q)
        R_W_S = T_W_S[:3, :3]
        push_S = R_W_S.T @ np.array([8.0 * np.sin(2 * np.pi * 0.5 * t), 0.0, 0.0])
        wrench_S = unloaded_reading_S(R_W_S, robot.wrench) + np.r_[push_S, 0.0, 0.0, 0.0]
        return WrenchReading(t=t, counter=k, wrench_S=wrench_S)

    rest = [reading(0.0, k) for k in range(robot.wrench.bias_samples)]  # sin(0) = 0: unloaded
    tick.start(sim_robot.read(), rest, 0.0)
    times_us = np.empty(ticks)
    counter = 0
    for k in range(ticks):
        t = k * dt
        sample = None
        if k % 2 == 0:  # mocap at 250 Hz, F/T at 500 Hz
            counter += 1
            sample = synthetic_sample(t, counter)
        r = reading(t, k)
        state = sim_robot.read()
        t0 = time.perf_counter_ns()
        result = tick.step(sample, r, state, t)
        times_us[k] = (time.perf_counter_ns() - t0) / 1e3
        sim_robot.command(result.qdot)
    return TickBench(
        ticks=ticks,
        median_us=float(np.median(times_us)),
        p99_us=float(np.percentile(times_us, 99)),
        budget_us=dt * 1e6,
        block_medians_us=tuple(float(np.median(b)) for b in np.array_split(times_us, BLOCKS)),
    )


def _import_the_simulation(_: int) -> int:
    """A warm-up task: the worker imports the simulation before the clock starts."""
    import balancebot.experiment.campaign  # noqa: F401

    return os.getpid()


def _tasks_per_s(executor: Executor, fn: Callable[[Any], object], items: Sequence[Any]) -> float:
    """Rate [tasks/s] of ``fn`` over ``items`` on ``executor``, its workers warmed up first."""
    run_ordered(executor, _import_the_simulation, range(2 * executor.workers))
    t0 = time.perf_counter()
    run_ordered(executor, fn, items)
    return len(items) / (time.perf_counter() - t0)


REFERENCE_TASKS = 8
REFERENCE_ITERATIONS = 2_000_000  # about 0.1 s of pure Python per task


def reference_task(n: int) -> int:
    """CPU-bound pure Python without memory traffic or I/O: the machine's own 1 → 2 process
    scaling, against which the campaign's is read."""
    total = 0
    for i in range(n):
        total += i & 7
    return total


def _round_ratios(numerators: Sequence[float], denominators: Sequence[float]) -> list[float]:
    """Each round's ratio of two rates measured in that round: a ratio of rates measured
    minutes apart would carry the machine's drift, one measured in the same round cancels
    most of it."""
    return [n / d for n, d in zip(numerators, denominators, strict=True)]


@contextlib.contextmanager
def _local_dask() -> Iterator[Executor]:
    """:func:`~balancebot.experiment.executor.local_cluster` of 2 workers, connected. Started
    anew for each of the bench's Dask rounds: idle, a cluster still takes some of a core
    (heartbeats, system monitors), which would slow the pool's rounds and not its own."""
    with local_cluster(2) as local, DaskCluster(local.scheduler_address) as dask:
        yield dask


def bench_campaign(robot: RobotProfile, trials: int, strategy: str, rounds: int) -> dict:
    """Throughput [trials/s] of the same campaign trials (two virtual subjects, calibrated
    here first) on 1 and on 2 local processes and on a Dask LocalCluster of 2 one-thread
    worker processes, which take turns ``rounds`` times (each round in a rotated order), their
    workers started and warmed up before the clock starts, and the LocalCluster running only
    for its own rounds.

    ``scaling`` = the median over the rounds of the round's 2-process rate / 1-process rate
    (goal ≥ 1.8), ``efficiency`` = scaling / 2, ``dask_vs_pool`` = the same for the
    LocalCluster's rate / the 2-process pool's (goal ≥ 0.9), ``machine_scaling`` = the same as
    ``scaling`` for :func:`reference_task`, timed on the same pools in each round; each
    round's ratios are in the ``*_rounds`` lists, and ``trials_per_s_*`` are the median rates.
    The pools' processes are forked before the LocalCluster starts: a Dask nanny writes its
    pre-spawn environment (``MALLOC_TRIM_THRESHOLD_``, ``OMP_NUM_THREADS`` …) into the
    environment of the process that starts it (``distributed/nanny.py``), which processes
    forked later would inherit."""
    if rounds < 1:
        raise ValueError(f"rounds must be at least 1, not {rounds}")
    config = CampaignConfig(subjects=2, trials=math.ceil(trials / 2), strategies=(strategy,))
    people = drawn_people(config)
    profiles = calibrated_profiles(
        people, [people.persons], robot, config.seed, InProcess(), lambda *_: None
    )[0]
    jobs = trial_jobs(plan_trials(config), robot, people.persons, profiles)[:trials]
    reference = [REFERENCE_ITERATIONS] * REFERENCE_TASKS
    rates: dict[str, list[float]] = {"one": [], "two": [], "dask": []}
    reference_rates: dict[str, list[float]] = {"one": [], "two": []}
    with LocalPool(1) as one, LocalPool(2) as two:
        pools = {"one": one, "two": two}
        for pool in pools.values():
            run_ordered(pool, _import_the_simulation, range(2 * pool.workers))  # forked now
        order = ("one", "two", "dask")
        for r in range(rounds):
            for name in order[r % 3 :] + order[: r % 3]:
                started = _local_dask() if name == "dask" else contextlib.nullcontext(pools[name])
                with started as executor:
                    rates[name].append(_tasks_per_s(executor, run_trial_job, jobs))
            for name, pool in pools.items():
                reference_rates[name].append(_tasks_per_s(pool, reference_task, reference))
    scaling = _round_ratios(rates["two"], rates["one"])
    on_dask = _round_ratios(rates["dask"], rates["two"])
    machine = _round_ratios(reference_rates["two"], reference_rates["one"])
    return {
        "campaign_trials": len(jobs),
        "rounds": rounds,
        "trials_per_s_1": statistics.median(rates["one"]),
        "trials_per_s_2": statistics.median(rates["two"]),
        "dask_trials_per_s_2": statistics.median(rates["dask"]),
        "scaling": statistics.median(scaling),
        "scaling_rounds": scaling,
        "efficiency": statistics.median(scaling) / 2,
        "machine_scaling": statistics.median(machine),
        "machine_scaling_rounds": machine,
        "dask_vs_pool": statistics.median(on_dask),
        "dask_vs_pool_rounds": on_dask,
        "goal_scaling": 1.8,
        "goal_dask_vs_pool": 0.9,
    }


def bench_sim(robot: RobotProfile, sim_s: float = 12.0, strategy: str = "mba") -> dict:
    """Real-time factor of one worker: a forward trial of the first virtual subject."""
    config = CampaignConfig(subjects=1, trials=1, strategies=(strategy,))
    vs = population(config)[0]
    subject = calibrate(vs, robot, seed=1)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        summary = run_trials(
            robot, vs.person, subject, strategy,
            RepeatingTrials,
            Path(tmp) / "log.csv", subject_meta(subject, strategy, 1), seed=1, duration_s=sim_s,
        )  # fmt: skip
        wall_s = time.perf_counter() - t0
    simulated_s = summary.ticks * robot.control.dt
    return {
        "sim_rtf": simulated_s / wall_s,
        "sim_s": simulated_s,
        "wall_s": wall_s,
        "tick_us": 1e6 * wall_s / max(summary.ticks, 1),
        "control_tick_us_median": summary.tick_us_median,
        "goal_rtf": 10.0,
    }
