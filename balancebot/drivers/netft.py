"""ATI Net F/T client over UDP (RDT): a non-blocking WrenchSource for the control loop.

Readings are the raw sensor wrench in the sensor frame S, ``[f (N); tau (N·m)]``, converted from
counts with the profile's counts_per_force / counts_per_torque, which the hardware start-up
checks against the sensor's own calibration (:func:`check_sensor_counts`). ``latest()`` never
raises: faults are counted in :class:`NetFTStats`.

The calibration is served at ``http://<sensor>/netftapi2.xml``: counts per force unit
``cfgcpf``, per torque unit ``cfgcpt``, the units ``scfgfu`` / ``scfgtu`` (ATI Ethernet Axia
manual §12.2; read the same way by ros-drivers' netft_rdt_driver and other Net F/T clients).
Counts per unit differ between sensors, calibrations and the units selected on the box.
"""

from __future__ import annotations

import contextlib
import select
import socket
import urllib.request
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from balancebot.core.errors import DriverError
from balancebot.core.interfaces import Clock, WrenchReading
from balancebot.core.profiles import NetftEndpoint
from balancebot.drivers import rdt

RECV_BYTES = 65536

# Multiply a value in the sensor's unit by this to get SI (N, N·m).
FORCE_UNIT_TO_N = {"N": 1.0, "kN": 1.0e3, "lbf": 4.4482216152605, "klbf": 4448.2216152605}
TORQUE_UNIT_TO_NM = {
    "Nm": 1.0,
    "N-m": 1.0,
    "Nmm": 1.0e-3,
    "N-mm": 1.0e-3,
    "kNm": 1.0e3,
    "lbf-in": 0.112984829027617,
    "lbf-ft": 1.3558179483314,
}


@dataclass(frozen=True)
class NetFTStats:
    """Stream health since the last start: counts of records and datagrams."""

    received: int  # in-order records with status 0
    lost: int  # records missing from rdt_sequence gaps
    out_of_order: int  # duplicate or late records (dropped)
    faults: int  # records with a non-zero status (never returned as readings)
    malformed: int  # datagrams that were not valid RDT responses
    socket_errors: int  # receive errors (e.g. ICMP port unreachable)
    last_fault: str  # describe_status() of the last faulted record, "" if none


@dataclass(frozen=True)
class CountsPerUnit:
    """Sensor calibration scale: counts per N and counts per N·m; the units the box is set to
    and its product name, as netftapi2.xml states them."""

    counts_per_force: float
    counts_per_torque: float
    force_unit: str = "N"
    torque_unit: str = "Nm"
    product: str = ""


