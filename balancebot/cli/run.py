"""``balancebot run``: on the robot, with ``--dry-run`` against the emulators, with ``--sim`` on
the simulated person. On the robot and in a dry run: profiles → (on the robot) the preflight
checks of ``balancebot check`` → roles → start-up checks →
:func:`balancebot.runtime.session.run_session` → ``log.csv`` and ``meta.json``."""

from __future__ import annotations

import json
from contextlib import nullcontext
from dataclasses import asdict
from pathlib import Path

import click

from balancebot.cli.live import live_view, plant_view
from balancebot.cli.options import (
    default_out,
    out_option,
    robot_option,
    seed_option,
    subject_option,
)
from balancebot.core.errors import DriverError, UsageError
from balancebot.core.interfaces import RobotState
from balancebot.core.outcomes import StopReason
from balancebot.core.profiles import DEFAULT_SUBJECT, load_robot, load_subject
from balancebot.robot.model import URDF_PATH
from balancebot.runtime.hardware import dry_run_roles, hardware_roles, startup_checks, stream_counts
from balancebot.runtime.loop import ControlTick, TickResult
from balancebot.runtime.preflight import Rig, format_table, require_all_passed, run_checks
from balancebot.runtime.realtime import Realtime
from balancebot.runtime.recording import write_json_atomic
from balancebot.runtime.runner import LoopSummary, Observer, Roles
from balancebot.runtime.session import run_session, versions
from balancebot.viz.skeleton_log import SKELETON_COLUMN, SkeletonColumn

#: In a dry run the emulated suit and sensor run in a process of their own on the same machine,
#: which a busy machine can delay by tens of ms: the F/T staleness bound is at least this [s].
#: On the robot the profile's bound (safety.ft_stale_s) applies.
DRY_RUN_FT_STALE_S = 0.2


def run_hardware(
    robot_path: Path,
    subject_path: Path,
    strategy: str,
    duration_s: float,
    out_dir: Path,
    dry_run: bool,
    observe: Observer | None = None,
) -> LoopSummary:
    """One session at the control rate; writes ``out_dir/log.csv`` (with the suit's skeleton,
    :mod:`balancebot.viz.skeleton_log`) and ``out_dir/meta.json``; ``observe`` is called after
    every tick (a live view).

    Refuses to overwrite an earlier run's log. Prints a short end summary and returns it.
    """
    robot, subject = load_robot(robot_path), load_subject(subject_path)
    if not duration_s > 0:
        raise UsageError(f"--duration must be positive, got {duration_s:g} s")
    log_path = Path(out_dir) / "log.csv"
    if log_path.exists():
        raise UsageError(f"{log_path} already exists: choose another --out to keep that run")
    mode = "dry-run" if dry_run else "hardware"
    if dry_run and robot.safety.ft_stale_s < DRY_RUN_FT_STALE_S:
        safety = robot.safety.model_copy(update={"ft_stale_s": DRY_RUN_FT_STALE_S})
        robot = robot.model_copy(update={"safety": safety})
        click.echo(
            f"dry-run: F/T stale bound {DRY_RUN_FT_STALE_S:g} s (the emulators run in this "
            "process; on the robot the profile's bound applies)"
        )
    tick = ControlTick(robot, subject, strategy, URDF_PATH)
    meta = {
        "command": "run",
        "mode": mode,
        "strategy": strategy,
        "duration_s": duration_s,
        "robot_profile": str(robot_path),
        "subject_profile": str(subject_path),
        "robot": robot.model_dump(),
        "subject": subject.model_dump(),
    }
    click.echo(f"{mode}: {strategy} for {duration_s:g} s, subject {subject.id}, log {log_path}")
    if not dry_run:  # the same checks as `balancebot check`, before anything is commanded
        rows = run_checks(Rig(robot))
        require_all_passed(rows)
        click.echo(format_table(rows))
    skeleton = SkeletonColumn()  # the suit's segments in the log, for `balancebot view`

    def observe_all(t: float, result: TickResult, state: RobotState) -> None:
        skeleton.observe(t, result, state)
        if observe is not None:
            observe(t, result, state)

    versions()  # looked up now, not between the start-up checks and the bias (watchdog)
    roles_context = dry_run_roles(robot, subject) if dry_run else hardware_roles(robot)
    with roles_context as roles, Realtime(robot.realtime) as realtime:
        startup_checks(roles, robot)
        rt = realtime.report
        click.echo(f"real time: {rt.scheduler}; memory {rt.memory_locked}; gc {rt.gc}")
        meta["realtime"] = asdict(rt)
        click.echo("start-up checks passed; biasing the F/T sensor: keep the handle unloaded")
        try:
            summary = run_session(
                tick, roles, log_path, meta, duration_s, extra=skeleton.extra,
                extra_columns=(SKELETON_COLUMN,), observe=observe_all,
                between_ticks=realtime.between_ticks,
            )  # fmt: skip
        finally:
            _record_stream_counts(log_path.with_name("meta.json"), roles)
    faults = ", ".join(f"{name} ×{n}" for name, n in summary.faults.items()) or "none"
    click.echo(
        f"{summary.ticks} rows in {summary.duration_s:.1f} s "
        f"({summary.ticks / max(summary.duration_s, 1e-9):.0f} Hz); ended: {summary.reason}; "
        f"faults: {faults}; tick median {summary.tick_us_median:.0f} µs, "
        f"p99 {summary.tick_us_p99:.0f} µs, {summary.overruns} over the period"
    )
    if summary.stop is StopReason.REFUSED:  # the run never started: not a success
        raise DriverError(f"run refused: {summary.reason} (the log of the attempt is kept)")
    return summary


