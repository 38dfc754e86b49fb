"""UR e-Series arm over RTDE (ur_rtde): joint velocity streaming, loop pacing, flange wrench.

ur_rtde is optional (``pip install balancebot[hardware]``); it is imported only when no
:class:`RtdeLibrary` is injected. Joint order and units as the controller reports them:
base, shoulder, elbow, wrist 1–3, rad and rad/s.

What the code relies on, from ur_rtde's own sources (SDU Robotics ur_rtde; read in the public
mirror Lluisbo123/Copia-ur_rtde):

- ``scripts/rtde_control.script``: ``speedJ`` starts a script thread that re-issues ``speedj``
  with the last target until ``speedStop``; a silent client leaves the arm moving. Hence
  ``setWatchdog(min_frequency)`` at start-up and ``kickWatchdog()`` every tick
  (``include/ur_rtde/rtde_control_interface.h``: "the default action taken is to shutdown the
  control, if the watchdog is not kicked with the minimum frequency"; the script arms URScript's
  ``rtde_set_watchdog``, whose watchdogs are removed on program stop, URScript manual).
- ``src/rtde_receive_interface.cpp``: a receive thread copies each RTDE package into a cached
  robot state; on a receive error it disconnects and stops, and the getters keep returning the
  cached values without raising. ``isConnected()`` and the progress of ``getTimestamp()`` are
  therefore checked on every read.
- the same file adds ``ft_raw_wrench`` to the default recipe only when the controller is
  PolyScope 5.9 or newer (``major == 5 && minor >= 9``); on older controllers
  ``getFtRawWrench()`` raises "unable to get state data for specified key".
- the controller version comes from the dashboard server (``DashboardClient.polyscopeVersion``,
  reply "URSoftware 5.11.1.108318 (...)").
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from balancebot.core.closing import StoppingDevice
from balancebot.core.errors import DriverError
from balancebot.core.interfaces import Clock, WrenchReading
from balancebot.core.profiles import ControlSection, LimitsSection, UrEndpoint

# (hostname, frequency [Hz]) -> RTDEControlInterface / RTDEReceiveInterface (or a stand-in)
InterfaceFactory = Callable[[str, float], Any]
FLANGE_WRENCH_POLYSCOPE = (5, 9)  # first PolyScope whose RTDE publishes ft_raw_wrench


class RtdeLibrary(NamedTuple):
    """How to reach a controller: the two RTDE interfaces and the dashboard's version reply."""

    control: InterfaceFactory
    receive: InterfaceFactory
    polyscope_version: Callable[[str], str]  # hostname -> "URSoftware 5.11.1.108318 (...)"


def rtde_library() -> RtdeLibrary:
    """The real ur_rtde; DriverError when the package is not installed."""
    try:
        import dashboard_client
        import rtde_control
        import rtde_receive
    except ImportError as err:
        raise DriverError(
            f"the UR arm needs ur_rtde ({err}): install balancebot[hardware]"
        ) from None

    def polyscope_version(host: str) -> str:
        dashboard = dashboard_client.DashboardClient(host)
        dashboard.connect()
        try:
            return str(dashboard.polyscopeVersion())
        finally:
            dashboard.disconnect()

    return RtdeLibrary(
        rtde_control.RTDEControlInterface, rtde_receive.RTDEReceiveInterface, polyscope_version
    )


def parse_polyscope_version(reply: str) -> tuple[int, int, int] | None:
    """(major, minor, bugfix) from a dashboard reply like "URSoftware 5.11.1.108318 (...)"."""
    match = re.search(r"(\d+)\.(\d+)\.(\d+)", reply)
    return None if match is None else (int(match[1]), int(match[2]), int(match[3]))


