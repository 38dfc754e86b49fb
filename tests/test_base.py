"""SummitBase against a roslibpy stand-in that records every call."""

from __future__ import annotations

import builtins
import math
import time

import numpy as np
import pytest

from balancebot.core.errors import DriverError
from balancebot.core.profiles import BaseEndpoint, load_robot
from balancebot.drivers import base
from balancebot.drivers.base import SummitBase, odometry_from_message, twist_message
from balancebot.drivers.emulators.rosbridge import RosbridgeEmulator

ENDPOINT = BaseEndpoint(host="127.0.0.1", port=9090)
CMD, ODOM = ENDPOINT.cmd_topic, ENDPOINT.odom_topic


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


class FakeRoslibpy(RosbridgeEmulator):
    """The rosbridge emulator, its first odometry message the one these tests expect."""

    def __init__(self, **kwargs):
        super().__init__(pose=(1.0, 2.0, math.pi / 2), **kwargs)

    def send_odometry(self, message: dict) -> None:
        for callback in self._callbacks.get(ODOM, ()):
            callback(message)

    def published(self) -> list[dict]:
        return [call[2] for call in self.calls if call[0] == "publish"]


def make_base(lib: FakeRoslibpy, **kwargs) -> SummitBase:
    return SummitBase(ENDPOINT, roslibpy=lib, **kwargs)


def test_connects_advertises_twist_and_subscribes_odometry():
    lib = FakeRoslibpy()
    make_base(lib, connect_timeout_s=3.0)
    assert lib.calls[:2] == [("Ros", "127.0.0.1", 9090), ("run", 3.0)]
    assert ("Topic", CMD, "geometry_msgs/Twist") in lib.calls
    assert ("Topic", ODOM, "nav_msgs/Odometry") in lib.calls
    assert ("advertise", CMD) in lib.calls
    assert ("subscribe", ODOM) in lib.calls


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
        ("publish", CMD, twist_message(0.1, 0.0, 0.0)),
        ("publish", CMD, twist_message(0.0, 0.0, 0.0)),
        ("unadvertise", CMD),
        ("unsubscribe", ODOM),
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
    np.testing.assert_allclose(odometry.twist_B, [0.0, 0.0, 0.0])
    lib.send_odometry(odometry_message(x=5.0, yaw=-0.5))
    np.testing.assert_allclose(summit.odometry().twist_B, [0.3, -0.1, 0.2])
    assert summit.odometry().x_m == 5.0 and summit.odometry().yaw_rad == pytest.approx(-0.5)


def test_malformed_odometry_is_counted_and_the_last_good_kept():
    lib = FakeRoslibpy()
    summit = make_base(lib)
    lib.send_odometry({"pose": {}})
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
    with pytest.raises(DriverError, match=f"no nav_msgs/Odometry on {ODOM}"):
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


# --- checked against Robotnik's configuration and roslibpy's sources (issue 13) ---------------


def test_default_topics_are_absolute_under_the_robot_namespace():
    for endpoint in (BaseEndpoint(), load_robot().drivers.base):
        assert endpoint.cmd_topic == "/robot/robotnik_base_control/cmd_vel"
        assert endpoint.odom_topic == "/robot/robotnik_base_control/odom"


def test_a_relative_topic_is_refused_by_the_profile():
    with pytest.raises(ValueError, match="relative: rosbridge resolves it in its own namespace"):
        BaseEndpoint(cmd_topic="robotnik_base_control/cmd_vel")


def test_a_missing_odometry_topic_is_named_with_the_nearest_existing_one():
    lib = FakeRoslibpy(topics=("/summit/robotnik_base_control/odom", "/rosout"))
    with pytest.raises(
        DriverError,
        match=(
            f"nothing publishes {ODOM} \\(nearest existing: /summit/robotnik_base_control/odom\\)"
        ),
    ):
        make_base(lib)
    assert not any(call[0] == "advertise" for call in lib.calls)  # asked before advertising


def test_a_command_topic_nobody_subscribes_to_is_refused():
    lib = FakeRoslibpy(subscribed=())
    with pytest.raises(DriverError, match=f"nothing subscribes to {CMD}"):
        make_base(lib)
    assert ("service", "/rosapi/subscribers", {"topic": CMD}) in lib.calls


def test_stale_odometry_is_a_driver_error_within_the_profile_bound():
    t = [0.0]
    lib = FakeRoslibpy()
    summit = make_base(lib, now=lambda: t[0])
    t[0] = ENDPOINT.odom_stale_s * 0.9
    assert summit.odometry().x_m == 1.0
    t[0] = ENDPOINT.odom_stale_s * 1.1
    with pytest.raises(DriverError, match="odometry stale"):
        summit.odometry()
    lib.publish_odometry()  # a new stamp: fresh again
    assert summit.odometry().x_m == 1.0


def test_odometry_whose_stamp_does_not_advance_is_not_new():
    t = [0.0]
    lib = FakeRoslibpy()
    summit = make_base(lib, now=lambda: t[0])
    (callback,) = lib._callbacks[ODOM]
    repeated = odometry_message(x=9.0)
    repeated["header"]["stamp"] = {"secs": 0, "nsecs": 0}  # older than the first message's
    t[0] = 1.0
    callback(repeated)
    assert summit.repeated_odometry == 1
    with pytest.raises(DriverError, match="odometry stale"):
        summit.odometry()


def test_a_dropped_connection_stops_publishing_and_no_burst_reaches_the_base():
    """roslibpy's publish raises nothing while disconnected and replays on reconnect."""
    lib = FakeRoslibpy()
    summit = make_base(lib)
    summit.command(0.3, 0.0, 0.0)
    lib.drop()
    with pytest.raises(DriverError, match="rosbridge connection .* lost"):
        summit.command(0.3, 0.0, 0.0)
    with pytest.raises(DriverError, match="lost"):
        summit.odometry()
    summit.stop()
    lib.reconnect()
    assert lib.waiting == []
    assert [m["linear"]["x"] for _, m in lib.delivered] == [0.3]  # nothing after the drop
    assert not summit.connected  # latched: a reconnected link is not trusted again


def test_the_emulator_queues_and_bursts_like_roslibpy():
    """The variant the test above relies on: a publisher that ignores the link gets a burst."""
    lib = FakeRoslibpy()
    topic = lib.Topic(lib.Ros("h", 1), CMD, "geometry_msgs/Twist")
    lib.drop()
    for vx in (0.1, 0.2, 0.3):
        topic.publish(twist_message(vx, 0.0, 0.0))
    assert lib.delivered == [] and len(lib.waiting) == 3
    lib.reconnect()
    assert [m["linear"]["x"] for _, m in lib.delivered] == [0.1, 0.2, 0.3]


@pytest.mark.hardware
def test_real_base_reports_odometry_and_accepts_a_zero_twist():
    from balancebot.core.profiles import load_robot

    with SummitBase(load_robot().drivers.base) as summit:
        summit.command(0.0, 0.0, 0.0)
        odometry = summit.odometry()
    assert math.isfinite(odometry.x_m) and math.isfinite(odometry.yaw_rad)
