"""Robotnik SUMMIT-XL STEEL omni base through rosbridge (roslibpy): twist out, odometry in.

Commands are ``geometry_msgs/Twist`` in the base frame B (x forward, y left; m/s, rad/s) on
``cmd_topic``; odometry is ``nav_msgs/Odometry`` on ``odom_topic`` (pose in the odom frame, used
as the world frame; twist in B). The base's command watchdog (0.2–0.5 s) stops it when the loop
stops publishing, so there is no background publisher: the loop's ticks are the heartbeat.
roslibpy is optional (``pip install balancebot[hardware]``).

Sources the code relies on:

- Robotnik's controller configuration (RobotnikAutomation/summit_xl_common,
  ``summit_xl_control/config/summit_xl_steel_omni_control.yaml``) names the topics relative to
  the controller (``robotnik_base_control/cmd_vel``, ``.../odom``), and Robotnik's launch files
  push it into the robot namespace (``id_robot``, default ``robot``); rosbridge resolves a
  relative name in its own namespace, so the profile's names are absolute and checked at
  start-up against rosapi (``/rosapi/topics`` lists the topics being published: the odometry;
  ``/rosapi/subscribers`` the nodes subscribed to a topic: the controller on cmd_vel).
- roslibpy (gramaziokohler/roslibpy, ``src/roslibpy/core.py`` ``Topic.publish`` →
  ``ros.py`` ``send_on_ready`` → ``comm/comm_autobahn.py`` ``on_ready``): a publish while the
  connection is down raises nothing; it waits for the next ``ready`` event, and the reconnecting
  factory replays every waiting message at once. ``clientConnectionLost`` emits ``close``
  first. Hence: after ``close`` (or with ``is_connected`` False) nothing is published again.
- the odometry's arrival is checked for staleness, and a header stamp that does not advance
  counts as no new odometry.
"""

from __future__ import annotations

import difflib
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np

from balancebot.core.closing import StoppingDevice
from balancebot.core.errors import DriverError
from balancebot.core.profiles import BaseEndpoint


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


def odometry_stamp_s(message: dict[str, Any]) -> float | None:
    """header.stamp [s] of a ROS 1 (secs, nsecs) or ROS 2 (sec, nanosec) message, if any."""
    try:
        stamp = message["header"]["stamp"]
        if "secs" in stamp:
            return float(stamp["secs"]) + 1e-9 * float(stamp["nsecs"])
        return float(stamp["sec"]) + 1e-9 * float(stamp["nanosec"])
    except (KeyError, TypeError, ValueError):
        return None


def nearest(name: str, candidates: list[str]) -> str:
    """' (nearest existing: X)' for the closest candidate name, '' when none is close."""
    match = difflib.get_close_matches(name, candidates, n=1, cutoff=0.4)
    return f" (nearest existing: {match[0]})" if match else ""