class URArm(StoppingDevice):
    """UR arm streamed with ``speedJ`` at ``control.rate_hz``; stops on every exit path.

    :meth:`arm_watchdog` arms the controller's watchdog at ``endpoint.watchdog_hz`` (call it
    when everything else is connected, right before the loop's heartbeat starts: any longer
    silence trips it); ``command()`` refuses to move an arm whose watchdog is not armed and
    kicks it every call, so a hung, killed or unplugged control PC stops the arm by the
    controller's own means within 1/watchdog_hz. ``read()`` raises when the receive connection
    is down or the controller timestamp has not advanced for ``endpoint.state_stale_s`` (the
    cached state of a dead link). ``stop()`` (also from ``close()`` and the context manager)
    sends ``speedStop(a)`` then ``stopScript()`` exactly once, with a =
    ``limits.arm_acceleration`` [rad/s²]. After it, ``command()`` raises: a new URArm
    reconnects. ``now`` is the clock [s] the staleness is measured on.
    """

    def __init__(
        self,
        endpoint: UrEndpoint,
        limits: LimitsSection,
        control: ControlSection,
        *,
        rtde: RtdeLibrary | None = None,
        now: Callable[[], float] = time.monotonic,
    ):
        rtde = rtde_library() if rtde is None else rtde
        self._host = endpoint.host
        self._acceleration = limits.arm_acceleration
        self._state_stale_s = endpoint.state_stale_s
        self._now = now
        self.dt = control.dt
        self.watchdog_hz = endpoint.watchdog_hz
        self.polyscope_version = self._ask_version(rtde.polyscope_version)
        self.receive_interface = self._connect(rtde.receive, control.rate_hz, "receive")
        try:
            self.control_interface = self._connect(rtde.control, control.rate_hz, "control")
        except DriverError:
            self.receive_interface.disconnect()
            raise
        self._stopped = False
        self._timestamp: float | None = None
        self._timestamp_changed_at = now()
        self.watchdog_armed = False

    @property
    def host(self) -> str:
        return self._host

    @property
    def polyscope(self) -> tuple[int, int, int] | None:
        """(major, minor, bugfix) of the controller's PolyScope, None when not reported."""
        return parse_polyscope_version(self.polyscope_version)

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        """(q [rad], qd [rad/s]), each (6,), measured by the controller; DriverError when the
        receive link is down or its state stale."""
        receive = self.receive_interface
        try:
            connected = receive.isConnected()
            timestamp = float(receive.getTimestamp())
            q = np.asarray(receive.getActualQ(), dtype=float)
            qd = np.asarray(receive.getActualQd(), dtype=float)
        except Exception as err:  # ur_rtde raises RuntimeError and pybind11 types
            raise DriverError(f"UR at {self._host}: reading the joint state failed: {err}") from err
        if not connected:
            raise DriverError(
                f"UR at {self._host}: the RTDE receive connection is down (its getters return "
                "the last state received)"
            )
        now = self._now()
        if timestamp != self._timestamp:
            self._timestamp, self._timestamp_changed_at = timestamp, now
        elif now - self._timestamp_changed_at > self._state_stale_s:
            raise DriverError(
                f"UR at {self._host}: arm state stale: controller timestamp {timestamp:.3f} s "
                f"unchanged for {now - self._timestamp_changed_at:.3f} s "
                f"(drivers.ur.state_stale_s = {self._state_stale_s:g} s)"
            )
        if q.shape != (6,) or qd.shape != (6,):
            raise DriverError(f"UR at {self._host}: expected 6 joints, got {q.shape}, {qd.shape}")
        return q, qd

    def command(self, qd: np.ndarray) -> None:
        """Kick the watchdog, then stream joint rates qd (6,) [rad/s]:
        ``speedJ(qd, arm_acceleration, dt)``."""
        if self._stopped:
            raise DriverError(f"UR at {self._host}: the arm was stopped; reconnect to move again")
        qd = np.asarray(qd, dtype=float)
        if qd.shape != (6,) or not np.all(np.isfinite(qd)):
            raise DriverError(f"UR at {self._host}: refusing joint rates {qd!r}")
        if not self.watchdog_armed:
            raise DriverError(f"UR at {self._host}: refusing to move with the watchdog not armed")
        self.kick_watchdog()
        try:  # positional: the binding's keyword names differ between ur_rtde versions
            accepted = self.control_interface.speedJ(qd.tolist(), self._acceleration, self.dt)
        except Exception as err:
            raise DriverError(f"UR at {self._host}: speedJ failed: {err}") from err
        if accepted is False:
            raise DriverError(
                f"UR at {self._host}: speedJ was rejected; is the control script still running "
                "(protective stop, program stopped from the pendant)?"
            )

    def kick_watchdog(self) -> None:
        """``kickWatchdog()``; DriverError when the controller does not take it."""
        try:
            kicked = self.control_interface.kickWatchdog()
        except Exception as err:
            raise DriverError(f"UR at {self._host}: kicking the watchdog failed: {err}") from err
        if kicked is False:
            raise DriverError(f"UR at {self._host}: the controller refused the watchdog kick")

    def stop(self) -> None:
        """``speedStop(arm_acceleration)``, then ``stopScript()`` even if that failed; once."""
        if self._stopped:
            return
        self._stopped = True
        errors = []
        for call in (
            lambda: self.control_interface.speedStop(self._acceleration),
            self.control_interface.stopScript,
        ):
            try:
                call()
            except Exception as err:
                errors.append(err)
        if errors:
            raise DriverError(f"UR at {self._host}: stopping failed: {errors[0]}") from errors[0]

    def _disconnect(self) -> None:
        """Disconnect both RTDE interfaces (after the stop)."""
        self.control_interface.disconnect()
        self.receive_interface.disconnect()

    def _ask_version(self, polyscope_version: Callable[[str], str]) -> str:
        try:
            return polyscope_version(self._host)
        except Exception as err:  # the dashboard server (TCP 29999) is optional for motion
            return f"not reported ({err})"

    def arm_watchdog(self) -> None:
        """``setWatchdog(watchdog_hz)``; DriverError (and the arm closed) when refused."""
        try:
            armed = self.control_interface.setWatchdog(self.watchdog_hz)
        except Exception as err:
            armed, reason = False, f": {err}"
        else:
            reason = ""
        if armed is False:
            self.close()
            raise DriverError(
                f"UR at {self._host}: arming the controller watchdog at {self.watchdog_hz:g} Hz "
                f"failed{reason}; without it a silent control PC leaves the arm moving"
            )
        self.watchdog_armed = True

    def _connect(self, factory: InterfaceFactory, rate_hz: float, role: str) -> Any:
        try:
            return factory(self._host, rate_hz)
        except Exception as err:  # ur_rtde raises RuntimeError / boost system errors
            raise DriverError(
                f"cannot open the RTDE {role} interface to the UR at {self._host} (TCP 30004): "
                f"{err}; is the robot powered on, reachable, and in remote control mode?"
            ) from err


