"""``run --dry-run`` end to end: emulated MVN and Net F/T streams on loopback, the kinematic
stand-in and the real-time clock, through the same start-up checks, session and loop."""

from __future__ import annotations

import json
from contextlib import contextmanager

import numpy as np
import pytest

from balancebot.analysis.runlog import read_run_log
from balancebot.cli import run as run_module
from balancebot.cli.run import DRY_RUN_FT_STALE_S, run_hardware
from balancebot.core.errors import UsageError
from balancebot.core.outcomes import Fault
from balancebot.core.profiles import (
    DEFAULT_ROBOT,
    DEFAULT_SUBJECT,
    load_robot,
    load_subject,
    write_subject,
)
from balancebot.runtime.hardware import dry_run_roles
from balancebot.runtime.recording import LOG_COLUMNS

DURATION_S = 3.0


def test_dry_run_logs_at_the_control_rate_and_ends_at_rest(tmp_path, monkeypatch, capsys):
    used = []

    @contextmanager
    def recording_roles(robot, subject):
        with dry_run_roles(robot, subject) as roles:
            used.append(roles)
            yield roles

    monkeypatch.setattr(run_module, "dry_run_roles", recording_roles)
    out = tmp_path / "run"
    summary = run_hardware(DEFAULT_ROBOT, DEFAULT_SUBJECT, "mba", DURATION_S, out, True)

    log = read_run_log(out / "log.csv", required=LOG_COLUMNS)
    assert len(log) == summary.ticks
    t = log["t"]
    assert t[-1] >= DURATION_S
    assert np.median(np.diff(t)) == pytest.approx(0.002, rel=0.05)  # 500 Hz
    assert summary.ticks >= 0.8 * 500 * DURATION_S
    # the emulated sensor carries no hand force: MBA's pushes are held by the grip check only
    assert summary.reason == "duration" and set(summary.faults) <= {Fault.GRIP}
    registering = log["mode"] == "register"
    assert registering[0] and t[registering][-1] == pytest.approx(1.2, abs=0.05)
    after = ~registering
    assert log["fresh"][after].all()  # the emulated person kept streaming
    # the stand-in's odometry faces the person: the fit finds the MVN world turned by π
    assert np.abs(np.cos(log["reg_yaw"][after]) + 1.0).max() < 1e-3
    assert np.nanmax(log["reg_residual"][after]) < 0.005
    assert log["mode"][-1] == "stop"
    assert (log["dz_state"] == 2).any()  # the lean left the DZ: MBA was exercised
    assert np.isfinite(log["cop_x"]).all() and np.isfinite(log["f_x"]).all()
    assert np.abs(log["f_z"]).max() < 1.0  # the handle's weight is compensated

    meta = json.loads((out / "meta.json").read_text())
    assert meta["mode"] == "dry-run" and meta["status"] == "finished"
    assert load_robot().safety.ft_stale_s < DRY_RUN_FT_STALE_S  # relaxed for the emulators
    assert meta["robot"]["safety"]["ft_stale_s"] == DRY_RUN_FT_STALE_S
    assert meta["summary"]["ticks"] == summary.ticks
    assert meta["streams"]["mocap"]["delivered"] > 0
    assert meta["streams"]["wrench"]["received"] > 0

    (roles,) = used
    assert roles.robot.stopped
    np.testing.assert_array_equal(roles.robot.qd, np.zeros(9))
    printed = capsys.readouterr().out
    assert f"{summary.ticks} rows" in printed and "ended: duration" in printed


def test_an_earlier_run_is_never_overwritten(tmp_path):
    (tmp_path / "log.csv").write_text("t\n")
    with pytest.raises(UsageError, match="already exists"):
        run_hardware(DEFAULT_ROBOT, DEFAULT_SUBJECT, "fsa", 1.0, tmp_path, dry_run=True)


def test_a_subject_without_a_deadband_zone_is_refused(tmp_path):
    subject = load_subject(DEFAULT_SUBJECT).model_copy(update={"dz": None})
    path = write_subject(subject, tmp_path / "nodz.toml")
    with pytest.raises(UsageError, match="calibrate"):
        run_hardware(DEFAULT_ROBOT, path, "fsa", 1.0, tmp_path / "run", dry_run=True)


def test_an_unknown_strategy_is_refused(tmp_path):
    with pytest.raises(UsageError, match="unknown strategy 'abc'"):
        run_hardware(DEFAULT_ROBOT, DEFAULT_SUBJECT, "abc", 1.0, tmp_path / "run", dry_run=True)


def test_a_refused_registration_exits_non_zero_with_the_reason(tmp_path, monkeypatch, capsys):
    """The loop refuses to run on a bad fit: `run` says so in one line and does not succeed.
    The start-up motion (±2 cm) cannot reach a 9 cm spread, so the fit is refused."""
    from balancebot.cli.app import main

    robot = tmp_path / "robot.toml"
    robot.write_text("[registration]\nmin_spread_m = 0.09\n")
    args = ["run", "--dry-run", "--strategy", "fsa", "--duration", "3", "--robot", str(robot)]
    monkeypatch.setattr("sys.argv", ["balancebot", *args, "--out", str(tmp_path)])
    with pytest.raises(SystemExit) as end:
        main()
    assert end.value.code == 2
    err = capsys.readouterr().err
    assert "error: run refused: registration: the handle moved" in err
    assert "below registration.min_spread_m = 9.00 cm" in err
    assert "Traceback" not in err
    assert (tmp_path / "log.csv").exists()  # the attempt's log is kept
