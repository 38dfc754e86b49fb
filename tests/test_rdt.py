"""RDT wire protocol: hand-built packets with struct, buffered datagrams, fuzzing."""

from __future__ import annotations

import contextlib
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from balancebot.core.errors import DriverError
from balancebot.drivers import rdt


def test_request_layout_is_header_command_count_big_endian():
    assert rdt.pack_request(rdt.Command.START_REALTIME) == bytes.fromhex("1234000200000000")
    assert rdt.pack_request(rdt.Command.START_BUFFERED, 1000) == struct.pack(
        ">HHI", 0x1234, 3, 1000
    )
    assert rdt.pack_request(rdt.Command.STOP) == struct.pack(">HHI", 0x1234, 0, 0)
    assert rdt.pack_request(rdt.Command.BIAS) == struct.pack(">HHI", 0x1234, 0x42, 0)


def test_sample_count_is_a_real_uint32():
    assert rdt.parse_request(rdt.pack_request(rdt.Command.START_REALTIME, 2**32 - 1)) == (
        rdt.Command.START_REALTIME,
        2**32 - 1,
    )
    with pytest.raises(ValueError):
        rdt.pack_request(rdt.Command.START_REALTIME, 2**32)


def test_parse_request_rejects_wrong_header_length_and_command():
    with pytest.raises(rdt.RdtParseError, match="header"):
        rdt.parse_request(struct.pack(">HHI", 0x4321, 2, 0))
    with pytest.raises(rdt.RdtParseError, match="8 bytes"):
        rdt.parse_request(b"\x12\x34\x00\x02")
    with pytest.raises(rdt.RdtParseError, match="unknown"):
        rdt.parse_request(struct.pack(">HHI", 0x1234, 0x7777, 0))


def test_hand_built_record_parses():
    data = struct.pack(">III6i", 7, 123456, 0, 1_000_000, -2_000_000, 3, -4, 5, -(2**31))
    (record,) = rdt.parse_records(data)
    assert record == rdt.RdtRecord(7, 123456, 0, (1_000_000, -2_000_000, 3, -4, 5, -(2**31)))


def test_buffered_datagram_carries_several_records_in_order():
    data = b"".join(
        struct.pack(">III6i", seq, 100 + seq, 0, seq, 0, 0, 0, 0, -seq) for seq in (1, 2, 3)
    )
    records = rdt.parse_records(data)
    assert [r.rdt_sequence for r in records] == [1, 2, 3]
    assert [r.counts[5] for r in records] == [-1, -2, -3]
    assert rdt.pack_records(records) == data


@pytest.mark.parametrize("size", [0, 1, 35, 37, 71])
def test_wrong_sizes_are_rejected(size):
    with pytest.raises(rdt.RdtParseError, match="multiple of 36"):
        rdt.parse_records(bytes(size))


def test_parse_error_is_a_driver_error():
    assert issubclass(rdt.RdtParseError, DriverError)


@given(st.binary(max_size=200))
def test_random_bytes_raise_only_rdt_parse_error(data):
    for parse in (rdt.parse_records, rdt.parse_request):
        with contextlib.suppress(rdt.RdtParseError):
            parse(data)


@given(st.integers(0, 2**32 - 1), st.integers(1, 1000))
def test_sequence_step_wraps_around(previous, step):
    current = (previous + step) % rdt.SEQUENCE_MODULUS
    assert rdt.sequence_step(previous, current) == step
    assert rdt.sequence_step(current, previous) == -step


def test_status_description_names_the_bits():
    assert rdt.describe_status(0) == "ok"
    text = rdt.describe_status(0x80020000)
    assert text.startswith("status 0x80020000")
    assert "saturation" in text and "summary" in text
    assert "unknown bit 0" in rdt.describe_status(1)
