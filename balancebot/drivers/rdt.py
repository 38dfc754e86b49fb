"""ATI Net F/T RDT (Raw Data Transfer) wire protocol: pure packing and parsing, no sockets.

Request, 8 bytes big-endian ``">HHI"``: header 0x1234, command, sample_count (0 = until stopped).
Response record, 36 bytes big-endian ``">III6i"``: rdt_sequence (1, 2, … per stream, wraps at
2³²), ft_sequence (internal sample number), status (0 = OK, else error bits), then Fx Fy Fz
Tx Ty Tz in counts. A buffered-mode datagram carries several consecutive records.
"""

from __future__ import annotations

import enum
import struct
from collections.abc import Iterable
from dataclasses import dataclass

from balancebot.core.errors import DriverError

HEADER = 0x1234
REQUEST = struct.Struct(">HHI")
RECORD = struct.Struct(">III6i")
SEQUENCE_MODULUS = 2**32


class Command(enum.IntEnum):
    """RDT command codes (Net F/T manual, table 10.1)."""

    STOP = 0x0000  # no reply
    START_REALTIME = 0x0002  # one record per datagram
    START_BUFFERED = 0x0003  # several records per datagram
    BIAS = 0x0042  # software bias (tare), no reply


class RdtParseError(DriverError):
    """A datagram that is not a valid RDT request or response."""


@dataclass(frozen=True)
class RdtRecord:
    """One response record; ``counts`` = (Fx, Fy, Fz, Tx, Ty, Tz) in sensor counts, frame S."""

    rdt_sequence: int
    ft_sequence: int
    status: int
    counts: tuple[int, int, int, int, int, int]


# System status code bits (Net F/T / Ethernet Axia manuals); bit 31 summarises the others.
STATUS_BITS: dict[int, str] = {
    31: "error (summary bit)",
    30: "CPU or RAM error",
    29: "digital board error",
    28: "analog board error",
    27: "serial link communication error",
    26: "program memory verification error",
    25: "halted on configuration errors",
    24: "settings validation error",
    23: "configuration incompatible with calibration",
    22: "network communication failure",
    21: "CAN communication error",
    20: "RDT communication error",
    19: "EtherNet/IP protocol failure",
    18: "DeviceNet protocol failure",
    17: "transducer saturation or A/D error",
    16: "monitor condition (threshold) latched",
    14: "watchdog timeout",
    13: "stack check error",
    12: "serial EEPROM failure",
    11: "serial flash failure",
    10: "analog board watchdog timeout",
    9: "strain gage excitation current too high",
    8: "strain gage excitation current too low",
    7: "artificial analog ground out of range",
    6: "analog board power supply too high",
    5: "analog board power supply too low",
    4: "serial link data unavailable",
    3: "reference voltage or power monitoring error",
    2: "internal temperature error",
    1: "HTTP protocol failure",
}


def pack_request(command: Command, sample_count: int = 0) -> bytes:
    """8-byte request; ``sample_count`` is a real uint32 (0 = stream until stopped)."""
    if not 0 <= sample_count < 2**32:
        raise ValueError(f"sample_count {sample_count} does not fit in a uint32")
    return REQUEST.pack(HEADER, int(command), sample_count)


def parse_request(data: bytes) -> tuple[Command, int]:
    """(command, sample_count) of an 8-byte request; RdtParseError when malformed."""
    if len(data) != REQUEST.size:
        raise RdtParseError(f"RDT request must be {REQUEST.size} bytes, got {len(data)}")
    header, code, sample_count = REQUEST.unpack(data)
    if header != HEADER:
        raise RdtParseError(f"RDT request header 0x{header:04x}, expected 0x{HEADER:04x}")
    try:
        return Command(code), sample_count
    except ValueError:
        raise RdtParseError(f"unknown RDT command 0x{code:04x}") from None


def pack_records(records: Iterable[RdtRecord]) -> bytes:
    """Concatenated 36-byte records (one datagram; several in buffered mode)."""
    return b"".join(
        RECORD.pack(r.rdt_sequence, r.ft_sequence, r.status, *r.counts) for r in records
    )


def parse_records(data: bytes) -> list[RdtRecord]:
    """All records of one response datagram; RdtParseError unless a non-zero multiple of 36."""
    if not data or len(data) % RECORD.size:
        raise RdtParseError(
            f"RDT response of {len(data)} bytes is not a non-zero multiple of {RECORD.size}"
        )
    return [
        RdtRecord(seq, ft_seq, status, tuple(counts))
        for seq, ft_seq, status, *counts in RECORD.iter_unpack(data)
    ]


def describe_status(status: int) -> str:
    """Human-readable fault description of a status code ("ok" for 0)."""
    if status == 0:
        return "ok"
    names = [
        STATUS_BITS.get(bit, f"unknown bit {bit}") for bit in range(31, -1, -1) if status >> bit & 1
    ]
    return f"status 0x{status:08x}: " + ", ".join(names)


def sequence_step(previous: int, current: int) -> int:
    """Signed distance from ``previous`` to ``current`` rdt_sequence, wrap-aware (mod 2³²).

    1 = next record, k > 1 = k − 1 records lost, ≤ 0 = duplicate or out of order.
    """
    step = (current - previous) % SEQUENCE_MODULUS
    return step - SEQUENCE_MODULUS if step >= SEQUENCE_MODULUS // 2 else step