class NetFTClient:
    """RDT client of one Net F/T box (``endpoint.host:endpoint.port``, default port 49152).

    The UDP socket is connected to the sensor, so only its datagrams are read. ``start()``
    resends the start command until data arrives (UDP may drop it); entering the context
    manager starts the stream, leaving it sends stop and closes the socket.
    """

    def __init__(
        self,
        endpoint: NetftEndpoint,
        clock: Clock,
        *,
        start_attempts: int = 10,
        start_wait_s: float = 0.1,
        command: rdt.Command = rdt.Command.START_REALTIME,
    ):
        if command not in (rdt.Command.START_REALTIME, rdt.Command.START_BUFFERED):
            raise ValueError(f"{command!r} is not a start command")
        self._endpoint, self._clock = endpoint, clock
        self._start_attempts = start_attempts
        self._start_wait_s = start_wait_s
        self._command = command
        self._scale = np.array(
            [endpoint.counts_per_force] * 3 + [endpoint.counts_per_torque] * 3, dtype=float
        )
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.connect((endpoint.host, endpoint.port))
        except OSError as err:
            self._sock.close()
            raise DriverError(f"Net F/T at {self.address}: cannot open UDP socket: {err}") from err
        self._sock.setblocking(False)
        self._closed = False
        self._reset_stats()

    @property
    def address(self) -> str:
        return f"{self._endpoint.host}:{self._endpoint.port}"

    @property
    def local_address(self) -> tuple[str, int]:
        """The socket's own (interface, UDP port), connected to the sensor's address."""
        host, port = self._sock.getsockname()
        return str(host), int(port)

    @property
    def stats(self) -> NetFTStats:
        return NetFTStats(
            self._received,
            self._lost,
            self._out_of_order,
            self._faults,
            self._malformed,
            self._socket_errors,
            self._last_fault,
        )

    def start(self) -> None:
        """Start streaming; DriverError when no data after ``start_attempts`` requests."""
        self._reset_stats()
        for _ in range(self._start_attempts):
            self._send(rdt.pack_request(self._command))
            readable, _, _ = select.select([self._sock], [], [], self._start_wait_s)
            if readable and self._data_waiting():
                return
        raise DriverError(
            f"Net F/T at {self.address}: no RDT data after {self._start_attempts} start requests; "
            "check the sensor's IP address, power and that RDT output is enabled in its web page"
        )

    def bias(self) -> None:
        """Software bias (tare): the sensor subtracts its current reading from later ones."""
        self._send(rdt.pack_request(rdt.Command.BIAS))

    def latest(self) -> WrenchReading | None:
        """Drain the socket; newest good reading, None when nothing new or the newest is faulted."""
        newest: rdt.RdtRecord | None = None
        for datagram in self._drain():
            try:
                records = rdt.parse_records(datagram)
            except rdt.RdtParseError:
                self._malformed += 1
                continue
            for record in records:
                if self._accept(record):
                    newest = record
        if newest is None or newest.status != 0:
            return None
        wrench_S = np.asarray(newest.counts, dtype=float) / self._scale
        return WrenchReading(t=self._clock.now(), counter=newest.rdt_sequence, wrench_S=wrench_S)

    def stop(self) -> None:
        """Send the stop command (harmless when not streaming)."""
        if not self._closed:
            self._send(rdt.pack_request(rdt.Command.STOP))

    def close(self) -> None:
        """Stop streaming and close the socket; safe to call more than once."""
        if self._closed:
            return
        with contextlib.suppress(DriverError):  # the socket goes away anyway
            self.stop()
        self._closed = True
        self._sock.close()

    def __enter__(self) -> NetFTClient:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _reset_stats(self) -> None:
        self._last_sequence: int | None = None
        self._received = self._lost = self._out_of_order = 0
        self._faults = self._malformed = self._socket_errors = 0
        self._last_fault = ""

    def _send(self, request: bytes) -> None:
        try:
            self._sock.send(request)
        except OSError as err:
            raise DriverError(f"Net F/T at {self.address}: cannot send: {err}") from err

    def _data_waiting(self) -> bool:
        """True when a datagram is queued (peeked, not consumed); ICMP errors count as none."""
        try:
            self._sock.recv(1, socket.MSG_PEEK)
        except BlockingIOError:
            return False
        except OSError:
            self._socket_errors += 1
            return False
        return True

    def _drain(self) -> list[bytes]:
        datagrams: list[bytes] = []
        while True:
            try:
                datagrams.append(self._sock.recv(RECV_BYTES))
            except BlockingIOError:
                return datagrams
            except OSError:
                self._socket_errors += 1
                return datagrams

    def _accept(self, record: rdt.RdtRecord) -> bool:
        """Update sequence and fault counters; False for a duplicate or out-of-order record."""
        if self._last_sequence is not None:
            step = rdt.sequence_step(self._last_sequence, record.rdt_sequence)
            if step <= 0:
                self._out_of_order += 1
                return False
            self._lost += step - 1
        self._last_sequence = record.rdt_sequence
        if record.status != 0:
            self._faults += 1
            self._last_fault = rdt.describe_status(record.status)
        else:
            self._received += 1
        return True


