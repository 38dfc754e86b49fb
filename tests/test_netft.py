"""NetFTClient against its loopback emulator (and a hand-driven fake sensor) over UDP."""

from __future__ import annotations

import contextlib
import http.server
import socket
import threading
import time

import numpy as np
import pytest
from click.testing import CliRunner
from polling import poll, wait_until

from balancebot.cli.emulate import emulate_netft
from balancebot.core.errors import DriverError
from balancebot.core.profiles import NetftEndpoint
from balancebot.drivers import rdt
from balancebot.drivers.emulators.netft import NetFTEmulator
from balancebot.drivers.netft import (
    NetFTClient,
    check_sensor_counts,
    fetch_counts_per_unit,
    parse_netftapi2,
)

CPF, CPT = 1.0e6, 1.0e3
WRENCH_S = np.array([1.5, -2.25, 30.0, 0.125, -0.5, 0.75])  # N, N·m


class MonotonicClock:
    def now(self) -> float:
        return time.monotonic()

    def wait(self) -> None:
        pass


def endpoint(port: int) -> NetftEndpoint:
    return NetftEndpoint(host="127.0.0.1", port=port, counts_per_force=CPF, counts_per_torque=CPT)


@pytest.fixture
def emulator():
    emu = NetFTEmulator(
        "127.0.0.1",
        0,
        rate_hz=1000.0,
        counts_per_force=CPF,
        counts_per_torque=CPT,
        wrench=lambda t: WRENCH_S,
    )
    with emu:
        yield emu


@pytest.fixture
def client(emulator):
    with NetFTClient(endpoint(emulator.address[1]), MonotonicClock(), start_wait_s=0.05) as c:
        yield c


def test_readings_are_the_emulator_wrench_in_newtons_and_newton_metres(client):
    reading = poll(client)
    assert reading is not None
    np.testing.assert_allclose(reading.wrench_S, WRENCH_S, atol=1e-6)
    later = poll(client)
    assert later.counter > reading.counter and later.t >= reading.t
    assert client.stats.received >= 2 and client.stats.lost == 0


def test_start_is_resent_until_data_arrives(emulator):
    emulator.ignore_starts(2)
    with NetFTClient(endpoint(emulator.address[1]), MonotonicClock(), start_wait_s=0.05) as c:
        assert poll(c) is not None
    starts = [cmd for cmd in emulator.commands if cmd == rdt.Command.START_REALTIME]
    assert len(starts) == 3


def test_start_fails_with_the_address_when_nothing_answers(emulator):
    emulator.ignore_starts(100)
    c = NetFTClient(
        endpoint(emulator.address[1]), MonotonicClock(), start_attempts=3, start_wait_s=0.02
    )
    with pytest.raises(DriverError, match=f"127.0.0.1:{emulator.address[1]}.*3 start requests"):
        c.start()
    c.close()


def test_dropped_records_are_counted_as_sequence_gaps(emulator, client):
    assert poll(client) is not None
    emulator.drop_records(5)
    assert wait_until(lambda: client.latest() is not None and client.stats.lost == 5)
    assert client.stats.out_of_order == 0


def test_status_fault_is_surfaced_and_not_returned_as_data(emulator, client):
    assert poll(client) is not None
    emulator.set_status(0x80020000)
    assert wait_until(lambda: client.latest() is None and client.stats.faults > 0)
    time.sleep(0.02)
    assert client.latest() is None  # the newest record is faulted: no reading
    assert "saturation" in client.stats.last_fault
    emulator.set_status(0)
    assert poll(client) is not None


def test_stop_is_sent_on_close(emulator):
    c = NetFTClient(endpoint(emulator.address[1]), MonotonicClock(), start_wait_s=0.05)
    c.start()
    c.close()
    c.close()  # idempotent
    assert wait_until(lambda: emulator.commands[-1:] == [rdt.Command.STOP])
    assert emulator.commands.count(rdt.Command.STOP) == 1


