"""Xsens receiver over loopback UDP against the emulator, and the synthetic person itself."""

from __future__ import annotations

import math
import socket
import struct
import time

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given
from hypothesis import strategies as st
from polling import poll

from balancebot.cli.emulate import emulate_xsens
from balancebot.core.errors import DriverError
from balancebot.core.profiles import XsensEndpoint
from balancebot.drivers.emulators.synthetic_person import MOTIONS, SyntheticPerson
from balancebot.drivers.emulators.xsens import XsensEmulator
from balancebot.drivers.mvn import (
    JointAngle,
    SegmentPose,
    build_center_of_mass,
    build_joint_angles,
    build_pose_quaternion,
    point_id,
)
from balancebot.drivers.xsens import XsensReceiver

LOOPBACK = "127.0.0.1"
OTHER_LOOPBACK = "127.0.0.2"
F32 = 1e-6  # m: float32 rounding of positions of a few metres at most


def endpoint(sender: str = "", port: int = 0) -> XsensEndpoint:
    """Loopback endpoint; port 0 (ephemeral) bypasses the profile's 1..65535 check on purpose."""
    return XsensEndpoint.model_construct(host=LOOPBACK, port=port, sender=sender)


@pytest.fixture
def receiver():
    with XsensReceiver(endpoint(), time.monotonic) as rx:
        yield rx


def settle() -> None:
    """Give loopback time to queue what was just sent before one ``latest()`` drains it."""
    time.sleep(0.02)


def drain_until(rx: XsensReceiver, done, timeout_s: float = 1.0) -> None:
    """Call ``latest()`` (results discarded) until ``done(rx.stats)``."""
    deadline = time.monotonic() + timeout_s
    while not done(rx.stats):
        assert time.monotonic() < deadline, f"gave up waiting: {rx.stats}"
        rx.latest()
        time.sleep(0.001)


def send(rx: XsensReceiver, datagrams: list[bytes], source: str = LOOPBACK) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind((source, 0))
        for datagram in datagrams:
            sock.sendto(datagram, (LOOPBACK, rx.port))


def assert_matches_person(sample, person: SyntheticPerson, t: float) -> None:
    np.testing.assert_allclose(sample.com_W, person.com_W(t), atol=F32)
    np.testing.assert_allclose(sample.com_vel_W, person.com_vel_W(t), atol=F32)
    np.testing.assert_allclose(sample.T_W_foot_left, person.T_W_foot("left"), atol=F32)
    np.testing.assert_allclose(sample.T_W_foot_right, person.T_W_foot("right"), atol=F32)
    assert sample.elbow_rad == pytest.approx(person.elbow_rad(t), abs=1e-6)


def test_emulator_sample_received_exactly(receiver):
    person = SyntheticPerson("sway")
    with XsensEmulator(person, port=receiver.port) as emulator:
        counter = emulator.send_sample()
        sample = poll(receiver)
    assert sample.counter == counter
    assert_matches_person(sample, person, emulator.sample_time(counter))
    assert receiver.latest() is None  # nothing new
    stats = receiver.stats
    assert (stats.received, stats.delivered, stats.pose_scale, stats.com_scale) == (3, 1, 1.0, 1.0)
    assert stats.notes == ()


def test_newest_sample_wins(receiver):
    person = SyntheticPerson("lean-fwd")
    with XsensEmulator(person, port=receiver.port, first_counter=100) as emulator:
        for _ in range(10):
            last = emulator.send_sample()
        settle()
        sample = receiver.latest()
    assert sample.counter == last == 109
    assert_matches_person(sample, person, emulator.sample_time(last))
    assert (receiver.stats.delivered, receiver.stats.superseded) == (1, 9)


def test_repeated_or_older_counter_is_not_new(receiver):
    person = SyntheticPerson()
    with XsensEmulator(person, port=receiver.port, first_counter=50) as emulator:
        datagrams = emulator.sample_datagrams(50)
        emulator.counter = 51
        emulator.send_sample()
        assert poll(receiver).counter == 51
        send(receiver, datagrams + emulator.sample_datagrams(51))  # older and repeated
        settle()
    assert receiver.latest() is None
    assert receiver.stats.stale == 6


