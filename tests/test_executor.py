"""The executors: a campaign gives the same trials on the local pool and on a Dask
LocalCluster, and a Dask worker killed mid-campaign costs only its tasks (every trial arrives
exactly once, with the result it has without the kill)."""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from click.testing import CliRunner
from distributed import Client, LocalCluster

from balancebot.analysis.report import analyse_logs, write_trials_csv
from balancebot.cli.app import cli
from balancebot.core.errors import UsageError
from balancebot.core.profiles import load_robot
from balancebot.experiment.campaign import CampaignConfig, CampaignOutput, plan_trials, run_campaign
from balancebot.experiment.executor import (
    CPU_BOUND_DASK,
    CPU_BOUND_DASK_ENV,
    DaskCluster,
    Executor,
    LocalPool,
    local_cluster,
    run_ordered,
)

ROBOT = load_robot()
CONFIG = CampaignConfig(subjects=1, trials=3, strategies=("mba",), seed=3, workers=2)


@pytest.fixture(scope="module")
def cluster() -> Iterator[LocalCluster]:
    with local_cluster(2) as local:
        yield local


def _settings() -> dict[str, object]:
    import dask

    return {key: dask.config.get(key) for key in CPU_BOUND_DASK}


def test_the_local_clusters_workers_run_with_the_cpu_bound_settings(cluster: LocalCluster) -> None:
    """The settings reach the spawned workers, and the environment variables the README gives
    for lab workers are what Dask's own parser reads as the same settings."""
    import dask

    with Client(cluster.scheduler_address) as client:
        on_workers = client.run(_settings)
    assert len(on_workers) == 2
    assert all(settings == CPU_BOUND_DASK for settings in on_workers.values())
    from_env = dask.config.collect_env(CPU_BOUND_DASK_ENV)
    with dask.config.set(from_env):
        assert _settings() == CPU_BOUND_DASK


def _campaign(executor: Executor, out: Path, progress=lambda stage, done, total: None):
    output = run_campaign(CONFIG, ROBOT, out, progress, executor=executor)
    write_trials_csv(out / "trials.csv", output.results)
    return output


@pytest.fixture(scope="module")
def local_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, CampaignOutput]:
    out = tmp_path_factory.mktemp("local")
    with LocalPool(2) as pool:
        return out, _campaign(pool, out)


def test_local_pool_and_dask_give_identical_trials(
    local_run: tuple[Path, CampaignOutput], cluster: LocalCluster, tmp_path: Path
) -> None:
    local_out, local = local_run
    with DaskCluster(cluster.scheduler_address) as dask:
        assert dask.workers == 2
        remote = _campaign(dask, tmp_path)
    assert len(local.results) == CONFIG.trials  # one trial per log
    assert analyse_logs(local.logs).results == local.results  # as `balancebot report` finds them
    assert (tmp_path / "trials.csv").read_bytes() == (local_out / "trials.csv").read_bytes()
    assert remote.subjects == local.subjects  # the same calibrated DZ
    names = sorted(p.name for p in (tmp_path / "runs").iterdir())
    assert names == sorted(p.name for p in (local_out / "runs").iterdir())


def _kill_a_worker_in_a_trial(address: str, killed: list[str], stop: threading.Event) -> None:
    """SIGKILL the first worker seen running a trial, half a second into it."""
    with Client(address) as spy:
        while not stop.is_set():
            busy = [
                worker
                for worker, keys in spy.processing().items()
                if any(str(key).startswith("run_trial_job") for key in keys)
            ]
            if busy:
                time.sleep(0.5)
                pid = spy.run(os.getpid, workers=busy[:1])[busy[0]]
                os.kill(pid, signal.SIGKILL)  # its nanny starts a new worker in its place
                killed.append(busy[0])
                return
            time.sleep(0.05)


def test_a_killed_worker_costs_only_its_tasks(
    local_run: tuple[Path, CampaignOutput], cluster: LocalCluster, tmp_path: Path
) -> None:
    killed: list[str] = []
    stop = threading.Event()
    args = (cluster.scheduler_address, killed, stop)
    killer = threading.Thread(target=_kill_a_worker_in_a_trial, args=args, daemon=True)
    killer.start()
    try:
        with DaskCluster(cluster.scheduler_address) as dask:
            output = _campaign(dask, tmp_path)
    finally:
        stop.set()
        killer.join(timeout=30)
    assert killed, "no worker was seen running a trial"
    tasks = plan_trials(CONFIG)
    assert [r.trial for r in output.results] == [t.trial for t in tasks]  # each exactly once
    assert (tmp_path / "trials.csv").read_bytes() == (local_run[0] / "trials.csv").read_bytes()


def test_results_come_back_in_the_order_of_the_items() -> None:
    done: list[tuple[int, int]] = []
    with LocalPool(2) as pool:
        magnitudes = run_ordered(pool, abs, [-3, 2, -1, 0], lambda k, n: done.append((k, n)))
    assert magnitudes == [3, 2, 1, 0]
    assert done == [(1, 4), (2, 4), (3, 4), (4, 4)]


def test_an_unreachable_scheduler_is_one_clear_error() -> None:
    with pytest.raises(UsageError, match="cannot reach the scheduler"):
        DaskCluster("tcp://127.0.0.1:9", timeout_s=1.0)


def test_sweep_runs_on_the_cluster_with_the_same_results(
    cluster: LocalCluster, tmp_path: Path
) -> None:
    args = ["sweep", "--subjects", "1", "--trials", "1", "--set", "strategy.k_p1=1000,2000"]
    here = CliRunner().invoke(cli, [*args, "--out", str(tmp_path / "pool")])
    there = CliRunner().invoke(
        cli, [*args, "--cluster", cluster.scheduler_address, "--out", str(tmp_path / "dask")]
    )
    assert here.exit_code == 0 and there.exit_code == 0, here.output + there.output
    assert "Dask" in there.output
    pool, dask = ((tmp_path / d / "sweep.csv").read_bytes() for d in ("pool", "dask"))
    assert dask == pool


def test_sim_with_an_unreachable_cluster_exits_with_one_line(tmp_path: Path) -> None:
    result = CliRunner().invoke(
        cli, ["sim", "--cluster", "tcp://127.0.0.1:9", "--out", str(tmp_path)]
    )
    assert result.exit_code != 0
    assert isinstance(result.exception, UsageError)
    assert "cannot reach the scheduler" in str(result.exception)
