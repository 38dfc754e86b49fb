"""``balancebot bench``: the control tick against its budget, or the simulation's speed."""

from __future__ import annotations

import json
from pathlib import Path

import click

from balancebot.cli.options import (
    robot_option,
    subject_option,
)
from balancebot.core.profiles import DEFAULT_SUBJECT, load_robot, load_subject


def _spread(values: list[float]) -> str:
    """``min–max`` of the rounds' ratios."""
    return f"{min(values):.2f}–{max(values):.2f}"


@click.command()
@robot_option
@subject_option
@click.option("--strategy", default="mba", show_default=True, help="Strategy to time.")
@click.option("--ticks", default=20000, show_default=True, help="Control ticks to time.")
@click.option("--sim", "sim_bench", is_flag=True, help="Time the simulation (real-time factor).")
@click.option(
    "--sim-seconds",
    default=12.0,
    show_default=True,
    type=click.FloatRange(min=0.1),
    help="Simulated time for --sim.",
)
@click.option(
    "--campaign-trials",
    default=8,
    show_default=True,
    type=click.IntRange(min=0),
    help="Trials of the campaign throughput bench of --sim (1 and 2 workers, Dask); 0: skip.",
)
@click.option(
    "--rounds",
    default=3,
    show_default=True,
    type=click.IntRange(min=1),
    help="Turns the 1-process, 2-process and Dask executors take in the throughput bench.",
)
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def bench(
    robot_path: Path,
    subject_path: Path | None,
    strategy: str,
    ticks: int,
    sim_bench: bool,
    sim_seconds: float,
    campaign_trials: int,
    rounds: int,
    as_json: bool,
) -> None:
    """Time the control tick (or the simulation) against its budget."""
    from balancebot.experiment.bench import bench_tick

    robot, subject = load_robot(robot_path), load_subject(subject_path or DEFAULT_SUBJECT)
    if sim_bench:
        from balancebot.experiment.bench import bench_sim

        result = bench_sim(robot, sim_s=sim_seconds, strategy=strategy)
        if campaign_trials:
            from balancebot.experiment.bench import bench_campaign

            result |= bench_campaign(robot, campaign_trials, strategy, rounds)
        if as_json:
            click.echo(json.dumps(result))
            return
        click.echo(
            f"simulation: real-time factor {result['sim_rtf']:.1f} "
            f"({result['sim_rtf'] / 10:.2f} × the goal of 10) over "
            f"{result['sim_s']:.0f} s simulated, {result['tick_us']:.0f} µs per control tick"
        )
        if campaign_trials:
            click.echo(
                f"campaign ({result['campaign_trials']} {strategy} trials, medians of "
                f"{rounds} rounds): "
                f"{result['trials_per_s_1']:.2f} trials/s on 1 process, "
                f"{result['trials_per_s_2']:.2f} on 2 = {result['scaling']:.2f}× "
                f"(efficiency {100 * result['efficiency']:.0f} %, goal ≥ 1.8×; the machine gives "
                f"pure Python {result['machine_scaling']:.2f}×); Dask LocalCluster "
                f"of 2 workers {result['dask_trials_per_s_2']:.2f} trials/s = "
                f"{100 * result['dask_vs_pool']:.0f} % of the pool's (goal ≥ 90 %); rounds: "
                f"scaling {_spread(result['scaling_rounds'])}, machine "
                f"{_spread(result['machine_scaling_rounds'])}, Dask / pool "
                f"{_spread(result['dask_vs_pool_rounds'])}"
            )
        return
    tick = bench_tick(robot, subject, strategy, ticks)
    if as_json:
        click.echo(json.dumps(tick.as_json()))
    else:
        blocks = tick.block_medians_us
        click.echo(
            f"control tick ({strategy}, {tick.ticks} ticks): "
            f"median {tick.median_us:.1f} µs = {100 * tick.median_us / tick.budget_us:.1f} % "
            f"of the {tick.budget_us:.0f} µs budget, "
            f"p99 {tick.p99_us:.1f} µs = {100 * tick.p99_us / tick.budget_us:.1f} %; "
            f"medians of {len(blocks)} blocks {min(blocks):.1f}–{max(blocks):.1f} µs"
        )
