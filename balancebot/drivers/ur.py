"""UR e-Series arm over RTDE (ur_rtde): joint velocity streaming, loop pacing, flange wrench.

ur_rtde is optional (``pip install balancebot[hardware]``); it is imported only when no
interface factories are injected. Joint order and units as the controller reports them:
base, shoulder, elbow, wrist 1–3, rad and rad/s.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from balancebot.closing import Closing
from balancebot.errors import DriverError
from balancebot.interfaces import Clock, WrenchReading
from balancebot.profiles import ControlSection, LimitsSection, UrEndpoint

# (hostname, frequency [Hz]) -> RTDEControlInterface / RTDEReceiveInterface (or a stand-in)
InterfaceFactory = Callable[[str, float], Any]


def rtde_factories() -> tuple[InterfaceFactory, InterfaceFactory]:
    """The real ur_rtde constructors; DriverError when the package is not installed."""
    try:
        import rtde_control
        import rtde_receive
    except ImportError as err:
        raise DriverError(
            f"the UR arm needs ur_rtde ({err}): install balancebot[hardware]"
        ) from None
    return rtde_control.RTDEControlInterface, rtde_receive.RTDEReceiveInterface


class URArm(Closing):
    """UR arm streamed with ``speedJ`` at ``control.rate_hz``; stops on every exit path.

    ``stop()`` (also from ``close()`` and the context manager) sends ``speedStop(a)`` then
    ``stopScript()`` exactly once, with a = ``limits.arm_acceleration`` [rad/s²]. After it,
    ``command()`` raises: a new URArm reconnects.
    """

    def __init__(
        self,
        endpoint: UrEndpoint,
        limits: LimitsSection,
        control: ControlSection,
        *,
        control_factory: InterfaceFactory | None = None,
        receive_factory: InterfaceFactory | None = None,
    ):
        if control_factory is None or receive_factory is None:
            control_factory, receive_factory = rtde_factories()
        self._host = endpoint.host
        self._acceleration = limits.arm_acceleration
        self.dt = control.dt
        self.receive_interface = self._connect(receive_factory, control.rate_hz, "receive")
        try:
            self.control_interface = self._connect(control_factory, control.rate_hz, "control")
        except DriverError:
            self.receive_interface.disconnect()
            raise
        self._stopped = False
        self._closed = False

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        """(q [rad], qd [rad/s]), each (6,), measured by the controller."""
        try:
            q = np.asarray(self.receive_interface.getActualQ(), dtype=float)
            qd = np.asarray(self.receive_interface.getActualQd(), dtype=float)
        except Exception as err:  # ur_rtde raises RuntimeError and pybind11 types
            raise DriverError(f"UR at {self._host}: reading the joint state failed: {err}") from err
        if q.shape != (6,) or qd.shape != (6,):
            raise DriverError(f"UR at {self._host}: expected 6 joints, got {q.shape}, {qd.shape}")
        return q, qd

    def command(self, qd: np.ndarray) -> None:
        """Stream joint rates qd (6,) [rad/s]: ``speedJ(qd, arm_acceleration, dt)``."""
        if self._stopped:
            raise DriverError(f"UR at {self._host}: the arm was stopped; reconnect to move again")
        qd = np.asarray(qd, dtype=float)
        if qd.shape != (6,) or not np.all(np.isfinite(qd)):
            raise DriverError(f"UR at {self._host}: refusing joint rates {qd!r}")
        try:  # positional: the binding's keyword names differ between ur_rtde versions
            accepted = self.control_interface.speedJ(qd.tolist(), self._acceleration, self.dt)
        except Exception as err:
            raise DriverError(f"UR at {self._host}: speedJ failed: {err}") from err
        if accepted is False:
            raise DriverError(
                f"UR at {self._host}: speedJ was rejected; is the control script still running "
                "(protective stop, program stopped from the pendant)?"
            )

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

    def close(self) -> None:
        """Stop, then disconnect both RTDE interfaces; safe to call more than once."""
        if self._closed:
            return
        self._closed = True
        try:
            self.stop()
        finally:
            self.control_interface.disconnect()
            self.receive_interface.disconnect()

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
    ``counter`` counts distinct controller timestamps; ``latest()`` never raises: receive
    errors are counted in ``errors`` and give None.
    """

    def __init__(self, arm: URArm, clock: Clock):
        self._receive = arm.receive_interface
        self._clock = clock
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
