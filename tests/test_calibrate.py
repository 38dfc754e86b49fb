"""``balancebot calibrate`` end to end over loopback UDP: a synthetic person with known CoP
extremes streamed by the MVN emulator, with malformed, other-type and foreign datagrams mixed
in, through click's CliRunner with a short recording."""

from __future__ import annotations

import socket
import threading

import numpy as np
import pytest
import tomli_w
from click.testing import CliRunner

from balancebot.cli import calibrate as calibrate_module
from balancebot.cli.calibrate import calibrate
from balancebot.core.errors import DriverError
from balancebot.core.geometry import signed_distance
from balancebot.core.profiles import load_robot, load_subject
from balancebot.drivers.emulators.synthetic_person import SyntheticPerson
from balancebot.drivers.emulators.xsens import XsensEmulator

LOOPBACK, OTHER_LOOPBACK = "127.0.0.1", "127.0.0.2"
PERSON = SyntheticPerson("sway")  # CoP 10 cm forward, 5 cm backward, 8 cm to either side
DURATION_S = 6.0  # 1.5 sagittal and 1 lateral sway periods: every extreme is reached


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((LOOPBACK, 0))
        return s.getsockname()[1]


def robot_profile(tmp_path, port: int, sender: str = LOOPBACK):
    robot = load_robot()
    xsens = robot.drivers.xsens.model_copy(
        update={"host": LOOPBACK, "port": port, "sender": sender}
    )
    robot = robot.model_copy(update={"drivers": robot.drivers.model_copy(update={"xsens": xsens})})
    path = tmp_path / "robot.toml"
    path.write_text(tomli_w.dumps(robot.model_dump()), encoding="utf-8")
    return path


def invoke(*args: str):
    return CliRunner().invoke(
        calibrate, ["--mass", "70", "--height", "1.75", *args], catch_exceptions=True
    )


def test_calibration_over_udp_finds_the_known_dz_despite_garbage(tmp_path):
    port = free_udp_port()
    out = tmp_path / "subjects" / "p01.toml"
    stranger = SyntheticPerson("sway", sway_forward_m=0.18, sway_lateral_m=0.14)
    with (
        XsensEmulator(PERSON, LOOPBACK, port, garbage_every=3, other_types_every=4) as emulator,
        XsensEmulator(stranger, LOOPBACK, port, rate_hz=60.0, source=OTHER_LOOPBACK) as other,
    ):
        emulator.start()
        other.start()
        result = invoke(
            "--subject", "p01", "--sex", "f", "--duration", str(DURATION_S),
            "--robot", str(robot_profile(tmp_path, port)), "--out", str(out),
        )  # fmt: skip
    assert result.exit_code == 0, result.output + repr(result.exception)

    subject = load_subject(out)
    dz = subject.dz.polygon_F
    extremes = PERSON.sway_extremes_m
    assert dz[:, 0].max() == pytest.approx(extremes["forward"], abs=0.005)
    assert dz[:, 0].min() == pytest.approx(extremes["backward"], abs=0.005)
    assert dz[:, 1].max() == pytest.approx(extremes["left"], abs=0.005)
    assert dz[:, 1].min() == pytest.approx(extremes["right"], abs=0.005)
    assert (subject.id, subject.mass, subject.height, subject.sex) == ("p01", 70.0, 1.75, "f")
    assert subject.stance_width == pytest.approx(PERSON.stance_width_m, abs=1e-3)
    assert 0.22 < subject.foot_length < 0.24 and 0.09 < subject.foot_width < 0.10  # from 1.75 m

    plot = out.with_suffix(".png")
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and plot.stat().st_size > 10_000

    output = result.output
    assert "CoP so far: forward 10.0 backward 5.0 left 8.0 right 8.0 cm" in output
    stream = next(line for line in output.splitlines() if line.startswith("stream:"))
    malformed = int(stream.split("malformed ")[1].split()[0])
    foreign = int(stream.split("from other senders ")[1].split(";")[0])
    skipped = int(stream.split("other types or characters ")[1].split(";")[0])
    assert malformed > 0.9 * DURATION_S * emulator.rate_hz / 3
    assert foreign > 0.9 * DURATION_S * other.rate_hz * 3  # three datagrams per sample
    assert skipped > 0
    assert f"wrote {out}" in output


def test_dz_is_clipped_to_the_support_polygon(tmp_path):
    port = free_udp_port()
    out = tmp_path / "wide.toml"
    wide = SyntheticPerson("sway", sway_forward_m=0.30, sway_lateral_m=0.08)  # past the toes
    with XsensEmulator(wide, LOOPBACK, port) as emulator:
        emulator.start()
        result = invoke(
            "--subject", "wide", "--duration", "4", "--foot-length", "0.26",
            "--foot-width", "0.10", "--xsens", f"{LOOPBACK}:{port}", "--out", str(out),
        )  # fmt: skip
    assert result.exit_code == 0, result.output + repr(result.exception)
    subject = load_subject(out)
    toe_x = (1.0 - subject.heel_offset_frac) * subject.foot_length
    dz = subject.dz.polygon_F
    assert dz[:, 0].max() == pytest.approx(toe_x, abs=1e-4)
    support = np.array([(-0.0598, -0.15), (toe_x, -0.15), (toe_x, 0.15), (-0.0598, 0.15)])
    assert all(signed_distance(support, v) <= 1e-4 for v in dz)


def test_no_sample_within_the_timeout_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setattr(calibrate_module, "NO_SAMPLE_TIMEOUT_S", 0.5)
    port = free_udp_port()
    out = tmp_path / "none.toml"
    stop = threading.Event()

    def send_garbage() -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            while not stop.wait(0.01):
                sock.sendto(b"not an MVN datagram", (LOOPBACK, port))

    sender = threading.Thread(target=send_garbage, daemon=True)
    sender.start()
    try:
        result = invoke("--subject", "none", "--xsens", f"{LOOPBACK}:{port}", "--out", str(out))
    finally:
        stop.set()
        sender.join()
    assert result.exit_code != 0
    assert isinstance(result.exception, DriverError)
    message = str(result.exception)
    assert f"no Xsens MVN sample on UDP port {port} within 0.5 s" in message
    assert "malformed" in message and "0 malformed" not in message  # the garbage was heard
    assert "network streamer" in message
    assert not out.exists() and not out.with_suffix(".png").exists()


@pytest.mark.parametrize(
    ("args", "complaint"),
    [
        (("--subject", "../evil"), "'../evil'"),
        (("--subject", "p", "--xsens", "nohost"), "not HOST:PORT"),
        (("--subject", "p", "--height", "175"), "175"),
    ],
)
def test_bad_arguments_are_usage_errors(args, complaint):
    result = invoke(*args)
    assert result.exit_code == 2
    assert complaint in result.output
