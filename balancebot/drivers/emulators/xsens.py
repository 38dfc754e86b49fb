"""The synthetic person (:mod:`balancebot.drivers.emulators.synthetic_person`) streamed as
real Xsens MVN datagrams over UDP (loopback default): types 02, 20 and 24 per sample, with
the faults a real stream shows on demand (malformed datagrams, other types, centimetres,
Y-up, the legacy header).
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Sequence
from typing import Literal

import numpy as np

from balancebot.core.closing import Closing
from balancebot.core.errors import DriverError
from balancebot.drivers.emulators.synthetic_person import SyntheticPerson
from balancebot.drivers.mvn import (
    MAX_DATAGRAM_SIZE,
    TIME_CODE,
    SegmentPose,
    build_center_of_mass,
    build_datagram,
    build_joint_angles,
    build_pose_quaternion,
    with_legacy_header,
)


class XsensEmulator(Closing):
    """Sends a :class:`SyntheticPerson` to ``host:port`` as MVN datagrams at ``rate_hz``.

    Sample ``n`` (counter ``first_counter + n``) shows the person at ``t = n / rate_hz``.
    ``garbage_every``/``other_types_every`` = N > 0 add one malformed datagram / one time-code
    datagram (type 25) every N samples. ``units="cm"`` sends positions (02, 24) in centimetres,
    as some MVN versions do. ``up="y"`` sends the world Y-up, (x, y, z) of W as (y, z, x), the
    inverse of the Y-up to Z-up mapping of Xsens' example parser (``convertFromYupToZup``).
    ``legacy_header`` zeroes header bytes 17-23 as MVN versions before 2018 do.
    ``source`` binds the sending socket to a local address.
    """

    def __init__(
        self,
        person: SyntheticPerson,
        host: str = "127.0.0.1",
        port: int = 9763,
        rate_hz: float = 240.0,
        garbage_every: int = 0,
        *,
        other_types_every: int = 0,
        units: Literal["m", "cm"] = "m",
        up: Literal["z", "y"] = "z",
        legacy_header: bool = False,
        first_counter: int = 0,
        max_datagram_size: int = MAX_DATAGRAM_SIZE,
        source: str = "",
    ):
        if rate_hz <= 0:
            raise ValueError(f"rate_hz must be positive, got {rate_hz}")
        self.person = person
        self.rate_hz = rate_hz
        self.first_counter = first_counter
        self.counter = first_counter  # the next sample to send
        self._garbage_every = garbage_every
        self._other_types_every = other_types_every
        self._position_scale = {"m": 1.0, "cm": 100.0}[units]
        self._axes = {"z": [0, 1, 2], "y": [1, 2, 0]}[up]  # W components sent as x, y, z
        self._legacy_header = legacy_header
        self._max_datagram_size = max_datagram_size
        try:
            self._target = (socket.gethostbyname(host), port)
        except OSError as err:
            raise DriverError(f"cannot resolve the Xsens emulator target {host!r}: {err}") from None
        self._socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if source:
            try:
                self._socket.bind((source, 0))
            except OSError as err:
                self._socket.close()
                raise DriverError(f"cannot send from {source}: {err.strerror or err}") from None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def sample_time(self, counter: int) -> float:
        """Time [s] of the person shown by the sample with this counter."""
        return (counter - self.first_counter) / self.rate_hz

    def reset_counter(self, counter: int) -> None:
        """Restart the sample counter at ``counter`` (as MVN does on a new recording); the
        person's motion goes on where it was."""
        self.first_counter += counter - self.counter
        self.counter = counter

    def sample_datagrams(self, counter: int) -> list[bytes]:
        """The type 02, 20 and 24 datagrams of one sample, in that order."""
        t = self.sample_time(counter)
        person, scale, axes = self.person, self._position_scale, self._axes
        stamp = {"time_code_ms": int(t * 1000) & 0xFFFFFFFF}

        i, j, k = axes

        def sent(v_W: Sequence[float] | np.ndarray) -> tuple[float, float, float]:
            return float(v_W[i]) * scale, float(v_W[j]) * scale, float(v_W[k]) * scale

        segments = [
            SegmentPose(
                s.segment_id,
                sent(s.position),
                (
                    s.quaternion_wxyz[0],
                    s.quaternion_wxyz[1 + i],
                    s.quaternion_wxyz[1 + j],
                    s.quaternion_wxyz[1 + k],
                ),
            )
            for s in person.segment_poses(t)
        ]
        datagrams = [
            *build_pose_quaternion(
                counter, segments, max_datagram_size=self._max_datagram_size, **stamp
            ),
            *build_joint_angles(
                counter,
                person.joint_angles(t),
                max_datagram_size=self._max_datagram_size,
                **stamp,
            ),
            build_center_of_mass(
                counter,
                sent(person.com_W(t)),
                sent(person.com_vel_W(t)),
                sent(person.com_acc_W(t)),
                **stamp,
            ),
        ]
        return [with_legacy_header(d) for d in datagrams] if self._legacy_header else datagrams

    def send_sample(self) -> int:
        """Send the next sample (plus any scheduled extra datagrams); return its counter."""
        counter = self.counter
        datagrams = self.sample_datagrams(counter)
        n = counter - self.first_counter + 1
        if self._garbage_every and n % self._garbage_every == 0:
            datagrams.append(_garbage(n // self._garbage_every, datagrams[0]))
        if self._other_types_every and n % self._other_types_every == 0:
            text = time.strftime("%H:%M:%S", time.gmtime(self.sample_time(counter))) + ".000"
            payload = len(text).to_bytes(4, "big") + text.encode("ascii")
            datagrams.append(build_datagram(TIME_CODE, counter, payload))
        for datagram in datagrams:
            try:
                self._socket.sendto(datagram, self._target)
            except OSError as err:
                host, port = self._target
                raise DriverError(f"cannot send MVN datagrams to {host}:{port}: {err}") from None
        self.counter = (counter + 1) & 0xFFFFFFFF
        return counter

    def run(self, duration_s: float | None = None) -> int:
        """Stream in real time for ``duration_s`` (None: until :meth:`stop`); samples sent."""
        period = 1.0 / self.rate_hz
        total = None if duration_s is None else round(duration_s * self.rate_hz)
        start = time.monotonic()
        sent = 0
        while not self._stop.is_set() and (total is None or sent < total):
            self.send_sample()
            sent += 1
            delay = start + sent * period - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)
        return sent

    def start(self) -> None:
        """Stream from a background thread (tests only; the control loop never uses threads)."""
        if self._thread is not None:
            raise RuntimeError("the emulator is already streaming")
        self._thread = threading.Thread(target=self.run, name="xsens-emulator", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the background stream, if any; safe to call more than once."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        self._stop.clear()

    def close(self) -> None:
        self.stop()
        self._socket.close()


def _garbage(index: int, valid: bytes) -> bytes:
    """A malformed datagram, cycling through the ways a stream goes wrong."""
    kinds = (
        b"not an MVN datagram",  # shorter than the header
        b"XXXX" + valid[4:],  # bad identifier
        valid[:-5],  # truncated: payload size field disagrees
        valid[:28] + b"\x7f\xc0\x00\x00" + valid[32:],  # NaN as the first segment's x
    )
    return kinds[index % len(kinds)]
