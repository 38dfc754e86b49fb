"""Structured fuzzing of the MVN and RDT parsers and of profile loading (hypothesis).

Random bytes are covered in test_mvn.py, test_rdt.py and test_profiles.py; here the inputs are
valid ones slightly broken (one byte changed, cut short, glued together; one profile field
given a value of the wrong type or range): only the documented error may escape, and every
rejection says why.
"""

from __future__ import annotations

import math
import socket
import time
from collections import Counter
from pathlib import Path

import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import BaseModel

from balancebot.core.errors import ProfileError
from balancebot.core.profiles import (
    DEFAULT_SUBJECT,
    RobotProfile,
    SubjectProfile,
    XsensEndpoint,
    load_robot,
    load_subject,
)
from balancebot.drivers import rdt
from balancebot.drivers.emulators.synthetic_person import SyntheticPerson
from balancebot.drivers.mvn import (
    HEADER,
    QUATERNION_NORM_TOLERANCE,
    CenterOfMass,
    JointAngles,
    MvnParseError,
    PoseQuaternion,
    build_center_of_mass,
    build_joint_angles,
    build_pose_quaternion,
    parse_datagram,
)
from balancebot.drivers.xsens import XsensReceiver

PERSON = SyntheticPerson("sway")
VALID = {
    "02": build_pose_quaternion(7, PERSON.segment_poses(0.3))[0],
    "20": build_joint_angles(7, PERSON.joint_angles(0.3))[0],
    "24": build_center_of_mass(7, PERSON.com_W(0.3), PERSON.com_vel_W(0.3), (0.0, 0.0, 0.0)),
}
#: Reasons are short and stable (they key the receiver's counters): never the data itself.
MAX_REASONS = 16


def mutate(data: bytes, position: int, value: int) -> bytes:
    return data[:position] + bytes([value]) + data[position + 1 :]


def parse_or_reason(data: bytes):
    """The parsed datagram, or the rejection's reason (asserted non-empty)."""
    try:
        return parse_datagram(data)
    except MvnParseError as err:
        assert err.reason and err.reason in str(err)
        return err.reason


def assert_sane(datagram) -> None:
    """What a parser accepts is finite, unit-quaternion and consistent with its header."""
    if isinstance(datagram, PoseQuaternion):
        assert len(datagram.segments) == datagram.header.item_count
        for s in datagram.segments:
            assert s.segment_id >= 1
            assert all(map(math.isfinite, s.position + s.quaternion_wxyz))
            norm = math.sqrt(sum(q * q for q in s.quaternion_wxyz))
            assert abs(norm - 1.0) <= QUATERNION_NORM_TOLERANCE
    elif isinstance(datagram, JointAngles):
        assert len(datagram.joints) == datagram.header.item_count
        assert all(math.isfinite(a) for j in datagram.joints for a in j.angles_deg)
    elif isinstance(datagram, CenterOfMass):
        assert all(map(math.isfinite, datagram.position))


# -- MVN -------------------------------------------------------------------------------------


@given(st.sampled_from(sorted(VALID)), st.data())
def test_single_byte_mutations_are_parsed_sanely_or_rejected_with_a_reason(kind, data):
    valid = VALID[kind]
    position = data.draw(st.integers(0, len(valid) - 1))
    value = data.draw(st.integers(0, 255))
    result = parse_or_reason(mutate(valid, position, value))
    if not isinstance(result, str):
        assert_sane(result)


@pytest.mark.parametrize("kind", sorted(VALID))
def test_every_header_byte_flip_has_a_stable_reason(kind):
    valid = VALID[kind]
    reasons: Counter[str] = Counter()
    for position in range(HEADER.size):
        result = parse_or_reason(mutate(valid, position, valid[position] ^ 0xFF))
        if isinstance(result, str):
            reasons[result] += 1
        else:
            assert_sane(result)
    assert reasons["no MXTP identifier"] == 4  # bytes 0-3
    assert reasons["message type is not two ASCII digits"] == 2  # bytes 4-5
    assert reasons["payload size field does not match the datagram length"] == 2  # 22-23
    assert len(reasons) <= MAX_REASONS


@given(st.sampled_from(sorted(VALID)), st.data())
def test_truncated_or_glued_datagrams_are_rejected(kind, data):
    valid = VALID[kind]
    cut = data.draw(st.integers(0, len(valid) - 1))
    assert isinstance(parse_or_reason(valid[:cut]), str)
    other = VALID[data.draw(st.sampled_from(sorted(VALID)))]
    glued = parse_or_reason(valid + other[: data.draw(st.integers(1, len(other)))])
    assert glued == "payload size field does not match the datagram length"


def test_the_receiver_counts_every_rejection_by_its_reason():
    """Every mutated datagram sent arrives and each one the parser rejects is counted under
    the parser's own reason."""
    datagrams = [
        mutate(VALID[kind], position, VALID[kind][position] ^ 0x5A)
        for kind in sorted(VALID)
        for position in range(0, len(VALID[kind]), 7)
    ]
    expected = Counter(r for r in map(parse_or_reason, datagrams) if isinstance(r, str))
    endpoint = XsensEndpoint.model_construct(host="127.0.0.1", port=0, sender="")
    with XsensReceiver(endpoint, time.monotonic) as rx:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            for k, datagram in enumerate(datagrams, start=1):
                tx.sendto(datagram, ("127.0.0.1", rx.port))  # one at a time: none dropped
                deadline = time.monotonic() + 1.0
                while rx.stats.received < k and time.monotonic() < deadline:
                    rx.latest()
        stats = rx.stats
    assert stats.received == len(datagrams)
    assert dict(stats.malformed) == dict(expected)
    assert expected  # the mutations did break some


