"""`balancebot bench`: the JSON the issue asks for, from a short real run of each benchmark."""

from __future__ import annotations

import json
import statistics
import subprocess

from click.testing import CliRunner

from balancebot.cli.app import cli
from balancebot.experiment.sigkill import balancebot_command


def _bench_json(*args: str) -> dict:
    result = CliRunner().invoke(cli, ["bench", *args, "--json"])
    assert result.exit_code == 0, result.output
    return json.loads(result.output.strip().splitlines()[-1])


def test_tick_bench_reports_median_and_p99_against_the_budget() -> None:
    out = _bench_json("--ticks", "400")
    tick = out["tick_us"]
    assert 0.0 < tick["median"] <= tick["p99"]
    assert out["budget_us"] == 2000.0  # 500 Hz
    assert out["median_share"] == tick["median"] / 2000.0
    assert out["ticks"] == 400 and len(out["block_medians_us"]) == 5
    assert min(out["block_medians_us"]) <= tick["p99"]


def test_sim_bench_reports_the_real_time_factor() -> None:
    out = _bench_json("--sim", "--sim-seconds", "0.5", "--campaign-trials", "0")
    assert out["sim_s"] >= 0.5
    assert out["sim_rtf"] == out["sim_s"] / out["wall_s"] > 0.0


def test_the_console_carries_only_our_output_and_the_throughput() -> None:
    """PyBullet's C banner and connect messages, and Dask's logs, stay off stdout and stderr
    (a real process: the C code writes to the file descriptors, which CliRunner does not
    capture); the campaign throughput figures are ratios of rates measured in the run."""
    args = ["bench", "--sim", "--sim-seconds", "0.2", "--campaign-trials", "2", "--rounds", "2"]
    args.append("--json")
    done = subprocess.run(balancebot_command(*args), capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""
    out = json.loads(done.stdout)
    assert out["sim_s"] >= 0.2 and out["campaign_trials"] == 2
    assert out["rounds"] == 2
    for figure in ("scaling", "dask_vs_pool", "machine_scaling"):  # medians of paired rounds
        rounds = out[f"{figure}_rounds"]
        assert len(rounds) == 2 and out[figure] == statistics.median(rounds) > 0.0
    assert out["efficiency"] == out["scaling"] / 2
