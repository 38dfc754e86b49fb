"""``balancebot check``: one row per device, against the emulators with each fault injected."""

from __future__ import annotations

import dataclasses

import pytest
import tomli_w
from test_bad_input import cli  # the console entry point: exit status, text, no traceback

from balancebot.core.errors import DriverError
from balancebot.core.profiles import load_robot
from balancebot.runtime.dry_run_rig import dry_run_rig
from balancebot.runtime.preflight import (
    CHECKS,
    CheckRow,
    format_table,
    require_all_passed,
    run_checks,
)

ROBOT = load_robot()
LISTEN_S = 0.3


def rows_of(robot=ROBOT, listen_s=LISTEN_S, **faults) -> dict[str, CheckRow]:
    with dry_run_rig(robot, listen_s=listen_s, **faults) as rig:
        rows = run_checks(rig)
    return dict(zip((name for name, _ in CHECKS), rows, strict=True))


def failed(rows: dict[str, CheckRow], device: str) -> CheckRow:
    """The device's row, which must have failed (the others are the healthy test's business:
    on a loaded machine a 0.3 s rate measurement of another stream can fall short)."""
    assert not rows[device].passed, format_table(list(rows.values()))
    return rows[device]


def test_every_device_passes_against_the_healthy_emulators():
    rows = rows_of(listen_s=1.0)  # a rate over 1 s: the emulators are threads of a busy process
    assert all(row.passed for row in rows.values()), format_table(list(rows.values()))
    assert rows["mocap"].found.startswith("up +z, positions in m")
    assert rows["mocap"].expected_hz == 240.0 and rows["mocap"].measured_hz > 192.0
    assert "1e+06 counts/N, 1e+06 counts/N·m" in rows["F/T"].found
    assert rows["arm"].found == "watchdog armed at 5 Hz"  # dry run: relaxed, see the module
    assert rows["arm"].version.startswith("URSoftware 5.11.1")
    assert rows["arm"].measured_hz == pytest.approx(500.0)
    assert "/robot/robotnik_base_control/cmd_vel subscribed" in rows["base"].found
    assert rows["registration"].detail == "hand +0.0 cm from the handle's height"
    assert rows["real time"].found.startswith(("SCHED_FIFO 80", "normal: SCHED_FIFO 80 refused"))


def test_a_hand_away_from_the_handle_fails_the_registration_row():
    """The suit's hand 40 cm below the handle: nobody holds it, nothing to register."""
    row = failed(rows_of(listen_s=0.5, hand_drop_m=0.4), "registration")
    assert "from the handle's height" in row.detail and "drivers.xsens.hand" in row.fix


def test_y_up_mocap_fails_its_row_and_says_which_setting():
    row = failed(rows_of(xsens={"up": "y"}), "mocap")
    assert row.device.startswith("mocap") and row.found.startswith("up +y")
    assert "Z-up" in row.fix


def test_a_pre_2018_mvn_header_passes_and_is_reported():
    rows = rows_of(xsens={"legacy_header": True})
    assert rows["mocap"].passed and rows["mocap"].version == "pre-2018 header"


def test_centimetre_mvn_positions_pass_and_are_reported():
    rows = rows_of(xsens={"units": "cm"})
    assert rows["mocap"].passed and "positions in cm (scaled)" in rows["mocap"].found


def test_other_ft_counts_fail_naming_both_values():
    row = failed(rows_of(netft={"counts_per_torque": 1.0e9}), "F/T")
    assert row.device.startswith("F/T") and "1e+09 counts/N·m" in row.found
    assert "counts_per_torque = 1e+06" in row.fix


def test_ft_box_in_other_units_with_the_profile_not_matching_fails():
    """A box set to N·mm whose calibration states 1e6 counts per N·mm is 1e9 per N·m."""
    row = failed(rows_of(netft={"counts_per_torque": 1.0e9, "units": ("N", "Nmm")}), "F/T")
    assert "box units N, Nmm" in row.found


def test_an_old_controller_fails_the_flange_wrench_row():
    robot = ROBOT.model_copy(update={"drivers": ROBOT.drivers.model_copy(update={"wrench": "ur"})})
    row = failed(rows_of(robot, rtde={"polyscope": "5.8.0"}), "F/T")
    assert row.device == "F/T" and "PolyScope 5.9" in row.fix and "5.8.0" in row.fix


def test_the_flange_wrench_row_passes_on_polyscope_5_9():
    robot = ROBOT.model_copy(update={"drivers": ROBOT.drivers.model_copy(update={"wrench": "ur"})})
    rows = rows_of(robot, rtde={"polyscope": "5.9.0"})
    assert rows["F/T"].passed and rows["F/T"].device.startswith("F/T (UR flange sensor")


def test_a_missing_topic_fails_the_base_row_naming_the_nearest():
    topics = ("/summit_xl/robotnik_base_control/odom", "/rosout")
    row = failed(rows_of(rosbridge={"topics": topics}), "base")
    assert row.device == "base"
    assert "nearest existing: /summit_xl/robotnik_base_control/odom" in row.fix


@pytest.mark.parametrize("device", ["mocap", "F/T", "arm", "base"])
def test_a_silent_device_fails_its_row(device):
    row = failed(rows_of(silent=frozenset({device})), device)
    assert row.fix


def test_a_loopback_bind_on_the_robot_fails_without_listening():
    robot = ROBOT.model_copy(
        update={
            "drivers": ROBOT.drivers.model_copy(
                update={"xsens": ROBOT.drivers.xsens.model_copy(update={"host": "127.0.0.1"})}
            )
        }
    )
    (name, check) = CHECKS[0]
    from balancebot.runtime.preflight import Rig

    row = check(Rig(robot, listen_s=LISTEN_S))
    assert not row.passed and "loopback" in row.detail and "drivers.xsens.host" in row.fix


def test_rows_are_frozen_records_and_failures_raise_with_the_table():
    row = CheckRow("arm", False, fix="do this")
    with pytest.raises(dataclasses.FrozenInstanceError):
        row.passed = True  # type: ignore[misc]
    with pytest.raises(DriverError, match="1 of 2 devices failed(.|\n)*- arm: do this"):
        require_all_passed([CheckRow("mocap", True), row])
    require_all_passed([CheckRow("mocap", True)])


def test_check_dry_run_exits_0_with_one_table(monkeypatch, capsys):
    status, text = cli(monkeypatch, capsys, "check", "--dry-run", "--listen", "1")
    assert status == 0
    assert text.splitlines()[0].startswith("device") and text.count(" | ok ") == 1 + 6


def test_check_exits_2_with_what_to_change_when_a_device_is_missing(monkeypatch, capsys, tmp_path):
    """Nothing answers on loopback (and the hardware extra is not installed for the tests)."""
    drivers = ROBOT.drivers.model_copy(
        update={
            name: getattr(ROBOT.drivers, name).model_copy(update={"host": "127.0.0.1"})
            for name in ("xsens", "netft", "ur", "base")
        }
    )
    path = tmp_path / "robot.toml"
    path.write_text(tomli_w.dumps(ROBOT.model_copy(update={"drivers": drivers}).model_dump()))
    status, text = cli(monkeypatch, capsys, "check", "--robot", str(path), "--listen", "0.1")
    assert status == 2
    assert text.count("FAIL") == 5 and "to change:" in text  # and the registration's row
    assert "5 of 6 devices failed the checks" in text
