"""In-process stand-in for ur_rtde and a UR e-Series controller, for dry runs and tests.

It behaves as ur_rtde's sources say the real library and controller do (see
:mod:`balancebot.drivers.ur`): ``speedJ`` keeps the arm moving at the last joint rates until
``speedStop``; an armed watchdog that is not kicked at its minimum frequency stops the program
and the arm (and ``stopScript`` removes it); the receive interface serves a cached state whose
controller timestamp advances in 1/500 s steps; ``getFtRawWrench`` raises on PolyScope older
than 5.9, as ur_rtde's recipe leaves ``ft_raw_wrench`` out there. Fault variants:
:meth:`RtdeEmulator.freeze_receive` (the receive link dies: getters keep returning the cached
state, ``isConnected()`` is False), an old ``polyscope``, and ``reachable=False``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np

from balancebot.drivers.ur import RtdeLibrary, parse_polyscope_version

CONTROLLER_PERIOD_S = 0.002  # e-Series RTDE runs at 500 Hz
WrenchFn = Callable[[np.ndarray], np.ndarray]  # arm q (6,) -> flange wrench (6,) N, N·m


class RtdeEmulator:
    """One emulated controller; :meth:`library` gives the factories :class:`URArm` takes.

    ``q0`` (6,) [rad] is the arm's start; ``wrench(q)`` what the flange sensor reads; time is
    ``now()`` [s]. ``watchdog_trips`` counts programs the watchdog stopped.
    """

    def __init__(
        self,
        q0: Sequence[float] | np.ndarray,
        *,
        polyscope: str = "5.11.1",
        wrench: WrenchFn | None = None,
        reachable: bool = True,
        now: Callable[[], float] = time.monotonic,
    ):
        self.q = np.array(q0, dtype=float)
        self.qd = np.zeros(6)
        self.polyscope = polyscope
        self.reachable = reachable
        self.calls: list[str] = []
        self.watchdog_trips = 0
        self._wrench = wrench if wrench is not None else (lambda q: np.zeros(6))
        self._now = now
        self._t0 = self._t = now()
        self._running = False  # the control script
        self._watchdog_s: float | None = None
        self._kicked_at = self._t
        self._frozen: tuple[float, np.ndarray, np.ndarray] | None = None

    def library(self) -> RtdeLibrary:
        return RtdeLibrary(self._open_control, self._open_receive, self._version)

    @property
    def running(self) -> bool:
        """True while the control script runs (uploaded, not stopped, watchdog not tripped)."""
        self._advance()
        return self._running

    def freeze_receive(self) -> None:
        """The receive connection fails: getters return the last state, isConnected() False."""
        self._advance()
        self._frozen = (self._timestamp(), self.q.copy(), self.qd.copy())

    # -- controller time and motion --------------------------------------------------------

    def _timestamp(self) -> float:
        return (self._t - self._t0) // CONTROLLER_PERIOD_S * CONTROLLER_PERIOD_S

    def _advance(self) -> None:
        """Integrate the joint rates up to now; the watchdog stops the program when it trips."""
        now = self._now()
        until = now
        if self._running and self._watchdog_s is not None:
            deadline = self._kicked_at + self._watchdog_s
            if deadline < now:
                until = max(deadline, self._t)
        self.q = self.q + self.qd * (until - self._t)
        if until < now:
            self._running, self.qd, self._watchdog_s = False, np.zeros(6), None
            self.watchdog_trips += 1
        self._t = now

    def _version(self, host: str) -> str:
        self._refuse_if_unreachable()
        return f"URSoftware {self.polyscope}.0 (emulated)"

    def _refuse_if_unreachable(self) -> None:
        if not self.reachable:
            raise RuntimeError("Connection refused")

    def _open_control(self, host: str, frequency: float) -> _Control:
        self._refuse_if_unreachable()
        self._running = True  # ur_rtde uploads and starts its control script
        return _Control(self, 1.0 / frequency)

    def _open_receive(self, host: str, frequency: float) -> _Receive:
        self._refuse_if_unreachable()
        return _Receive(self)


class _Control:
    """RTDEControlInterface calls the drivers use."""

    def __init__(self, rtde: RtdeEmulator, dt: float):
        self._rtde, self._dt = rtde, dt

    def speedJ(self, qd: Sequence[float], acceleration: float, time_s: float) -> bool:
        rtde = self._rtde
        rtde._advance()
        if not rtde._running:
            return False
        rtde.qd = np.asarray(qd, dtype=float)
        return True

    def speedStop(self, acceleration: float) -> bool:
        self._rtde.calls.append("speedStop")
        self._rtde._advance()
        self._rtde.qd = np.zeros(6)
        return True

    def stopScript(self) -> None:
        rtde = self._rtde
        rtde.calls.append("stopScript")
        rtde._advance()
        rtde._running, rtde.qd, rtde._watchdog_s = False, np.zeros(6), None

    def setWatchdog(self, min_frequency: float) -> bool:
        rtde = self._rtde
        rtde.calls.append("setWatchdog")
        rtde._advance()
        rtde._watchdog_s, rtde._kicked_at = 1.0 / min_frequency, rtde._t
        return rtde._running

    def kickWatchdog(self) -> bool:
        rtde = self._rtde
        rtde._advance()
        rtde._kicked_at = rtde._t
        return rtde._running

    def initPeriod(self) -> float:
        return time.monotonic()

    def waitPeriod(self, start: float) -> None:
        time.sleep(max(0.0, start + self._dt - time.monotonic()))

    def disconnect(self) -> None:
        self._rtde.calls.append("disconnect")


class _Receive:
    """RTDEReceiveInterface getters over the emulator's (possibly frozen) state."""

    def __init__(self, rtde: RtdeEmulator):
        self._rtde = rtde

    def _state(self) -> tuple[float, np.ndarray, np.ndarray]:
        rtde = self._rtde
        if rtde._frozen is not None:
            return rtde._frozen
        rtde._advance()
        return rtde._timestamp(), rtde.q, rtde.qd

    def isConnected(self) -> bool:
        return self._rtde._frozen is None

    def getTimestamp(self) -> float:
        return self._state()[0]

    def getActualQ(self) -> list[float]:
        return self._state()[1].tolist()

    def getActualQd(self) -> list[float]:
        return self._state()[2].tolist()

    def getFtRawWrench(self) -> list[float]:
        version = parse_polyscope_version(self._rtde.polyscope)
        if version is None or version < (5, 9):
            raise RuntimeError("unable to get state data for specified key: ft_raw_wrench")
        return np.asarray(self._rtde._wrench(self._state()[1]), dtype=float).tolist()

    def disconnect(self) -> None:
        pass