def test_split_samples_are_merged(receiver):
    person = SyntheticPerson("sway")
    with XsensEmulator(person, port=receiver.port, max_datagram_size=200) as emulator:
        datagrams = emulator.sample_datagrams(0)
        assert len(datagrams) > 3
        counter = emulator.send_sample()
        sample = poll(receiver)
    assert sample.counter == counter
    assert_matches_person(sample, person, 0.0)
    assert receiver.stats.incomplete == 0


def test_sample_with_a_missing_part_is_incomplete(receiver):
    with XsensEmulator(SyntheticPerson(), port=receiver.port, max_datagram_size=200) as emulator:
        first = emulator.sample_datagrams(0)
        send(receiver, first[1:] + emulator.sample_datagrams(1))  # part 0 of the pose lost
        settle()
    sample = receiver.latest()
    assert sample.counter == 1
    assert (receiver.stats.incomplete, receiver.stats.superseded) == (1, 0)


def test_partial_sample_waits_for_its_last_datagram(receiver):
    with XsensEmulator(SyntheticPerson(), port=receiver.port) as emulator:
        pose, joints, com = emulator.sample_datagrams(0)
        send(receiver, [pose, joints])
        settle()
        assert receiver.latest() is None
        send(receiver, [com])
        assert poll(receiver).counter == 0


def test_centimetre_stream_scaled_to_metres(receiver):
    person = SyntheticPerson("lean-bwd")
    with XsensEmulator(person, port=receiver.port, units="cm") as emulator:
        for _ in range(5):
            emulator.send_sample()
            sample = poll(receiver)
            assert_matches_person(sample, person, emulator.sample_time(sample.counter))
    stats = receiver.stats
    assert (stats.pose_scale, stats.com_scale) == (0.01, 0.01)
    assert len(stats.notes) == 2  # said once per type, not per sample
    assert all("centimetres" in note for note in stats.notes)


def test_pose_in_cm_with_com_in_m_scaled_separately(receiver):
    person = SyntheticPerson()
    segments = [
        SegmentPose(s.segment_id, tuple(100 * c for c in s.position), s.quaternion_wxyz)
        for s in person.segment_poses(0.0)
    ]
    send(
        receiver,
        [*build_pose_quaternion(3, segments), build_center_of_mass(3, person.com_W(0.0))],
    )
    sample = poll(receiver)
    np.testing.assert_allclose(sample.com_W, person.com_W(0.0), atol=F32)
    np.testing.assert_allclose(sample.T_W_foot_left, person.T_W_foot("left"), atol=F32)
    assert sample.com_vel_W is None and sample.elbow_rad is None  # not in this stream
    assert (receiver.stats.pose_scale, receiver.stats.com_scale) == (0.01, 1.0)


def test_implausible_body_size_rejected(receiver):
    person = SyntheticPerson()
    segments = [
        SegmentPose(s.segment_id, tuple(10 * c for c in s.position), s.quaternion_wxyz)
        for s in person.segment_poses(0.0)
    ]
    send(receiver, [*build_pose_quaternion(0, segments), build_center_of_mass(0, (0, 0, 9.5))])
    settle()
    assert receiver.latest() is None
    assert sum(receiver.stats.rejected.values()) == 1
    assert receiver.stats.pose_scale is None


def test_elbow_is_right_elbow_flexion_z_in_radians(receiver):
    person = SyntheticPerson()
    joints = [
        JointAngle(point_id(13, 1), point_id(14, 0), (0.0, 0.0, 45.0)),  # left elbow
        JointAngle(point_id(9, 2), point_id(10, 0), (5.0, -20.0, 90.0)),  # right elbow
    ]
    send(
        receiver,
        [
            *build_pose_quaternion(0, person.segment_poses(0.0)),
            *build_joint_angles(0, joints),
            build_center_of_mass(0, person.com_W(0.0)),
        ],
    )
    assert poll(receiver).elbow_rad == pytest.approx(math.pi / 2)


