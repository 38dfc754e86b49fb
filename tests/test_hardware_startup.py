"""Start-up checks (streams alive, robot reachable, joints in limits, arm near the preferred
configuration) and the hardware roles wired from a profile, over fake RTDE and rosbridge
interfaces with the MVN and Net F/T emulators on loopback."""

from __future__ import annotations

import json
import socket

import numpy as np
import pytest
import tomli_w

from balancebot.analysis.runlog import read_run_log
from balancebot.cli.run import run_hardware
from balancebot.core.errors import DriverError
from balancebot.core.interfaces import HumanSample, RobotState, WrenchReading
from balancebot.core.profiles import DEFAULT_SUBJECT, RobotProfile, load_robot
from balancebot.drivers import base as base_driver
from balancebot.drivers import ur as ur_driver
from balancebot.drivers.emulators.netft import NetFTEmulator
from balancebot.drivers.emulators.rosbridge import RosbridgeEmulator
from balancebot.drivers.emulators.synthetic_person import SyntheticPerson
from balancebot.drivers.emulators.ur import RtdeEmulator
from balancebot.drivers.emulators.xsens import XsensEmulator
from balancebot.drivers.ur import URFlangeWrench
from balancebot.robot.model import base_q_for_handle
from balancebot.runtime.dry_run_rig import DRY_RUN_WATCHDOG_HZ
from balancebot.runtime.hardware import (
    ARM_Q_TOLERANCE_RAD,
    DRY_RUN_HANDLE_XY_W,
    EMULATED_FT_NOISE,
    Q_MAX,
    Q_MIN,
    handle_weight_S,
    hardware_roles,
    startup_checks,
)
from balancebot.runtime.kinematic_robot import KinematicRobot
from balancebot.runtime.runner import Roles

LOOPBACK = "127.0.0.1"
ROBOT = load_robot()
DT = ROBOT.control.dt
ARM_Q = np.array(ROBOT.ik.preferred_arm_q)
BASE_Q = base_q_for_handle(np.array(DRY_RUN_HANDLE_XY_W), ARM_Q)


class SteppedClock:
    def __init__(self):
        self.t = 0.0

    def now(self) -> float:
        return self.t

    def wait(self) -> None:
        self.t += DT


class Stream:
    """A mocap or wrench source that delivers ``item`` from tick ``after`` on (None: never)."""

    def __init__(self, item, after: int | None = 0):
        self.item, self.after, self.calls = item, after, 0

    def latest(self):
        self.calls += 1
        return self.item if self.after is not None and self.calls > self.after else None


class Unreachable:
    def read(self) -> RobotState:
        raise DriverError("UR at 192.0.2.1: reading the joint state failed: timeout")

    def command(self, qdot: np.ndarray) -> None:
        raise AssertionError("no command to an unreachable robot")

    def stop(self) -> None:
        pass


SAMPLE = HumanSample(0.0, 1, np.array([0.03, 0.0, 0.95]), np.eye(4), np.eye(4))
READING = WrenchReading(0.0, 1, np.zeros(6))


def roles(mocap_after=0, wrench_after=0, q=None, robot=None) -> Roles:
    clock = SteppedClock()
    q = np.r_[BASE_Q, ARM_Q] if q is None else q
    robot = robot or KinematicRobot(q, DT, Q_MIN, Q_MAX, now=clock.now)
    return Roles(Stream(SAMPLE, mocap_after), Stream(READING, wrench_after), robot, clock)


def test_healthy_start_passes_with_streams_arriving_late_within_the_timeout():
    startup_checks(roles(mocap_after=400, wrench_after=1000), ROBOT, timeout_s=3.0)


def test_silent_mocap_names_the_stream_and_what_to_do():
    with pytest.raises(DriverError, match="no Xsens MVN sample on UDP 0.0.0.0:9763") as err:
        startup_checks(roles(mocap_after=None), ROBOT, timeout_s=0.5)
    assert "network streamer" in str(err.value)
    assert "Net F/T" not in str(err.value)


def test_silent_netft_names_its_address():
    with pytest.raises(DriverError, match="no reading from the Net F/T at 192.168.1.1"):
        startup_checks(roles(wrench_after=None), ROBOT, timeout_s=0.5)


def test_silent_ur_flange_sensor_is_named_when_it_is_the_wrench_source():
    robot = ROBOT.model_copy(update={"drivers": ROBOT.drivers.model_copy(update={"wrench": "ur"})})
    with pytest.raises(DriverError, match="UR flange F/T sensor at 192.168.1.102"):
        startup_checks(roles(wrench_after=None), robot, timeout_s=0.5)


