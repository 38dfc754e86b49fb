"""Network hygiene: receivers listen only where configured and read only their sender; the
emulators default to loopback. (The MVN sender filter itself: test_xsens.py.)"""

from __future__ import annotations

import inspect
import socket
import time

import pytest
from polling import wait_until

from balancebot.cli.emulate import emulate_netft, emulate_xsens
from balancebot.core.profiles import NetftEndpoint, XsensEndpoint
from balancebot.drivers import rdt
from balancebot.drivers.emulators.netft import NetFTEmulator
from balancebot.drivers.emulators.synthetic_person import SyntheticPerson
from balancebot.drivers.emulators.xsens import XsensEmulator
from balancebot.drivers.mvn import build_center_of_mass, build_pose_quaternion
from balancebot.drivers.netft import NetFTClient
from balancebot.drivers.xsens import XsensReceiver

LOOPBACK, OTHER_LOOPBACK = "127.0.0.1", "127.0.0.2"


class MonotonicClock:
    def now(self) -> float:
        return time.monotonic()

    def wait(self) -> None:
        pass


def sample_datagrams(counter: int) -> list[bytes]:
    person = SyntheticPerson()
    return [
        *build_pose_quaternion(counter, person.segment_poses(0.0)),
        build_center_of_mass(counter, person.com_W(0.0)),
    ]


def send_to(address: tuple[str, int], datagrams: list[bytes], source: str = LOOPBACK) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind((source, 0))
        for datagram in datagrams:
            sock.sendto(datagram, address)


def test_the_mvn_receiver_listens_only_on_its_configured_interface():
    endpoint = XsensEndpoint.model_construct(host=LOOPBACK, port=0, sender="")
    with XsensReceiver(endpoint, time.monotonic) as rx:
        assert rx.local_address[0] == LOOPBACK
        try:
            send_to((OTHER_LOOPBACK, rx.port), sample_datagrams(0), source=OTHER_LOOPBACK)
        except OSError:
            pytest.skip(f"{OTHER_LOOPBACK} is not usable here")
        time.sleep(0.05)
        assert rx.latest() is None
        assert rx.stats.received == rx.stats.foreign == 0  # never even reached the socket
        send_to((LOOPBACK, rx.port), sample_datagrams(1))
        assert wait_until(lambda: rx.latest() is not None)


def test_the_netft_client_reads_only_its_sensor():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sensor:
        sensor.bind((LOOPBACK, 0))
        endpoint = NetftEndpoint(host=LOOPBACK, port=sensor.getsockname()[1])
        client = NetFTClient(endpoint, MonotonicClock())
        try:
            local = client.local_address
            record = rdt.pack_records([rdt.RdtRecord(1, 1, 0, (1, 2, 3, 4, 5, 6))])
            send_to(local, [record, b"junk"])  # another port on the same host
            time.sleep(0.05)
            assert client.latest() is None
            stats = client.stats
            assert (stats.received, stats.malformed) == (0, 0)  # dropped by the kernel
            sensor.sendto(record, local)
            assert wait_until(lambda: client.latest() is not None)
        finally:
            client.close()


def test_emulators_default_to_loopback():
    for emulator in (XsensEmulator, NetFTEmulator):
        assert inspect.signature(emulator).parameters["host"].default == LOOPBACK
    for command in (emulate_xsens, emulate_netft):
        (host,) = [p for p in command.params if p.name == "host"]
        assert host.default == LOOPBACK
    with NetFTEmulator(port=0) as emulator:
        assert emulator.address[0] == LOOPBACK


def test_the_mvn_receiver_defaults_to_loopback():
    assert XsensEndpoint().host == LOOPBACK
