"""Start-up checks (streams alive, robot reachable, joints in limits, arm near the preferred
configuration) and the hardware roles wired from a profile, over fake RTDE and rosbridge
interfaces with the MVN and Net F/T emulators on loopback."""

from __future__ import annotations

import json
import math
import socket
import time

import numpy as np
import pytest
import tomli_w

from balancebot.analysis.runlog import read_run_log
from balancebot.drivers import base as base_driver
from balancebot.drivers import ur as ur_driver
from balancebot.drivers.netft_emulator import NetFTEmulator
from balancebot.drivers.ur import URFlangeWrench
from balancebot.drivers.xsens_emulator import SyntheticPerson, XsensEmulator
from balancebot.errors import DriverError
from balancebot.hardware import (
    ARM_Q_TOLERANCE_RAD,
    DRY_RUN_HANDLE_XY_W,
    EMULATED_FT_NOISE,
    Q_MAX,
    Q_MIN,
    handle_weight_S,
    hardware_roles,
    startup_checks,
)
from balancebot.interfaces import HumanSample, RobotState, WrenchReading
from balancebot.kinematic_robot import KinematicRobot
from balancebot.loop import Roles
from balancebot.profiles import DEFAULT_SUBJECT, RobotProfile, load_robot
from balancebot.robot_model import base_q_for_handle
from balancebot.run_hardware import run_hardware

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
    with pytest.raises(DriverError, match="no Xsens MVN sample on UDP 127.0.0.1:9763") as err:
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


class FakeRtde:
    """ur_rtde stand-in: one arm state shared by the control and receive interfaces; speedJ
    integrates the joint rates; waitPeriod sleeps to the end of the period, like the real one."""

    def __init__(self):
        self.q = ARM_Q.copy()
        self.qd = np.zeros(6)
        self.calls: list[str] = []
        rtde = self

        class Control:
            def __init__(self, host, frequency):
                self.dt = 1.0 / frequency

            def speedJ(self, qd, acceleration, dt):
                rtde.qd = np.asarray(qd, dtype=float)
                rtde.q = rtde.q + rtde.qd * dt
                return True

            def speedStop(self, acceleration):
                rtde.calls.append("speedStop")
                rtde.qd = np.zeros(6)

            def stopScript(self):
                rtde.calls.append("stopScript")

            def initPeriod(self):
                return time.monotonic()

            def waitPeriod(self, start):
                time.sleep(max(0.0, start + self.dt - time.monotonic()))

            def disconnect(self):
                rtde.calls.append("disconnect")

        class Receive:
            def __init__(self, host, frequency):
                pass

            def getActualQ(self):
                return rtde.q.tolist()

            def getActualQd(self):
                return rtde.qd.tolist()

            def getTimestamp(self):
                return time.monotonic()

            def getFtRawWrench(self):
                return handle_weight_S(np.r_[BASE_Q, rtde.q], ROBOT.wrench).tolist()

            def disconnect(self):
                pass

        self.Control, self.Receive = Control, Receive


class FakeRoslibpy:
    """roslibpy stand-in: odometry at the base pose on subscribe; twists recorded."""

    def __init__(self):
        self.twists: list[dict] = []
        self.closed = False
        lib = self

        class Ros:
            def __init__(self, host, port):
                pass

            def run(self, timeout):
                pass

            def close(self):
                lib.closed = True

        class Topic:
            def __init__(self, ros, name, message_type):
                self.name = name

            def advertise(self):
                pass

            def unadvertise(self):
                pass

            def publish(self, message):
                lib.twists.append(message)

            def subscribe(self, callback):
                x, y, yaw = BASE_Q
                callback(
                    {
                        "pose": {
                            "pose": {
                                "position": {"x": x, "y": y, "z": 0.0},
                                "orientation": {
                                    "x": 0.0,
                                    "y": 0.0,
                                    "z": math.sin(yaw / 2),
                                    "w": math.cos(yaw / 2),
                                },
                            }
                        },
                        "twist": {"twist": {"linear": {"x": 0.0, "y": 0.0}, "angular": {"z": 0.0}}},
                    }
                )

            def unsubscribe(self):
                pass

        self.Ros, self.Topic, self.Message = Ros, Topic, dict


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((LOOPBACK, 0))
        return s.getsockname()[1]


@pytest.fixture
def fake_drivers(monkeypatch):
    rtde, ros = FakeRtde(), FakeRoslibpy()
    monkeypatch.setattr(ur_driver, "rtde_factories", lambda: (rtde.Control, rtde.Receive))
    monkeypatch.setattr(base_driver, "import_roslibpy", lambda: ros)
    return rtde, ros


REAL_TIME_TEST_FT_STALE_S = 0.2  # s, see loopback_profile


def loopback_profile(wrench: str, netft_port: int) -> RobotProfile:
    drivers = ROBOT.drivers.model_copy(
        update={
            "wrench": wrench,
            "xsens": ROBOT.drivers.xsens.model_copy(
                update={"host": LOOPBACK, "port": free_udp_port(), "sender": LOOPBACK}
            ),
            "netft": ROBOT.drivers.netft.model_copy(update={"host": LOOPBACK, "port": netft_port}),
            "ur": ROBOT.drivers.ur.model_copy(update={"host": LOOPBACK}),
            "base": ROBOT.drivers.base.model_copy(update={"host": LOOPBACK}),
        }
    )
    # The emulators are threads of this process sharing two cores with the other test worker:
    # a 20 ms F/T silence can be the scheduler's, not the stream's. The watchdog's own bound is
    # tested with a stepped clock in test_watchdogs.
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
    assert rtde.calls[:2] == ["speedStop", "stopScript"]
    assert ros.twists[-1]["linear"] == {"x": 0.0, "y": 0.0, "z": 0.0} and ros.closed


def test_hardware_run_path_end_to_end_with_fake_robot_interfaces(fake_drivers, tmp_path):
    rtde, ros = fake_drivers
    rng = np.random.default_rng(0)
    live_noise = lambda _t: rng.normal(0.0, EMULATED_FT_NOISE)  # noqa: E731 — a live sensor
    with NetFTEmulator(LOOPBACK, 0, rate_hz=1000.0, wrench=live_noise) as ft:
        robot = loopback_profile("netft", netft_port=ft.address[1])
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
    assert rtde.calls[:2] == ["speedStop", "stopScript"]
    assert ros.closed


@pytest.mark.hardware
def test_real_robot_and_sensors_pass_the_startup_checks():
    with hardware_roles(ROBOT) as hw:
        startup_checks(hw, ROBOT)