class URClock:
    """Loop clock paced by the controller period: ``initPeriod()``/``waitPeriod()`` at dt.

    ``now()`` is ``time.monotonic()`` [s]; ``wait()`` sleeps-and-spins the rest of the tick.
    """

    def __init__(self, arm: URArm):
        self._control = arm.control_interface
        self._tick_start = self._control.initPeriod()

    def now(self) -> float:
        return time.monotonic()

    def wait(self) -> None:
        self._control.waitPeriod(self._tick_start)
        self._tick_start = self._control.initPeriod()


class URFlangeWrench:
    """WrenchSource from the e-Series wrist sensor: ``getFtRawWrench()`` of the receive interface.

    Frame: the tool flange (the built-in sensor's own frame), ``[f (N); tau (N·m)]``, raw, i.e.
    not compensated for the payload (unlike ``getActualTCPForce``, which is payload-compensated
    and expressed in the robot base frame). Confirm the axes with a push test on the handle.
    Needs PolyScope 5.9+ (DriverError at construction otherwise). ``counter`` counts distinct
    controller timestamps; ``latest()`` never raises: receive errors are counted in ``errors``
    and give None.
    """

    def __init__(self, arm: URArm, clock: Clock):
        self._receive = arm.receive_interface
        self._clock = clock
        self._require_flange_wrench(arm)
        self._last_timestamp: float | None = None
        self._counter = 0
        self.errors = 0

    def latest(self) -> WrenchReading | None:
        try:
            timestamp = float(self._receive.getTimestamp())
            wrench_flange = np.asarray(self._receive.getFtRawWrench(), dtype=float)
        except Exception:  # a dead RTDE link must not raise into the loop; staleness stops it
            self.errors += 1
            return None
        if wrench_flange.shape != (6,):
            self.errors += 1
            return None
        if timestamp == self._last_timestamp:
            return None
        self._last_timestamp = timestamp
        self._counter += 1
        return WrenchReading(t=self._clock.now(), counter=self._counter, wrench_S=wrench_flange)

    @staticmethod
    def _require_flange_wrench(arm: URArm) -> None:
        version = arm.polyscope
        try:
            arm.receive_interface.getFtRawWrench()
            published = True
        except Exception:  # "unable to get state data for specified key: ft_raw_wrench"
            published = False
        if not published or (version is not None and version < FLANGE_WRENCH_POLYSCOPE):
            raise DriverError(
                f'drivers.wrench = "ur" needs the flange wrench, which RTDE publishes from '
                f"PolyScope 5.9 on; the UR at {arm.host} reports {arm.polyscope_version!r}: "
                'update PolyScope or use drivers.wrench = "netft"'
            )