def _record_stream_counts(meta_path: Path, roles: Roles) -> None:
    """Add the streams' health counters (malformed, lost, …) to the finished meta file."""
    if not meta_path.exists():  # the session failed before writing it; that error stands
        return
    record = json.loads(meta_path.read_text(encoding="utf-8"))
    write_json_atomic(meta_path, {**record, "streams": stream_counts(roles)})


@click.command()
@robot_option
@click.option(
    "--strategy",
    type=click.Choice(["transparent", "fsa", "mba", "hwa"]),
    required=True,
    help="Assistance strategy.",
)
@subject_option
@click.option(
    "--duration",
    "duration_s",
    type=click.FloatRange(min=0.0, min_open=True),
    default=60.0,
    show_default=True,
    help="Seconds.",
)
@out_option("run")
@click.option("--sim", "use_sim", is_flag=True, help="The simulated person and robot (PyBullet).")
@click.option("--dry-run", is_flag=True, help="Emulated sensors and a kinematic robot.")
@seed_option
@click.option("--viz", is_flag=True, help="Live 3D view in the browser (meshcat).")
def run(
    robot_path: Path,
    strategy: str,
    subject_path: Path | None,
    duration_s: float,
    out_dir: Path | None,
    use_sim: bool,
    dry_run: bool,
    seed: int,
    viz: bool,
) -> None:
    """Assist a person: the control loop on the robot, or with --sim on the simulated person."""
    if use_sim and dry_run:
        raise click.UsageError("choose one of --sim and --dry-run")
    if subject_path is None:
        if not (use_sim or dry_run):
            raise click.UsageError(
                "--subject is required on the robot: the person's own calibrated profile "
                "(balancebot calibrate writes it)"
            )
        subject_path = DEFAULT_SUBJECT
    out_dir = out_dir or default_out("run")
    robot, subject = load_robot(robot_path), load_subject(subject_path)
    with live_view() if viz else nullcontext() as viewer:
        if not use_sim:
            observe = viewer.callback(subject.mass) if viewer else None
            run_hardware(robot_path, subject_path, strategy, duration_s, out_dir, dry_run, observe)
            return
        from balancebot.experiment.campaign import RepeatingTrials, run_trials, subject_meta
        from balancebot.sim.population import body_gains_person

        meta = subject_meta(
            subject, strategy, seed, mode="sim", robot_profile=robot.model_dump(),
            robot_path=str(robot_path), subject_path=str(subject_path),
        )  # fmt: skip
        summary = run_trials(
            robot, body_gains_person(subject), subject, strategy,
            RepeatingTrials,
            out_dir / "log.csv", meta, seed, duration_s,
            observe=plant_view(viewer),
        )  # fmt: skip
    click.echo(
        f"{summary.ticks} ticks ({summary.duration_s:.1f} s), ended: {summary.reason}; "
        f"faults: {summary.faults or 'none'}; log in {out_dir / 'log.csv'}"
    )