def test_bias_zeroes_the_reading(emulator, client):
    assert poll(client) is not None
    client.bias()
    assert wait_until(lambda: rdt.Command.BIAS in emulator.commands)
    time.sleep(0.01)
    client.latest()  # discard records sent before the bias
    time.sleep(0.01)
    np.testing.assert_allclose(poll(client).wrench_S, np.zeros(6), atol=1e-6)


def test_stuck_reading_keeps_counting(emulator, client):
    emulator.set_stuck(True)
    time.sleep(0.01)
    first = poll(client)
    time.sleep(0.01)
    second = poll(client)
    assert second.counter > first.counter
    np.testing.assert_array_equal(second.wrench_S, first.wrench_S)


def test_buffered_stream_returns_the_newest_record(emulator):
    c = NetFTClient(
        endpoint(emulator.address[1]),
        MonotonicClock(),
        start_wait_s=0.05,
        command=rdt.Command.START_BUFFERED,
    )
    with c:
        assert poll(c) is not None
        time.sleep(0.02)
        reading = c.latest()
    assert rdt.Command.START_BUFFERED in emulator.commands
    np.testing.assert_allclose(reading.wrench_S, WRENCH_S, atol=1e-6)
    assert c.stats.lost == 0


class FakeSensor:
    """A UDP socket that answers by hand: for out-of-order and malformed datagrams."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(1.0)
        self.client_address = None

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, self.client_address)

    def record(self, seq: int, status: int = 0) -> bytes:
        return rdt.pack_records([rdt.RdtRecord(seq, seq, status, (seq, 0, 0, 0, 0, 0))])


@pytest.fixture
def fake_sensor():
    sensor = FakeSensor()
    c = NetFTClient(endpoint(sensor.sock.getsockname()[1]), MonotonicClock(), start_wait_s=0.2)

    def answer_start():
        _, sensor.client_address = sensor.sock.recvfrom(64)
        sensor.send(sensor.record(1))

    thread = threading.Thread(target=answer_start)
    thread.start()
    c.start()
    thread.join()
    yield sensor, c
    c.close()
    sensor.sock.close()


def test_out_of_order_and_malformed_datagrams_are_counted_not_raised(fake_sensor):
    sensor, c = fake_sensor
    assert poll(c).counter == 1
    for data in (sensor.record(3), sensor.record(2), b"junk", sensor.record(3)):
        sensor.send(data)
    readings = []
    assert wait_until(
        lambda: readings.append(c.latest()) or (c.stats.malformed, c.stats.out_of_order) == (1, 2)
    )
    assert [r.counter for r in readings if r is not None] == [3]
    assert c.stats.lost == 1
    assert c.latest() is None  # nothing new since


def test_older_good_record_is_not_returned_after_a_newer_fault(fake_sensor):
    sensor, c = fake_sensor
    poll(c)
    sensor.send(sensor.record(2) + sensor.record(3, status=0x80000000))
    assert wait_until(lambda: c.latest() is None and c.stats.faults == 1)
    assert c.stats.received == 2


NETFTAPI2 = """<?xml version="1.0"?><netft><setcfgsel>0</setcfgsel><cfgcpf>1000000</cfgcpf>
<cfgcpt>1000</cfgcpt><scfgfu>{force}</scfgfu><scfgtu>{torque}</scfgtu></netft>"""


def test_counts_per_unit_from_netftapi2():
    counts = parse_netftapi2(NETFTAPI2.format(force="N", torque="Nm"))
    assert counts.counts_per_force == 1.0e6 and counts.counts_per_torque == 1.0e3
    counts = parse_netftapi2(NETFTAPI2.format(force="lbf", torque="N-mm"))
    assert counts.counts_per_force == pytest.approx(1.0e6 / 4.4482216152605)
    assert counts.counts_per_torque == pytest.approx(1.0e6)  # 1000 per N·mm


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("<netft>", "not valid XML"),
        ("<netft><cfgcpf>1</cfgcpf></netft>", "no <scfgfu>"),
        (NETFTAPI2.format(force="ounce", torque="Nm"), "not supported"),
        (NETFTAPI2.replace("1000000", "lots").format(force="N", torque="Nm"), "not numbers"),
    ],
)
def test_bad_netftapi2_is_a_clear_driver_error(text, problem):
    with pytest.raises(DriverError, match=problem):
        parse_netftapi2(text)


def test_fetch_counts_per_unit_over_loopback_http():
    body = NETFTAPI2.format(force="N", torque="Nm").encode()

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self):
            self.send_response(200 if self.path == "/netftapi2.xml" else 404)
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args):
            pass

    server = http.server.HTTPServer(("127.0.0.1", 0), Handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        counts = fetch_counts_per_unit("127.0.0.1", http_port=server.server_address[1])
    finally:
        server.shutdown()
        server.server_close()
    assert counts.counts_per_torque == 1.0e3


@pytest.mark.hardware
def test_real_netft_streams():
    from balancebot.core.profiles import load_robot
    from balancebot.drivers.netft import check_sensor_counts

    ft_endpoint = load_robot().drivers.netft
    check_sensor_counts(ft_endpoint)
    with NetFTClient(ft_endpoint, MonotonicClock()) as c:
        reading = poll(c)
    assert reading is not None and np.all(np.isfinite(reading.wrench_S))
    assert c.stats.faults == 0


def test_emulator_honours_a_finite_sample_count(emulator):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.settimeout(0.3)
        sock.sendto(rdt.pack_request(rdt.Command.START_REALTIME, 5), emulator.address)
        sequences = []
        with contextlib.suppress(TimeoutError):
            while True:
                sequences += [r.rdt_sequence for r in rdt.parse_records(sock.recv(4096))]
    assert sequences == [1, 2, 3, 4, 5]


def test_emulate_netft_command_options():
    result = CliRunner().invoke(emulate_netft, ["--help"])
    assert result.exit_code == 0
    assert all(option in result.output for option in ("--host", "--port", "--rate"))


# --- checked against ATI's netftapi2.xml fields (issue 13) ------------------------------------


@pytest.mark.parametrize("units", [("N", "Nm"), ("N", "Nmm"), ("lbf", "lbf-in")])
def test_the_emulated_calibration_states_the_same_counts_in_any_units(units):
    """A box set to N·mm states counts per N·mm; in SI they are the profile's 1e6."""
    with NetFTEmulator("127.0.0.1", 0, serve_calibration=True, units=units) as emulator:
        endpoint = NetftEndpoint(host="127.0.0.1", http_port=emulator.http_port)
        counts = check_sensor_counts(endpoint)
    assert (counts.force_unit, counts.torque_unit) == units
    # whole counts per the box's unit: 112985 counts/lbf-in is 1e6 counts/N·m to 1.5 ppm
    assert counts.counts_per_force == pytest.approx(1.0e6, rel=2e-6)
    assert counts.counts_per_torque == pytest.approx(1.0e6, rel=2e-6)
    assert counts.product == "Net F/T (emulated)"


def test_counts_that_differ_from_the_profile_are_refused_naming_both():
    with NetFTEmulator("127.0.0.1", 0, counts_per_torque=1.0e9, serve_calibration=True) as emulator:
        endpoint = NetftEndpoint(host="127.0.0.1", http_port=emulator.http_port)
        with pytest.raises(DriverError) as caught:
            check_sensor_counts(endpoint)
    message = str(caught.value)
    assert "1e+09 counts/N·m" in message and "counts_per_torque = 1e+06" in message


def test_an_unreachable_calibration_page_is_a_driver_error():
    endpoint = NetftEndpoint(host="127.0.0.1", http_port=free_tcp_port())
    with pytest.raises(DriverError, match="cannot read http://127.0.0.1:.*/netftapi2.xml"):
        check_sensor_counts(endpoint, timeout_s=0.5)


def free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
