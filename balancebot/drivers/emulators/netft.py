"""Loopback Net F/T emulator answering the RDT protocol, for tests and bench runs without a sensor.

It listens on UDP ``host:port`` and, on a start command, streams records to the requester at
``rate_hz`` records per second (one per datagram in real-time mode, ``records_per_packet`` in
buffered mode). The wrench is a function of the time since ``run()`` began, ``[f (N); tau (N·m)]``
in the sensor frame S, sent in counts; bias subtracts the current wrench from later records.
Faults can be injected: lost start commands, dropped records (sequence gaps), a status code, and
a stuck reading. ``serve_calibration`` also serves ``netftapi2.xml`` over HTTP on the same host
(:attr:`NetFTEmulator.http_port`) with the counts per unit and the units of ``units``, as the
sensor's web server does; other calibrations are other counts or units.
"""

from __future__ import annotations

import http.server
import select
import socket
import threading
import time
from collections.abc import Callable

import numpy as np

from balancebot.core.errors import DriverError
from balancebot.drivers import rdt
from balancebot.drivers.netft import FORCE_UNIT_TO_N, TORQUE_UNIT_TO_NM

MAX_CATCH_UP = 10  # records of backlog sent at once before the schedule is reset
WrenchFn = Callable[[float], np.ndarray]  # t [s] since run() began -> wrench_S (6,) N, N·m


def zero_wrench(t: float) -> np.ndarray:
    return np.zeros(6)


def netftapi2_xml(
    counts_per_force: float, counts_per_torque: float, units: tuple[str, str] = ("N", "Nm")
) -> str:
    """The calibration part of a netftapi2.xml: counts per *its* units (given per N, N·m)."""
    force_unit, torque_unit = units
    cpf = counts_per_force * FORCE_UNIT_TO_N[force_unit]
    cpt = counts_per_torque * TORQUE_UNIT_TO_NM[torque_unit]
    return (
        '<?xml version="1.0"?><netft><prodname>Net F/T (emulated)</prodname>'
        f"<cfgcpf>{cpf:.0f}</cfgcpf><cfgcpt>{cpt:.0f}</cfgcpt>"
        f"<scfgfu>{force_unit}</scfgfu><scfgtu>{torque_unit}</scfgtu></netft>"
    )