def test_foreign_sender_rejected_and_counted():
    person = SyntheticPerson()
    with XsensReceiver(endpoint(sender=LOOPBACK), time.monotonic) as rx:
        try:
            foreign = XsensEmulator(person, port=rx.port, source=OTHER_LOOPBACK)
        except DriverError:
            pytest.skip(f"{OTHER_LOOPBACK} is not usable as a source address here")
        with foreign:
            foreign.send_sample()
            settle()
        assert rx.latest() is None
        assert (rx.stats.foreign, rx.stats.received) == (3, 0)
        with XsensEmulator(person, port=rx.port, first_counter=1) as accepted:
            accepted.send_sample()
            assert poll(rx).counter == 1


def test_garbage_and_other_types_counted(receiver):
    person = SyntheticPerson("sway")
    with XsensEmulator(
        person, port=receiver.port, garbage_every=1, other_types_every=2
    ) as emulator:
        for _ in range(8):
            last = emulator.send_sample()
        settle()
        sample = receiver.latest()
    assert sample.counter == last
    assert_matches_person(sample, person, emulator.sample_time(last))
    stats = receiver.stats
    assert sum(stats.malformed.values()) == 8
    assert len(stats.malformed) == 4  # every kind of garbage named by its own reason
    assert stats.skipped == 4


def test_stream_restart_detected(receiver):
    person = SyntheticPerson()
    with XsensEmulator(person, port=receiver.port, first_counter=10_000) as before:
        for _ in range(3):
            before.send_sample()
        assert poll(receiver).counter == 10_002
    with XsensEmulator(person, port=receiver.port) as after:
        after.send_sample()
        sample = poll(receiver)
    assert sample.counter == 0
    assert_matches_person(sample, person, 0.0)
    assert receiver.stats.restarts == 1


def test_skipped_counters_counted_as_gaps(receiver):
    with XsensEmulator(SyntheticPerson(), port=receiver.port) as emulator:
        emulator.send_sample()
        emulator.counter = 4
        emulator.send_sample()
        settle()
    assert receiver.latest().counter == 4
    assert (receiver.stats.gaps, receiver.stats.restarts) == (3, 0)


def test_stream_without_joint_angles_still_delivers(receiver):
    person = SyntheticPerson()
    for counter in range(3):
        send(
            receiver,
            [
                *build_pose_quaternion(counter, person.segment_poses(0.0)),
                build_center_of_mass(counter, person.com_W(0.0)),
            ],
        )
        assert poll(receiver).elbow_rad is None


def test_bind_failure_names_host_and_port(receiver):
    with pytest.raises(DriverError, match=f"{LOOPBACK}:{receiver.port}"):
        XsensReceiver(endpoint(port=receiver.port), time.monotonic)


def test_socket_error_counted_not_raised():
    rx = XsensReceiver(endpoint(), time.monotonic)
    rx.close()
    assert rx.latest() is None
    assert rx.stats.socket_errors == 1


def test_arrival_time_from_the_loop_clock():
    ticks = iter(range(100, 200))
    clock = lambda: float(next(ticks))  # noqa: E731
    with (
        XsensReceiver(endpoint(), clock) as rx,
        XsensEmulator(SyntheticPerson(), port=rx.port) as emulator,
    ):
        emulator.send_sample()
        sample = poll(rx)
    assert sample.t == 102.0  # stamped when its last (third) datagram arrived


@given(st.lists(st.binary(max_size=1500), min_size=1, max_size=5))
def test_random_datagrams_never_raise_from_the_receiver(datagrams):
    with XsensReceiver(endpoint(), time.monotonic) as rx:
        send(rx, datagrams)
        drain_until(rx, lambda stats: stats.received == len(datagrams))
        assert rx.latest() is None
        assert sum(rx.stats.malformed.values()) + rx.stats.skipped == len(datagrams)


