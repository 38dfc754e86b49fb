"""Robotnik SUMMIT-XL STEEL omni base through rosbridge (roslibpy): twist out, odometry in.

Commands are ``geometry_msgs/Twist`` in the base frame B (x forward, y left; m/s, rad/s) on
``cmd_topic``; odometry is ``nav_msgs/Odometry`` on ``odom_topic`` (pose in the odom frame, used
as the world frame; twist in B). The base's command watchdog (0.2–0.5 s) stops it when the loop
stops publishing, so there is no background publisher: the loop's ticks are the heartbeat.
roslibpy is optional (``pip install balancebot[hardware]``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np

from balancebot.closing import Closing
from balancebot.errors import DriverError
from balancebot.profiles import BaseEndpoint


@dataclass(frozen=True)
class BaseOdometry:
    """Base pose in the odom frame (x_m, y_m, yaw_rad) and twist in B (vx, vy [m/s], wz [rad/s])."""

    t: float  # arrival time, time.monotonic() [s]
    x_m: float
    y_m: float
    yaw_rad: float
    twist_B: np.ndarray  # (3,) vx, vy, wz


def import_roslibpy() -> ModuleType:
    """The roslibpy module; DriverError when it is not installed."""
    try:
        import roslibpy
    except ImportError as err:
        raise DriverError(
            f"the base needs roslibpy ({err}): install balancebot[hardware]"
        ) from None
    return roslibpy


def twist_message(vx: float, vy: float, wz: float) -> dict[str, dict[str, float]]:
    """geometry_msgs/Twist as the dict rosbridge expects."""
    return {
        "linear": {"x": float(vx), "y": float(vy), "z": 0.0},
        "angular": {"x": 0.0, "y": 0.0, "z": float(wz)},
    }


def odometry_from_message(message: dict[str, Any], t: float) -> BaseOdometry:
    """BaseOdometry from a nav_msgs/Odometry dict (yaw from the orientation quaternion)."""
    pose, twist = message["pose"]["pose"], message["twist"]["twist"]
    q = pose["orientation"]
    yaw = math.atan2(
        2.0 * (q["w"] * q["z"] + q["x"] * q["y"]), 1.0 - 2.0 * (q["y"] ** 2 + q["z"] ** 2)
    )
    return BaseOdometry(
        t=t,
        x_m=float(pose["position"]["x"]),
        y_m=float(pose["position"]["y"]),
        yaw_rad=yaw,
        twist_B=np.array(
            [twist["linear"]["x"], twist["linear"]["y"], twist["angular"]["z"]], float
        ),
    )


class SummitBase(Closing):
    """rosbridge client of the base at ``ws://host:port``; zero twist on stop and on close.

    ``command()`` may be called every loop tick; it publishes at most ``publish_rate_hz``
    (JSON over WebSocket; far above what the watchdog needs). ``stop()`` publishes a zero twist
    once, at once, and latches: later ``command()`` calls raise.
    """

    def __init__(
        self,
        endpoint: BaseEndpoint,
        *,
        roslibpy: ModuleType | Any | None = None,
        connect_timeout_s: float = 5.0,
        odom_timeout_s: float = 2.0,
        publish_rate_hz: float = 50.0,
    ):
        self._lib = roslibpy if roslibpy is not None else import_roslibpy()
        self._where = f"{endpoint.host}:{endpoint.port}"
        self._odom_topic_name = endpoint.odom_topic
        self._odometry: BaseOdometry | None = None
        self.malformed_odometry = 0  # odometry messages that could not be read
        self._publish_period_s = 1.0 / publish_rate_hz
        self._last_publish = -math.inf
        self._ros = self._lib.Ros(host=endpoint.host, port=endpoint.port)
        try:
            self._ros.run(timeout=connect_timeout_s)
        except Exception as err:  # roslibpy raises a bare Exception on timeout
            raise DriverError(
                f"cannot reach rosbridge at ws://{self._where}: {err}; is rosbridge_server "
                "running on the robot PC and the address right?"
            ) from err
        self._cmd = self._lib.Topic(self._ros, endpoint.cmd_topic, "geometry_msgs/Twist")
        self._cmd.advertise()
        self._odom = self._lib.Topic(self._ros, endpoint.odom_topic, "nav_msgs/Odometry")
        self._odom.subscribe(self._on_odometry)
        self._stopped = False
        self._closed = False
        self._wait_for_odometry(odom_timeout_s)

    def odometry(self) -> BaseOdometry:
        """Newest odometry (set from the rosbridge thread; the record is immutable)."""
        odometry = self._odometry
        if odometry is None:
            raise DriverError(f"no odometry from {self._odom_topic_name} at {self._where}")
        return odometry

    def command(self, vx: float, vy: float, wz: float) -> None:
        """Publish a base-frame twist: vx, vy [m/s], wz [rad/s]."""
        if self._stopped:
            raise DriverError(f"base at {self._where} was stopped; reconnect to move again")
        if not all(math.isfinite(v) for v in (vx, vy, wz)):
            raise DriverError(f"base at {self._where}: refusing twist {(vx, vy, wz)}")
        if time.monotonic() - self._last_publish >= self._publish_period_s:
            self._publish(vx, vy, wz)

    def stop(self) -> None:
        """Publish a zero twist, once."""
        if self._stopped:
            return
        self._stopped = True
        self._publish(0.0, 0.0, 0.0)

    def close(self) -> None:
        """Stop, unadvertise, unsubscribe and close the connection; safe to call more than once."""
        if self._closed:
            return
        self._closed = True
        try:
            self.stop()
        finally:
            self._cmd.unadvertise()
            self._odom.unsubscribe()
            self._ros.close()

    def _publish(self, vx: float, vy: float, wz: float) -> None:
        self._last_publish = time.monotonic()
        try:
            self._cmd.publish(self._lib.Message(twist_message(vx, vy, wz)))
        except Exception as err:
            raise DriverError(f"base at {self._where}: publishing the twist failed: {err}") from err

    def _on_odometry(self, message: dict[str, Any]) -> None:
        try:
            self._odometry = odometry_from_message(message, time.monotonic())
        except (KeyError, TypeError, ValueError):  # keep the last good odometry
            self.malformed_odometry += 1

    def _wait_for_odometry(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while self._odometry is None:
            if time.monotonic() >= deadline:
                self.close()
                raise DriverError(
                    f"no nav_msgs/Odometry on {self._odom_topic_name} from ws://{self._where} "
                    f"within {timeout_s:g} s; is the base controller running?"
                )
            time.sleep(0.01)