def test_every_failed_check_is_listed_in_one_error():
    q = np.r_[BASE_Q, ARM_Q]
    q[5] += 0.5  # elbow
    with pytest.raises(DriverError) as err:
        startup_checks(roles(mocap_after=None, wrench_after=None, q=q), ROBOT, timeout_s=0.2)
    lines = str(err.value).splitlines()
    assert lines[0] == "start-up checks failed:"
    assert len(lines) == 4
    assert "Xsens" in lines[1] and "Net F/T" in lines[2] and "elbow" in lines[3]


def test_arm_away_from_the_preferred_configuration_is_refused():
    q = np.r_[BASE_Q, ARM_Q]
    q[3] += ARM_Q_TOLERANCE_RAD + 0.05  # shoulder_pan
    with pytest.raises(DriverError, match=r"shoulder_pan -0\.15 rad \(preferred -0\.50\)"):
        startup_checks(roles(q=q), ROBOT, timeout_s=0.5)
    q[3] = ARM_Q[0] + 0.9 * ARM_Q_TOLERANCE_RAD
    startup_checks(roles(q=q), ROBOT, timeout_s=0.5)


def test_joint_outside_its_limits_is_refused():
    q = np.r_[BASE_Q, ARM_Q]
    q[2] = 7.0  # base yaw beyond ±2π
    with pytest.raises(DriverError, match="joint base_yaw at 7.000 is outside its limits"):
        startup_checks(roles(q=q), ROBOT, timeout_s=0.5)


def test_unreachable_robot_is_reported_first():
    with pytest.raises(DriverError, match="the robot does not answer: UR at 192.0.2.1"):
        startup_checks(roles(robot=Unreachable()), ROBOT, timeout_s=0.5)


# --- hardware roles over fake RTDE and rosbridge interfaces ------------------------------------


def emulated_rtde() -> RtdeEmulator:
    """The UR emulator at the preferred arm pose; its flange reads the handle's weight."""
    return RtdeEmulator(ARM_Q, wrench=lambda q: handle_weight_S(np.r_[BASE_Q, q], ROBOT.wrench))


def emulated_rosbridge() -> RosbridgeEmulator:
    ros = RosbridgeEmulator(pose=tuple(BASE_Q))
    ros.stream_odometry(ROBOT.drivers.base.odom_rate_hz)
    return ros


def zero_twists(ros: RosbridgeEmulator) -> bool:
    """The last twist that reached the base is zero and the connection was released."""
    return ros.delivered[-1][1]["linear"] == {"x": 0.0, "y": 0.0, "z": 0.0} and (
        ("close",) in ros.calls
    )


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((LOOPBACK, 0))
        return s.getsockname()[1]


@pytest.fixture
def fake_drivers(monkeypatch):
    rtde, ros = emulated_rtde(), emulated_rosbridge()
    monkeypatch.setattr(ur_driver, "rtde_library", rtde.library)
    monkeypatch.setattr(base_driver, "import_roslibpy", lambda: ros)
    yield rtde, ros
    ros.stop_streaming()


REAL_TIME_TEST_FT_STALE_S = 0.2  # s, see loopback_profile
SLOW = 0.4  # expected rates and watchdog frequency × this in the real-time tests


REAL_TIME_TEST_ODOM_STALE_S = 0.5  # s: the emulated base is a thread of a busy process


def loopback_profile(wrench: str, netft_port: int, http_port: int = 80) -> RobotProfile:
    drivers = ROBOT.drivers.model_copy(
        update={
            "wrench": wrench,
            "xsens": ROBOT.drivers.xsens.model_copy(
                update={
                    "host": LOOPBACK,
                    "port": free_udp_port(),
                    "sender": LOOPBACK,
                    "rate_hz": SLOW * 240.0,
                }
            ),
            "netft": ROBOT.drivers.netft.model_copy(
                update={
                    "host": LOOPBACK,
                    "port": netft_port,
                    "http_port": http_port,
                    "rate_hz": SLOW * 1000.0,
                }
            ),
            "ur": ROBOT.drivers.ur.model_copy(
                update={"host": LOOPBACK, "watchdog_hz": SLOW * DRY_RUN_WATCHDOG_HZ}
            ),
            "base": ROBOT.drivers.base.model_copy(
                update={
                    "host": LOOPBACK,
                    "odom_rate_hz": SLOW * 100.0,
                    "odom_stale_s": REAL_TIME_TEST_ODOM_STALE_S,
                }
            ),
        }
    )
    # The emulators are threads of this process sharing two cores with the other test worker
    # (and a shared machine): a 20 ms F/T silence, a kick gap or a slow stream can be the
    # scheduler's, not the device's. The F/T watchdog's own bound is tested with a stepped
    # clock in test_watchdogs, the arm's in test_ur, the rate rows in test_preflight, the
    # odometry's in test_base.
    safety = ROBOT.safety.model_copy(update={"ft_stale_s": REAL_TIME_TEST_FT_STALE_S})
    return ROBOT.model_copy(update={"drivers": drivers, "safety": safety})