@given(st.lists(st.binary(min_size=24, max_size=200), max_size=4), st.integers(0, 2**32 - 1))
def test_mxtp_shaped_junk_never_raises(payloads, counter):
    junk = [
        b"MXTP"
        + t
        + struct.pack(">I", counter)
        + p[10:22]
        + struct.pack(">H", len(p) - 24)
        + p[24:]
        for t, p in zip([b"02", b"20", b"24", b"25"], payloads, strict=False)
    ]
    with XsensReceiver(endpoint(), time.monotonic) as rx:
        send(rx, junk)
        drain_until(rx, lambda stats: stats.received == len(junk))


def test_background_stream_and_timed_run(receiver):
    person = SyntheticPerson("quiet")
    with XsensEmulator(person, port=receiver.port, rate_hz=500) as emulator:
        emulator.start()
        sample = poll(receiver)
        emulator.stop()
        assert_matches_person(sample, person, emulator.sample_time(sample.counter))
        assert emulator.run(0.02) == 10


def test_emulate_command_streams_and_prints_one_line(receiver):
    result = CliRunner().invoke(
        emulate_xsens, ["--motion", "lean-fwd", "--port", str(receiver.port), "--duration", "0.05"]
    )
    assert result.exit_code == 0, result.output
    assert result.output.count("\n") == 1
    assert f"{LOOPBACK}:{receiver.port}" in result.output
    assert poll(receiver) is not None


# The synthetic person: the ground truth the calibration and balance tests lean on.


def test_sway_reaches_the_configured_extremes():
    person = SyntheticPerson("sway", sway_forward_m=0.12, sway_backward_m=0.04, sway_lateral_m=0.07)
    ground = np.array([person.com_ground_W(t) for t in np.arange(0, 12, 0.005)])
    extremes = person.sway_extremes_m
    assert ground[:, 0].max() == pytest.approx(extremes["forward"], abs=1e-4)
    assert ground[:, 0].min() == pytest.approx(extremes["backward"], abs=1e-4)
    assert ground[:, 1].max() == pytest.approx(extremes["left"], abs=1e-4)
    assert ground[:, 1].min() == pytest.approx(extremes["right"], abs=1e-4)


@pytest.mark.parametrize(("motion", "sign"), [("lean-fwd", 1), ("lean-bwd", -1)])
def test_lean_goes_out_and_back(motion, sign):
    person = SyntheticPerson(motion)
    x = [person.com_ground_W(t)[0] for t in np.linspace(0, person.lean_period_s, 81)]
    assert x[0] == pytest.approx(person.quiet_offset_m)
    assert x[40] == pytest.approx(person.quiet_offset_m + sign * person.lean_m)
    assert x[-1] == pytest.approx(person.quiet_offset_m)


@pytest.mark.parametrize("motion", MOTIONS)
def test_person_stands_with_feet_fixed(motion):
    person = SyntheticPerson(motion)
    for t in (0.0, 1.3, 4.0):
        assert 0.9 < person.com_W(t)[2] <= 0.95
        poses = {s.segment_id: s for s in person.segment_poses(t)}
        assert len(poses) == 23
        assert poses[22].position == pytest.approx((0.0, 0.1, 0.08))
        assert poses[18].position == pytest.approx((0.0, -0.1, 0.08))
        assert len(person.joint_angles(t)) == 22


# --- checked against the MVN protocol documentation (issue 13) --------------------------------


def test_y_up_stream_is_rejected_and_its_axis_named(receiver):
    """A Y-up stream has the right pelvis-to-feet distance; only the direction tells."""
    with XsensEmulator(SyntheticPerson(), port=receiver.port, up="y") as emulator:
        for _ in range(3):
            emulator.send_sample()
        settle()
        assert receiver.latest() is None
    stats = receiver.stats
    assert stats.up_axis == "+y"
    assert stats.rejected == {"pelvis above the feet along +y, not +z": 1}
    assert stats.delivered == 0


def test_z_up_stream_reports_its_axis(receiver):
    with XsensEmulator(SyntheticPerson(), port=receiver.port) as emulator:
        emulator.send_sample()
        assert poll(receiver) is not None
    assert receiver.stats.up_axis == "+z"