def parse_netftapi2(xml_text: str) -> CountsPerUnit:
    """Counts per N and per N·m from the sensor's ``netftapi2.xml`` (cfgcpf/cfgcpt, scfgfu/scfgtu).

    The sensor states counts per *its* configured unit; they are rescaled to SI here.
    """
    try:
        root = ET.fromstring(xml_text)
    except ET.ParseError as err:
        raise DriverError(f"netftapi2.xml is not valid XML: {err}") from None

    def field(tag: str) -> str:
        element = root.find(f".//{tag}")
        text = None if element is None else element.text
        if text is None or not text.strip():
            raise DriverError(f"netftapi2.xml has no <{tag}>")
        return text.strip()

    force_unit, torque_unit = field("scfgfu"), field("scfgtu")
    if force_unit not in FORCE_UNIT_TO_N or torque_unit not in TORQUE_UNIT_TO_NM:
        raise DriverError(
            f"netftapi2.xml units {force_unit!r}/{torque_unit!r} are not supported; "
            "set the sensor to N and Nm in its web page"
        )
    try:
        cpf, cpt = float(field("cfgcpf")), float(field("cfgcpt"))
    except ValueError as err:
        raise DriverError(f"netftapi2.xml counts per unit are not numbers: {err}") from None
    if cpf <= 0 or cpt <= 0:
        raise DriverError(f"netftapi2.xml counts per unit must be positive, got {cpf}, {cpt}")
    product = root.find(".//prodname")
    return CountsPerUnit(
        counts_per_force=cpf / FORCE_UNIT_TO_N[force_unit],
        counts_per_torque=cpt / TORQUE_UNIT_TO_NM[torque_unit],
        force_unit=force_unit,
        torque_unit=torque_unit,
        product=(product.text or "").strip() if product is not None else "",
    )


def fetch_counts_per_unit(
    host: str, *, http_port: int = 80, timeout_s: float = 2.0
) -> CountsPerUnit:
    """Read ``http://host/netftapi2.xml`` from the sensor and parse its counts per unit."""
    url = f"http://{host}:{http_port}/netftapi2.xml"
    try:
        with urllib.request.urlopen(url, timeout=timeout_s) as response:
            text = response.read().decode("utf-8", errors="replace")
    except OSError as err:
        raise DriverError(f"cannot read {url}: {err}; is the Net F/T reachable?") from err
    return parse_netftapi2(text)


# Relative: the sensor states whole counts per its unit (1 in 1e5 for counts per lbf-in); units
# differ by factors of 1000 and calibrations by percent.
COUNTS_TOLERANCE = 1e-4


def counts_mismatch(endpoint: NetftEndpoint, counts: CountsPerUnit) -> str:
    """'' when the profile's counts per unit are the sensor's, else what differs and what to do."""
    profile = (endpoint.counts_per_force, endpoint.counts_per_torque)
    sensor = (counts.counts_per_force, counts.counts_per_torque)
    if all(abs(p - s) <= COUNTS_TOLERANCE * s for p, s in zip(profile, sensor, strict=True)):
        return ""
    return (
        f"the sensor's calibration gives {sensor[0]:g} counts/N and {sensor[1]:g} counts/N·m "
        f"(netftapi2.xml, units {counts.force_unit} and {counts.torque_unit}), the profile "
        f"drivers.netft.counts_per_force = {profile[0]:g} and counts_per_torque = "
        f"{profile[1]:g}: put the sensor's values in the profile, or select the calibration "
        "and units it was made for in the sensor's web page"
    )


def check_sensor_counts(endpoint: NetftEndpoint, *, timeout_s: float = 2.0) -> CountsPerUnit:
    """Read the sensor's calibration; DriverError naming both values when the profile differs."""
    counts = fetch_counts_per_unit(endpoint.host, http_port=endpoint.http_port, timeout_s=timeout_s)
    problem = counts_mismatch(endpoint, counts)
    if problem:
        raise DriverError(f"Net F/T at {endpoint.host}: {problem}")
    return counts
