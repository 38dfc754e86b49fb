"""In-process stand-in for roslibpy and a SUMMIT-XL base behind rosbridge, for dry runs and tests.

Passed as the ``roslibpy`` module to :class:`SummitBase`. It behaves as roslibpy's sources say
the library does (see :mod:`balancebot.drivers.base`): ``Topic.publish`` raises nothing while
the connection is down but waits, and :meth:`RosbridgeEmulator.reconnect` delivers everything
that waited at once (the burst); a dropped connection emits ``close`` first; ``get_topics()``
lists the published topics and the ``/rosapi/subscribers`` service the subscribers of one.
The base's controller publishes odometry (ROS 1 header stamps) and subscribes to the command
topic. Fault variants: :meth:`drop` (lost connection), other ``topics``, ``subscribed``, no
odometry, ``connect_error``.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any

CMD_TOPIC = "/robot/robotnik_base_control/cmd_vel"
ODOM_TOPIC = "/robot/robotnik_base_control/odom"
# What a standard SUMMIT-XL STEEL's rosbridge shows (a subset): Robotnik's controller and
# twist_mux under the robot namespace.
STEEL_TOPICS = (ODOM_TOPIC, "/robot/cmd_vel", "/robot/joint_states", "/rosout", "/tf")


def odometry_message(x: float, y: float, yaw: float, stamp_s: float) -> dict[str, Any]:
    """nav_msgs/Odometry as rosbridge sends it (ROS 1 stamp), the base at rest at (x, y, yaw)."""
    secs = math.floor(stamp_s)
    return {
        "header": {
            "stamp": {"secs": secs, "nsecs": round((stamp_s - secs) * 1e9)},
            "frame_id": "robot_odom",
        },
        "pose": {
            "pose": {
                "position": {"x": x, "y": y, "z": 0.0},
                "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)},
            }
        },
        "twist": {
            "twist": {
                "linear": {"x": 0.0, "y": 0.0, "z": 0.0},
                "angular": {"x": 0.0, "y": 0.0, "z": 0.0},
            }
        },
    }


class RosbridgeEmulator:
    """A roslibpy-shaped module object: ``Ros``, ``Topic``, ``Message``, ``Service``,
    ``ServiceRequest``. ``delivered`` holds (topic, message) as they reached the robot;
    ``calls`` every call made, in order."""

    def __init__(
        self,
        *,
        topics: tuple[str, ...] = STEEL_TOPICS,
        subscribed: tuple[str, ...] = (CMD_TOPIC,),
        odometry: bool = True,
        pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
        connect_error: Exception | None = None,
    ):
        self.published_topics = topics
        self.subscribed = subscribed
        self.pose = pose
        self.calls: list[tuple[Any, ...]] = []
        self.delivered: list[tuple[str, dict[str, Any]]] = []
        self.waiting: list[tuple[str, dict[str, Any]]] = []
        self.connected = True
        self._odometry = odometry
        self._connect_error = connect_error
        self._callbacks: dict[str, list[Callable[[dict[str, Any]], None]]] = {}
        self._events: dict[str, list[Callable[..., None]]] = {}
        self._stamp_s = 1000.0
        self._lock = threading.Lock()
        self._halt = threading.Event()
        self._thread: threading.Thread | None = None
        self.Ros, self.Topic, self.Service = _ros(self), _topic(self), _service(self)
        self.Message = self.ServiceRequest = dict

    # -- the robot side --------------------------------------------------------------------

    def publish_odometry(self) -> None:
        """The controller publishes one odometry message (stamp 10 ms after the last)."""
        if not (self._odometry and self.connected):
            return
        self._stamp_s += 0.01
        message = odometry_message(*self.pose, self._stamp_s)
        for callback in list(self._callbacks.get(ODOM_TOPIC, ())):
            callback(message)

    def stream_odometry(self, rate_hz: float) -> None:
        """Publish odometry at ``rate_hz`` from a thread until :meth:`stop_streaming`, on a
        fixed schedule (a starved thread catches up rather than drifting slow)."""
        period = 1.0 / rate_hz

        def run() -> None:
            next_due = time.monotonic() + period
            while not self._halt.wait(max(0.0, next_due - time.monotonic())):
                self.publish_odometry()
                next_due += period

        self._thread = threading.Thread(target=run, name="odometry-emulator", daemon=True)
        self._thread.start()

    def stop_streaming(self) -> None:
        self._halt.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        self._halt.clear()

    def drop(self) -> None:
        """The WebSocket connection is lost: ``close`` is emitted; publishes wait from now."""
        self.connected = False
        for callback in self._events.get("close", ()):
            callback(None)

    def reconnect(self) -> None:
        """roslibpy's reconnecting factory is ready again: everything that waited goes out."""
        self.connected = True
        with self._lock:
            self.delivered += self.waiting
            self.waiting = []

    def _send(self, topic: str, message: dict[str, Any]) -> None:
        with self._lock:
            (self.delivered if self.connected else self.waiting).append((topic, message))


def _ros(lib: RosbridgeEmulator) -> type:
    class Ros:
        def __init__(self, host: str, port: int):
            lib.calls.append(("Ros", host, port))

        @property
        def is_connected(self) -> bool:
            return lib.connected

        def run(self, timeout: float) -> None:
            lib.calls.append(("run", timeout))
            if lib._connect_error is not None:
                raise lib._connect_error

        def on(self, event: str, callback: Callable[..., None]) -> None:
            lib._events.setdefault(event, []).append(callback)

        def get_topics(self) -> list[str]:
            lib.calls.append(("get_topics",))
            return list(lib.published_topics)

        def close(self) -> None:
            lib.calls.append(("close",))

    return Ros


def _topic(lib: RosbridgeEmulator) -> type:
    class Topic:
        def __init__(self, ros: Any, name: str, message_type: str):
            self.name = name
            lib.calls.append(("Topic", name, message_type))

        def advertise(self) -> None:
            lib.calls.append(("advertise", self.name))

        def unadvertise(self) -> None:
            lib.calls.append(("unadvertise", self.name))

        def publish(self, message: dict[str, Any]) -> None:
            lib.calls.append(("publish", self.name, message))
            lib._send(self.name, message)

        def subscribe(self, callback: Callable[[dict[str, Any]], None]) -> None:
            lib.calls.append(("subscribe", self.name))
            lib._callbacks.setdefault(self.name, []).append(callback)
            if self.name == ODOM_TOPIC:
                lib.publish_odometry()  # a latched first message

        def unsubscribe(self) -> None:
            lib.calls.append(("unsubscribe", self.name))
            lib._callbacks.pop(self.name, None)

    return Topic


def _service(lib: RosbridgeEmulator) -> type:
    class Service:
        def __init__(self, ros: Any, name: str, service_type: str):
            self.name = name

        def call(self, request: dict[str, Any], timeout: float | None = None) -> dict[str, Any]:
            lib.calls.append(("service", self.name, dict(request)))
            if self.name != "/rosapi/subscribers":
                raise RuntimeError(f"no service {self.name}")
            topic = request["topic"]
            return {
                "subscribers": ["/robot/robotnik_base_control"] if topic in lib.subscribed else []
            }

    return Service