# -- RDT -------------------------------------------------------------------------------------

RECORDS = st.builds(
    rdt.RdtRecord,
    st.integers(0, 2**32 - 1),
    st.integers(0, 2**32 - 1),
    st.integers(0, 2**32 - 1),
    st.tuples(*[st.integers(-(2**31), 2**31 - 1)] * 6),
)


@given(st.lists(RECORDS, min_size=1, max_size=5), st.data())
def test_rdt_records_round_trip_and_any_cut_is_rejected_with_its_length(records, data):
    packed = rdt.pack_records(records)
    assert rdt.parse_records(packed) == records
    cut = data.draw(st.integers(0, len(packed) - 1).filter(lambda n: n % rdt.RECORD.size))
    with pytest.raises(rdt.RdtParseError, match=f"of {cut} bytes"):
        rdt.parse_records(packed[:cut])


@given(st.sampled_from(list(rdt.Command)), st.integers(0, 7), st.integers(0, 255))
def test_rdt_request_mutations_parse_to_a_command_or_say_why(command, position, value):
    data = mutate(rdt.pack_request(command, 10), position, value)
    try:
        parsed, count = rdt.parse_request(data)
    except rdt.RdtParseError as err:
        assert "header" in str(err) or "unknown RDT command" in str(err)
    else:
        assert isinstance(parsed, rdt.Command) and 0 <= count < 2**32


@given(st.integers(1, 2**32 - 1))
def test_every_status_bit_is_named(status):
    text = rdt.describe_status(status)
    assert text.startswith(f"status 0x{status:08x}: ")
    assert len(text.split(": ", 1)[1].split(", ")) == status.bit_count()


# -- profiles --------------------------------------------------------------------------------


def leaf_fields(model: type[BaseModel], prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    """Dotted paths of every non-section field of a profile model."""
    paths = []
    for name, info in model.model_fields.items():
        kind = info.annotation
        if isinstance(kind, type) and issubclass(kind, BaseModel):
            paths += leaf_fields(kind, (*prefix, name))
        elif name != "dz":  # the optional DZ section: its own test below
            paths.append((*prefix, name))
    return paths


BAD_VALUES = st.one_of(
    st.text(max_size=6),
    st.integers(-(10**9), 10**9),
    st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(),
    st.lists(st.integers(-5, 5), max_size=7),
    st.dictionaries(st.sampled_from(["a", "port", "mass"]), st.integers(), max_size=2),
)


def with_value(path: tuple[str, ...], value: object, base: dict | None = None) -> dict:
    doc = dict(base or {})
    node = doc
    for key in path[:-1]:
        node[key] = dict(node.get(key, {}))
        node = node[key]
    node[path[-1]] = value
    return doc


def subject_doc() -> dict:
    return load_subject(DEFAULT_SUBJECT).model_dump(exclude_none=True)


SETTINGS = settings(suppress_health_check=[HealthCheck.function_scoped_fixture])


@SETTINGS
@given(st.sampled_from(leaf_fields(RobotProfile)), BAD_VALUES)
def test_a_robot_field_with_a_random_value_loads_or_is_named(tmp_path: Path, path, value):
    file = tmp_path / "robot.toml"
    file.write_text(tomli_w.dumps(with_value(path, value)), encoding="utf-8")
    try:
        load_robot(file)
    except ProfileError as err:
        named = err.field.split(", ")  # a check across fields names each of them
        assert any(f.startswith(".".join(path)) for f in named), (err.field, path)
        assert err.problem and str(file) in str(err)


@SETTINGS
@given(st.sampled_from(leaf_fields(SubjectProfile)), BAD_VALUES)
def test_a_subject_field_with_a_random_value_loads_or_is_named(tmp_path: Path, path, value):
    file = tmp_path / "subject.toml"
    doc = with_value(path, value, subject_doc())
    file.write_text(tomli_w.dumps(doc), encoding="utf-8")
    try:
        load_subject(file)
    except ProfileError as err:
        # a feet dimension that leaves the DZ outside the support polygon fails the cross-field
        # check, which names the polygon and lists the feet fields in its problem
        named = err.field.startswith(".".join(path)) or (
            err.field == "dz.polygon" and path[-1] in err.problem
        )
        assert named, (err.field, err.problem, path)
        assert err.problem and str(file) in str(err)


@SETTINGS
@given(
    st.lists(
        st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0)) | st.tuples(st.text(max_size=2)),
        max_size=6,
    )
)
def test_a_random_dz_polygon_loads_or_names_the_polygon(tmp_path: Path, polygon):
    file = tmp_path / "subject.toml"
    doc = {**subject_doc(), "dz": {"polygon": [list(p) for p in polygon]}}
    file.write_text(tomli_w.dumps(doc), encoding="utf-8")
    try:
        subject = load_subject(file)
    except ProfileError as err:
        assert err.field.startswith("dz.polygon"), err.field
    else:
        assert len(subject.dz.polygon) >= 3