class SummitBase(StoppingDevice):
    """rosbridge client of the base at ``ws://host:port``; zero twist on stop and on close.

    ``command()`` may be called every loop tick; it publishes at most ``publish_rate_hz``
    (JSON over WebSocket; far above what the watchdog needs). ``stop()`` publishes a zero twist
    once, at once, and latches: later ``command()`` calls raise. A lost rosbridge connection
    latches too: ``command()`` and ``odometry()`` raise and nothing is published any more (a
    twist sent into roslibpy's queue would reach the base in a burst on reconnect).
    ``odometry()`` raises when the newest is older than ``endpoint.odom_stale_s`` on ``now``.
    """

    def __init__(
        self,
        endpoint: BaseEndpoint,
        *,
        roslibpy: ModuleType | Any | None = None,
        connect_timeout_s: float = 5.0,
        odom_timeout_s: float = 2.0,
        publish_rate_hz: float = 50.0,
        now: Callable[[], float] = time.monotonic,
    ):
        self._lib = roslibpy if roslibpy is not None else import_roslibpy()
        self._where = f"{endpoint.host}:{endpoint.port}"
        self._odom_topic_name = endpoint.odom_topic
        self._odom_stale_s = endpoint.odom_stale_s
        self._now = now
        self._odometry: BaseOdometry | None = None
        self._stamp_s: float | None = None
        self.malformed_odometry = 0  # odometry messages that could not be read
        self.repeated_odometry = 0  # messages whose header stamp did not advance
        self.odometry_received = 0  # new odometry messages accepted
        self.link_lost = False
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
        self._ros.on("close", self._on_close)
        self.topics = self._check_topics(endpoint)
        self._cmd = self._lib.Topic(self._ros, endpoint.cmd_topic, "geometry_msgs/Twist")
        self._cmd.advertise()
        self._odom = self._lib.Topic(self._ros, endpoint.odom_topic, "nav_msgs/Odometry")
        self._odom.subscribe(self._on_odometry)
        self._stopped = False
        self._wait_for_odometry(odom_timeout_s)

    @property
    def connected(self) -> bool:
        """True until rosbridge's connection closed once (then never again for this client)."""
        return not self.link_lost and bool(self._ros.is_connected)

    def odometry(self) -> BaseOdometry:
        """Newest odometry (set from the rosbridge thread; the record is immutable); DriverError
        when the link is lost or the odometry older than ``odom_stale_s``."""
        odometry = self._odometry
        if odometry is None:
            raise DriverError(f"no odometry from {self._odom_topic_name} at {self._where}")
        self._require_link()
        age = self._now() - odometry.t
        if age > self._odom_stale_s:
            raise DriverError(
                f"base at {self._where}: odometry stale: nothing new on {self._odom_topic_name} "
                f"for {age:.3f} s (drivers.base.odom_stale_s = {self._odom_stale_s:g} s)"
            )
        return odometry

    def command(self, vx: float, vy: float, wz: float) -> None:
        """Publish a base-frame twist: vx, vy [m/s], wz [rad/s]."""
        if self._stopped:
            raise DriverError(f"base at {self._where} was stopped; reconnect to move again")
        self._require_link()
        if not all(math.isfinite(v) for v in (vx, vy, wz)):
            raise DriverError(f"base at {self._where}: refusing twist {(vx, vy, wz)}")
        if time.monotonic() - self._last_publish >= self._publish_period_s:
            self._publish(vx, vy, wz)

    def stop(self) -> None:
        """Publish a zero twist, once; over a lost link nothing (the base's watchdog stops it)."""
        if self._stopped:
            return
        self._stopped = True
        if self.connected:
            self._publish(0.0, 0.0, 0.0)

    def _disconnect(self) -> None:
        """Unadvertise, unsubscribe and close the connection (after the stop)."""
        self._cmd.unadvertise()
        self._odom.unsubscribe()
        self._ros.close()

    def _publish(self, vx: float, vy: float, wz: float) -> None:
        self._last_publish = time.monotonic()
        try:
            self._cmd.publish(self._lib.Message(twist_message(vx, vy, wz)))
        except Exception as err:
            raise DriverError(f"base at {self._where}: publishing the twist failed: {err}") from err

    def _require_link(self) -> None:
        if not self.connected:
            raise DriverError(
                f"rosbridge connection to ws://{self._where} lost: the base is no longer "
                "commanded (its own command watchdog stops it); nothing is published any more, "
                "so no queued twist can reach it on reconnect"
            )

    def _on_close(self, *_args: object) -> None:
        self.link_lost = True

    def _on_odometry(self, message: dict[str, Any]) -> None:
        stamp = odometry_stamp_s(message)
        if stamp is not None and self._stamp_s is not None and stamp <= self._stamp_s:
            self.repeated_odometry += 1  # not new: the staleness bound keeps running
            return
        try:
            self._odometry = odometry_from_message(message, self._now())
        except (KeyError, TypeError, ValueError):  # keep the last good odometry
            self.malformed_odometry += 1
            return
        self._stamp_s = stamp
        self.odometry_received += 1

    def _check_topics(self, endpoint: BaseEndpoint) -> tuple[str, ...]:
        """The published topics rosapi lists; DriverError naming a missing odometry topic or a
        command topic nobody subscribes to, each with the nearest existing name."""
        try:
            topics = sorted(self._ros.get_topics())
            subscribers = self._lib.Service(
                self._ros, "/rosapi/subscribers", "rosapi/Subscribers"
            ).call(self._lib.ServiceRequest({"topic": endpoint.cmd_topic}), timeout=3.0)
        except Exception as err:
            self._ros.close()
            raise DriverError(
                f"cannot ask rosapi at ws://{self._where} for the topics: {err}; launch "
                "rosbridge_server with rosapi (rosbridge_websocket.launch starts both)"
            ) from err
        missing = []
        if endpoint.odom_topic not in topics:
            missing.append(
                f"nothing publishes {endpoint.odom_topic}{nearest(endpoint.odom_topic, topics)}"
            )
        if not subscribers.get("subscribers"):
            missing.append(
                f"nothing subscribes to {endpoint.cmd_topic}{nearest(endpoint.cmd_topic, topics)}"
            )
        if missing:
            self._ros.close()
            raise DriverError(
                f"base at ws://{self._where}: " + "; ".join(missing) + ": set drivers.base."
                "cmd_topic / odom_topic to the names under the robot's namespace"
            )
        return tuple(topics)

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