class NetFTEmulator:
    """One-client RDT server; ``run(duration_s)`` blocks, ``start()``/``stop()`` use a thread."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 49152,
        *,
        rate_hz: float = 1000.0,
        counts_per_force: float = 1.0e6,
        counts_per_torque: float = 1.0e6,
        wrench: WrenchFn = zero_wrench,
        records_per_packet: int = 4,
        serve_calibration: bool = False,
        units: tuple[str, str] = ("N", "Nm"),
    ):
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind((host, port))
        except OSError as err:
            self._sock.close()
            raise DriverError(f"cannot bind the Net F/T emulator to {host}:{port}: {err}") from None
        self._period_s = 1.0 / rate_hz
        self._scale = np.array([counts_per_force] * 3 + [counts_per_torque] * 3)
        self._wrench = wrench
        self._records_per_packet = records_per_packet
        self._lock = threading.Lock()
        self._halt = threading.Event()
        self._thread: threading.Thread | None = None
        self._client: tuple[str, int] | None = None
        self._bias_counts = np.zeros(6, dtype=np.int64)
        self._t0 = time.monotonic()
        self._streaming = False
        self._mode = rdt.Command.START_REALTIME
        self._remaining = 0  # records left to send when a start asked for a finite count
        self._rdt_sequence = self._ft_sequence = 0
        self.commands: list[rdt.Command] = []  # every valid command received, in order
        self._ignore_starts = self._drop = self._status = 0
        self._stuck: tuple[int, int, int, int, int, int] | None = None
        self._http: http.server.HTTPServer | None = None
        if serve_calibration:
            self._serve(host, netftapi2_xml(counts_per_force, counts_per_torque, units))

    @property
    def http_port(self) -> int:
        """Port of the netftapi2.xml server (``serve_calibration``)."""
        if self._http is None:
            raise RuntimeError("the emulator serves no calibration")
        return self._http.server_address[1]

    @property
    def address(self) -> tuple[str, int]:
        """(host, port) actually bound; port 0 at construction picks a free one."""
        return self._sock.getsockname()

    def ignore_starts(self, n: int) -> None:
        """Act as if the next ``n`` start commands were lost on the wire."""
        with self._lock:
            self._ignore_starts = n

    def drop_records(self, n: int) -> None:
        """Skip sending the next ``n`` records (their rdt_sequence numbers are used up)."""
        with self._lock:
            self._drop = n

    def set_status(self, status: int) -> None:
        """Status code of the records from now on (0 = healthy)."""
        with self._lock:
            self._status = status

    def set_stuck(self, stuck: bool) -> None:
        """Freeze the counts at their current value (sequence numbers keep counting)."""
        with self._lock:
            self._stuck = self._counts(self._now()) if stuck else None

    def run(self, duration_s: float | None = None) -> None:
        """Serve until ``duration_s`` elapsed (None: until ``stop()`` or Ctrl-C)."""
        self._t0 = time.monotonic()
        deadline = None if duration_s is None else self._t0 + duration_s
        next_send = self._t0
        while not self._halt.is_set():
            now = time.monotonic()
            if deadline is not None and now >= deadline:
                return
            wait = max(0.0, next_send - now) if self._streaming else 0.05
            readable, _, _ = select.select([self._sock], [], [], min(wait, 0.05))
            if readable:
                data, sender = self._sock.recvfrom(64)
                if self._handle(data, sender):
                    next_send = time.monotonic()
            now = time.monotonic()
            if self._streaming and now >= next_send:
                due = 1 + int((now - next_send) / self._period_s)  # records due by now
                if due > MAX_CATCH_UP:  # stalled (e.g. a debugger): resume, do not flood
                    next_send, due = now, 1
                batches = -(-due // self._batch)  # whole datagrams
                next_send += self._period_s * self._send(self._batch * batches)

    def start(self) -> NetFTEmulator:
        """Serve in a background thread (tests only)."""
        self._halt.clear()
        self._thread = threading.Thread(target=self.run, name="netft-emulator", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the background thread and close the socket."""
        self._halt.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self._sock.close()
        if self._http is not None:
            self._http.shutdown()
            self._http.server_close()
            self._http = None

    def __enter__(self) -> NetFTEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _serve(self, host: str, xml: str) -> None:
        body = xml.encode("utf-8")

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_GET(self) -> None:  # noqa: N802 — the http.server hook
                found = self.path == "/netftapi2.xml"
                self.send_response(200 if found else 404)
                self.send_header("Content-Type", "text/xml")
                self.end_headers()
                if found:
                    self.wfile.write(body)

            def log_message(self, *args: object) -> None:
                pass

        self._http = http.server.ThreadingHTTPServer((host, 0), Handler)
        threading.Thread(target=self._http.serve_forever, name="netft-http", daemon=True).start()

    @property
    def _batch(self) -> int:
        return self._records_per_packet if self._mode == rdt.Command.START_BUFFERED else 1

    def _now(self) -> float:
        return time.monotonic() - self._t0

    def _counts(self, t: float) -> tuple[int, int, int, int, int, int]:
        raw = np.round(np.asarray(self._wrench(t), dtype=float) * self._scale).astype(np.int64)
        fx, fy, fz, tx, ty, tz = map(int, np.clip(raw - self._bias_counts, -(2**31), 2**31 - 1))
        return fx, fy, fz, tx, ty, tz

    def _handle(self, data: bytes, sender: tuple[str, int]) -> bool:
        """Apply one request; True when a stream (re)started."""
        try:
            command, sample_count = rdt.parse_request(data)
        except rdt.RdtParseError:
            return False
        self.commands.append(command)
        if command == rdt.Command.STOP:
            self._streaming = False
        elif command == rdt.Command.BIAS:
            with self._lock:
                self._bias_counts = self._bias_counts + np.asarray(self._counts(self._now()))
        elif command in (rdt.Command.START_REALTIME, rdt.Command.START_BUFFERED):
            with self._lock:
                if self._ignore_starts > 0:
                    self._ignore_starts -= 1
                    return False
            self._client, self._mode, self._streaming = sender, command, True
            self._remaining, self._rdt_sequence = sample_count, 0
            return True
        return False

    def _send(self, n: int) -> int:
        """Generate ``n`` records, send the undropped ones ``_batch`` per datagram; n generated."""
        records = []
        generated = 0
        with self._lock:
            for _ in range(n):
                generated += 1
                self._rdt_sequence = (self._rdt_sequence + 1) % rdt.SEQUENCE_MODULUS
                self._ft_sequence = (self._ft_sequence + 1) % rdt.SEQUENCE_MODULUS
                counts = self._stuck if self._stuck is not None else self._counts(self._now())
                if self._drop > 0:
                    self._drop -= 1
                else:
                    records.append(
                        rdt.RdtRecord(self._rdt_sequence, self._ft_sequence, self._status, counts)
                    )
                if self._remaining and self._rdt_sequence >= self._remaining:
                    self._streaming = False
                    break
        if self._client is not None:
            for i in range(0, len(records), self._batch):
                self._sock.sendto(rdt.pack_records(records[i : i + self._batch]), self._client)
        return generated