def test_pre_2018_header_without_payload_size_is_accepted(receiver):
    person = SyntheticPerson("sway")
    with XsensEmulator(person, port=receiver.port, legacy_header=True) as emulator:
        counter = emulator.send_sample()
        sample = poll(receiver)
    assert sample is not None and sample.counter == counter
    assert_matches_person(sample, person, emulator.sample_time(counter))
    assert receiver.stats.legacy_headers == 3 and not receiver.stats.malformed


@pytest.mark.parametrize("backward", [5, 20, 63])
def test_small_counter_reset_is_a_restart_within_a_few_samples(receiver, backward):
    """A reset of fewer than 64 samples used to be stale data until the counter caught up
    (about 0.27 s at 240 Hz); now the third sample behind restarts the stream."""
    person = SyntheticPerson()
    with XsensEmulator(person, port=receiver.port, first_counter=1000) as emulator:
        emulator.send_sample()
        assert poll(receiver).counter == 1000
        emulator.reset_counter(1001 - backward)
        delivered = []
        for _ in range(4):
            emulator.send_sample()
            settle()
            sample = receiver.latest()
            delivered.append(None if sample is None else sample.counter)
    start = 1001 - backward
    assert delivered == [None, None, start + 2, start + 3]
    assert receiver.stats.restarts == 1


def test_one_late_datagram_is_not_a_restart(receiver):
    with XsensEmulator(SyntheticPerson(), port=receiver.port, first_counter=50) as emulator:
        late = emulator.sample_datagrams(50)
        emulator.counter = 51
        emulator.send_sample()
        assert poll(receiver).counter == 51
        send(receiver, late)
        emulator.send_sample()
        assert poll(receiver).counter == 52
    assert receiver.stats.restarts == 0 and receiver.stats.stale == 3


def test_latched_sender_rejects_every_other_sender():
    person = SyntheticPerson()
    with XsensReceiver(endpoint(), time.monotonic, latch_sender=True) as rx:
        with XsensEmulator(person, port=rx.port) as first:
            first.send_sample()
            assert poll(rx).counter == 0
        try:
            other = XsensEmulator(person, port=rx.port, source=OTHER_LOOPBACK, first_counter=5)
        except DriverError:
            pytest.skip(f"{OTHER_LOOPBACK} is not usable as a source address here")
        with other:
            other.send_sample()
            settle()
        assert rx.latest() is None
        assert rx.stats.foreign == 3 and rx.stats.sender == LOOPBACK
        assert any("latched" in note for note in rx.stats.notes)


def test_hand_and_segments_from_the_pose_datagram(receiver):
    handle_W = np.array([0.35, -0.2, 0.95])
    person = SyntheticPerson("sway", hand_W=lambda t: handle_W + [0.0, 0.0, 0.01 * t])
    with XsensEmulator(person, port=receiver.port, units="cm") as emulator:
        emulator.counter = 24
        emulator.send_sample()
        sample = poll(receiver)
    t = emulator.sample_time(24)
    np.testing.assert_allclose(sample.hand_W, handle_W + [0.0, 0.0, 0.01 * t], atol=1e-5)
    assert sample.segments_W.shape == (23, 3)
    expected = np.array([pose.position for pose in person.segment_poses(t)])
    np.testing.assert_allclose(sample.segments_W, expected, atol=1e-5)  # metres, from cm
    np.testing.assert_allclose(sample.segments_W[10], sample.hand_W)  # ID 11 = right hand


def test_left_hand_when_the_profile_says_so():
    person = SyntheticPerson()
    left = XsensEndpoint.model_construct(host=LOOPBACK, port=0, sender="", hand="left")
    with XsensReceiver(left, time.monotonic) as rx, XsensEmulator(person, port=rx.port) as em:
        em.send_sample()
        sample = poll(rx)
    left_hand = dict((p.segment_id, p.position) for p in person.segment_poses(0.0))[15]
    np.testing.assert_allclose(sample.hand_W, left_hand, atol=F32)


def test_without_a_hand_callable_the_hand_hangs_from_the_forearm():
    person = SyntheticPerson()
    poses = {p.segment_id: np.array(p.position) for p in person.segment_poses(0.0)}
    assert np.linalg.norm(poses[11] - poses[10]) == pytest.approx(0.26)  # FOREARM_M
