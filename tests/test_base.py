"""SummitBase against a roslibpy stand-in that records every call."""

from __future__ import annotations

import builtins
import math
import time

import numpy as np
import pytest

from balancebot.drivers import base
from balancebot.drivers.base import SummitBase, odometry_from_message, twist_message
from balancebot.errors import DriverError
from balancebot.profiles import BaseEndpoint

ENDPOINT = BaseEndpoint(host="127.0.0.1", port=9090)


def odometry_message(x=1.0, y=2.0, yaw=math.pi / 2, vx=0.3, vy=-0.1, wz=0.2) -> dict:
    return {
        "header": {"frame_id": "robot_odom"},
        "pose": {
            "pose": {
                "position": {"x": x, "y": y, "z": 0.0},
                "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)},
            }
        },
        "twist": {
            "twist": {"linear": {"x": vx, "y": vy, "z": 0.0}, "angular": {"x": 0, "y": 0, "z": wz}}
        },
    }


class FakeRoslibpy:
    """Module stand-in: Ros, Topic and Message record into ``calls``."""

    def __init__(self, *, connect_error: Exception | None = None, odometry: bool = True):
        self.calls: list[tuple] = []
        self.topics: dict[str, FakeRoslibpy.Topic] = {}
        lib = self

        class Ros:
            def __init__(self, host, port):
                lib.calls.append(("Ros", host, port))

            def run(self, timeout):
                lib.calls.append(("run", timeout))
                if connect_error is not None:
                    raise connect_error

            def close(self):
                lib.calls.append(("close",))

        class Topic:
            def __init__(self, ros, name, message_type):
                self.name, self.callback = name, None
                lib.topics[name] = self
                lib.calls.append(("Topic", name, message_type))

            def advertise(self):
                lib.calls.append(("advertise", self.name))

            def unadvertise(self):
                lib.calls.append(("unadvertise", self.name))

            def publish(self, message):
                lib.calls.append(("publish", self.name, message))

            def subscribe(self, callback):
                self.callback = callback
                lib.calls.append(("subscribe", self.name))
                if odometry:
                    callback(odometry_message())

            def unsubscribe(self):
                lib.calls.append(("unsubscribe", self.name))

        self.Ros, self.Topic, self.Message = Ros, Topic, dict

    def published(self) -> list[dict]:
        return [call[2] for call in self.calls if call[0] == "publish"]


def make_base(lib: FakeRoslibpy, **kwargs) -> SummitBase:
    return SummitBase(ENDPOINT, roslibpy=lib, **kwargs)


def test_connects_advertises_twist_and_subscribes_odometry():
    lib = FakeRoslibpy()
    make_base(lib, connect_timeout_s=3.0)
    assert lib.calls[:2] == [("Ros", "127.0.0.1", 9090), ("run", 3.0)]
    assert ("Topic", "robotnik_base_control/cmd_vel", "geometry_msgs/Twist") in lib.calls
    assert ("Topic", "robotnik_base_control/odom", "nav_msgs/Odometry") in lib.calls
    assert ("advertise", "robotnik_base_control/cmd_vel") in lib.calls
    assert ("subscribe", "robotnik_base_control/odom") in lib.calls


def test_command_publishes_a_base_frame_twist():
    lib = FakeRoslibpy()
    make_base(lib).command(0.5, -0.25, 0.1)
    assert lib.published() == [
        {"linear": {"x": 0.5, "y": -0.25, "z": 0.0}, "angular": {"x": 0.0, "y": 0.0, "z": 0.1}}
    ]


def test_publishing_is_throttled_to_the_publish_rate():
    lib = FakeRoslibpy()
    summit = make_base(lib, publish_rate_hz=20.0)
    for _ in range(5):
        summit.command(0.1, 0.0, 0.0)
    assert len(lib.published()) == 1
    time.sleep(0.06)
    summit.command(0.2, 0.0, 0.0)
    assert [m["linear"]["x"] for m in lib.published()] == [0.1, 0.2]