def test_ur_flange_roles_pass_the_checks_and_stop_the_robot_on_exit(fake_drivers):
    rtde, ros = fake_drivers
    robot = loopback_profile("ur", netft_port=1)
    with hardware_roles(robot) as hw:
        assert isinstance(hw.wrench_source, URFlangeWrench)
        xsens = robot.drivers.xsens
        with XsensEmulator(SyntheticPerson("quiet"), LOOPBACK, xsens.port) as emulator:
            emulator.start()
            startup_checks(hw, robot, timeout_s=2.0)
    assert rtde.calls[:3] == ["setWatchdog", "speedStop", "stopScript"]
    assert zero_twists(ros)


def test_hardware_run_path_end_to_end_with_fake_robot_interfaces(fake_drivers, tmp_path):
    rtde, ros = fake_drivers
    rng = np.random.default_rng(0)
    live_noise = lambda _t: rng.normal(0.0, EMULATED_FT_NOISE)  # noqa: E731 — a live sensor
    with NetFTEmulator(
        LOOPBACK, 0, rate_hz=1000.0, wrench=live_noise, serve_calibration=True
    ) as ft:
        robot = loopback_profile("netft", netft_port=ft.address[1], http_port=ft.http_port)
        robot_path = tmp_path / "robot.toml"
        robot_path.write_text(tomli_w.dumps(robot.model_dump()), encoding="utf-8")
        person = SyntheticPerson("quiet")
        with XsensEmulator(person, LOOPBACK, robot.drivers.xsens.port) as emulator:
            emulator.start()
            out = tmp_path / "run"
            summary = run_hardware(robot_path, DEFAULT_SUBJECT, "fsa", 1.0, out, dry_run=False)
    assert summary.reason == "duration"
    log = read_run_log(out / "log.csv")
    assert len(log) == summary.ticks > 300
    meta = json.loads((out / "meta.json").read_text())
    assert meta["mode"] == "hardware" and meta["status"] == "finished"
    assert meta["streams"]["mocap"]["delivered"] > 0
    assert rtde.calls.count("setWatchdog") == 2  # the preflight's connection, then the run's
    assert rtde.calls[-3:] == ["speedStop", "stopScript", "disconnect"] and zero_twists(ros)
    assert rtde.watchdog_trips == 0


def test_run_on_the_robot_refuses_when_a_preflight_check_fails(fake_drivers, tmp_path):
    """The checks of `balancebot check` come first: a Y-up mocap stream, nothing commanded."""
    rtde, ros = fake_drivers
    with NetFTEmulator(LOOPBACK, 0, rate_hz=1000.0, serve_calibration=True) as ft:
        robot = loopback_profile("netft", netft_port=ft.address[1], http_port=ft.http_port)
        robot_path = tmp_path / "robot.toml"
        robot_path.write_text(tomli_w.dumps(robot.model_dump()), encoding="utf-8")
        person = SyntheticPerson("quiet")
        with XsensEmulator(person, LOOPBACK, robot.drivers.xsens.port, up="y") as emulator:
            emulator.start()
            # the mocap's row and the registration's (no hand from a refused stream)
            with pytest.raises(DriverError, match="preflight: 2 of 6 devices(.|\n)*Z-up"):
                run_hardware(robot_path, DEFAULT_SUBJECT, "fsa", 1.0, tmp_path / "run", False)
    assert rtde.calls.count("setWatchdog") == 1  # the preflight's; the run never connected
    np.testing.assert_array_equal(rtde.q, ARM_Q)
    assert not (tmp_path / "run" / "log.csv").exists()


def test_hardware_roles_refuse_an_ft_calibration_that_differs_from_the_profile(fake_drivers):
    with NetFTEmulator(LOOPBACK, 0, counts_per_force=2.0e6, serve_calibration=True) as ft:
        robot = loopback_profile("netft", netft_port=ft.address[1], http_port=ft.http_port)
        refused = pytest.raises(DriverError, match="2e\\+06 counts/N.*counts_per_force = 1e\\+06")
        with refused, hardware_roles(robot):
            pass
    rtde, _ = fake_drivers
    assert rtde.calls == []  # refused before the arm was connected


@pytest.mark.hardware
def test_real_robot_and_sensors_pass_the_startup_checks():
    with hardware_roles(ROBOT) as hw:
        startup_checks(hw, ROBOT)