def test_stop_publishes_zero_once_at_once_and_latches():
    lib = FakeRoslibpy()
    summit = make_base(lib, publish_rate_hz=1.0)
    summit.command(0.4, 0.1, 0.2)
    summit.stop()  # not throttled
    summit.stop()
    assert lib.published() == [twist_message(0.4, 0.1, 0.2), twist_message(0.0, 0.0, 0.0)]
    with pytest.raises(DriverError, match="stopped"):
        summit.command(0.1, 0.0, 0.0)


def test_close_stops_then_releases_the_connection_once():
    lib = FakeRoslibpy()
    with make_base(lib) as summit:
        summit.command(0.1, 0.0, 0.0)
    summit.close()
    tail = [
        call for call in lib.calls if call[0] in ("publish", "unadvertise", "unsubscribe", "close")
    ]
    assert tail == [
        ("publish", "robotnik_base_control/cmd_vel", twist_message(0.1, 0.0, 0.0)),
        ("publish", "robotnik_base_control/cmd_vel", twist_message(0.0, 0.0, 0.0)),
        ("unadvertise", "robotnik_base_control/cmd_vel"),
        ("unsubscribe", "robotnik_base_control/odom"),
        ("close",),
    ]


def test_non_finite_twist_is_refused():
    lib = FakeRoslibpy()
    with pytest.raises(DriverError, match="refusing"):
        make_base(lib).command(math.nan, 0.0, 0.0)
    assert lib.published() == []


def test_odometry_gives_pose_in_odom_and_twist_in_base_frame():
    lib = FakeRoslibpy()
    summit = make_base(lib)
    odometry = summit.odometry()
    assert (odometry.x_m, odometry.y_m) == (1.0, 2.0)
    assert odometry.yaw_rad == pytest.approx(math.pi / 2)
    np.testing.assert_allclose(odometry.twist_B, [0.3, -0.1, 0.2])
    lib.topics["robotnik_base_control/odom"].callback(odometry_message(x=5.0, yaw=-0.5))
    assert summit.odometry().x_m == 5.0 and summit.odometry().yaw_rad == pytest.approx(-0.5)


def test_malformed_odometry_is_counted_and_the_last_good_kept():
    lib = FakeRoslibpy()
    summit = make_base(lib)
    lib.topics["robotnik_base_control/odom"].callback({"pose": {}})
    assert summit.malformed_odometry == 1
    assert summit.odometry().x_m == 1.0


@pytest.mark.parametrize("yaw", [0.0, 0.7, math.pi / 2, -3.0])
def test_yaw_from_quaternion(yaw):
    assert odometry_from_message(odometry_message(yaw=yaw), 0.0).yaw_rad == pytest.approx(yaw)


def test_connection_failure_names_host_and_port():
    lib = FakeRoslibpy(connect_error=Exception("Failed to connect to ROS"))
    with pytest.raises(DriverError, match=r"ws://127\.0\.0\.1:9090.*rosbridge_server"):
        make_base(lib)


def test_no_odometry_is_a_driver_error_after_the_timeout_and_stops():
    lib = FakeRoslibpy(odometry=False)
    with pytest.raises(DriverError, match="no nav_msgs/Odometry on robotnik_base_control/odom"):
        make_base(lib, odom_timeout_s=0.05)
    assert lib.published() == [twist_message(0.0, 0.0, 0.0)]
    assert ("close",) in lib.calls


def test_missing_roslibpy_names_the_extra(monkeypatch):
    real_import = builtins.__import__

    def no_roslibpy(name, *args, **kwargs):
        if name == "roslibpy":
            raise ImportError("No module named 'roslibpy'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_roslibpy)
    with pytest.raises(DriverError, match=r"roslibpy.*install balancebot\[hardware\]"):
        base.import_roslibpy()
    with pytest.raises(DriverError, match="roslibpy"):
        SummitBase(ENDPOINT)


@pytest.mark.hardware
def test_real_base_reports_odometry_and_accepts_a_zero_twist():
    from balancebot.profiles import load_robot

    with SummitBase(load_robot().drivers.base) as summit:
        summit.command(0.0, 0.0, 0.0)
        odometry = summit.odometry()
    assert math.isfinite(odometry.x_m) and math.isfinite(odometry.yaw_rad)
