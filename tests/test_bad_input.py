"""Bad input through the real console entry point (``balancebot.cli.app:main``): one clear line,
a non-zero exit status, no stack trace (docs/architecture.md#stop-behaviours)."""

from __future__ import annotations

import socket
import sys
from pathlib import Path

import pytest

from balancebot.cli.app import main
from balancebot.core.errors import ProfileError
from balancebot.core.profiles import DEFAULT_SUBJECT, load_subject

SUBJECT = """id = "s1"
mass = {mass}
height = 1.75
sex = "m"
foot_length = 0.26
foot_width = 0.10
[dz]
polygon = {polygon}
"""
DZ_OK = "[[-0.03, -0.05], [0.08, -0.05], [0.08, 0.05], [-0.03, 0.05]]"
DZ_BOWTIE = "[[-0.03, -0.05], [0.08, 0.05], [0.08, -0.05], [-0.03, 0.05]]"
DZ_IN_FRONT_OF_THE_TOES = "[[0.40, -0.05], [0.50, -0.05], [0.50, 0.05], [0.40, 0.05]]"


def cli(monkeypatch, capsys, *args: str) -> tuple[int, str]:
    """Exit status and everything printed, of ``balancebot ARGS``."""
    monkeypatch.setattr(sys, "argv", ["balancebot", *args])
    with pytest.raises(SystemExit) as exited:
        main()
    out = capsys.readouterr()
    text = out.out + out.err
    assert "Traceback" not in text
    return int(exited.value.code or 0), text


def write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize(
    ("robot_text", "names"),
    [
        (None, "no such file"),
        ("[control\nrate_hz = 500", "not valid TOML"),
        ('[limits]\nbase_speed = "fast"\n', "limits.base_speed"),
        ("[limits]\nbase_sped = 1.0\n", "limits.base_sped"),
        ("[safety]\nforce_cap_body_weight = -0.5\n", "safety.force_cap_body_weight"),
        ("[drivers.xsens]\nport = 70000\n", "drivers.xsens.port"),
    ],
)
def test_a_bad_robot_profile_is_named_with_its_field(
    tmp_path, monkeypatch, capsys, robot_text, names
):
    robot = tmp_path / "robot.toml"
    if robot_text is not None:
        robot.write_text(robot_text, encoding="utf-8")
    code, text = cli(
        monkeypatch, capsys, "run", "--sim", "--strategy", "mba", "--robot", str(robot),
        "--out", str(tmp_path / "run"),
    )  # fmt: skip
    assert code == 2
    assert str(robot) in text and names in text
    assert not (tmp_path / "run" / "log.csv").exists()


@pytest.mark.parametrize(
    ("mass", "polygon", "names"),
    [
        ("-70.0", DZ_OK, "mass"),
        ('"seventy"', DZ_OK, "mass"),
        ("70.0", DZ_BOWTIE, "dz.polygon: Value error, the deadband zone must be a convex"),
        ("70.0", "[[0.0, 0.0], [0.1, 0.0]]", "dz.polygon"),
    ],
)
def test_a_bad_subject_profile_is_named_with_its_field(
    tmp_path, monkeypatch, capsys, mass, polygon, names
):
    subject = write(tmp_path, "s1.toml", SUBJECT.format(mass=mass, polygon=polygon))
    code, text = cli(
        monkeypatch, capsys, "run", "--sim", "--strategy", "mba", "--subject", str(subject),
        "--out", str(tmp_path / "run"),
    )  # fmt: skip
    assert code == 2
    assert names in text


def test_a_dz_outside_the_support_polygon_is_refused(tmp_path, monkeypatch, capsys):
    path = write(tmp_path, "s1.toml", SUBJECT.format(mass=70.0, polygon=DZ_IN_FRONT_OF_THE_TOES))
    code, text = cli(
        monkeypatch, capsys, "run", "--sim", "--strategy", "mba", "--subject", str(path),
        "--out", str(tmp_path / "run"),
    )  # fmt: skip
    assert code == 2
    assert "outside the support polygon" in text


def test_a_dz_outside_the_support_polygon_names_the_polygon(tmp_path):
    path = write(tmp_path, "s1.toml", SUBJECT.format(mass=70.0, polygon=DZ_IN_FRONT_OF_THE_TOES))
    with pytest.raises(ProfileError) as err:
        load_subject(path)
    assert err.value.field == "dz.polygon"


@pytest.mark.parametrize(
    ("args", "complaint"),
    [
        (["run", "--sim", "--strategy", "bogus", "--out", "x"], "Invalid value for '--strategy'"),
        (["sim", "--strategies", "fsa,bogus", "--out", "x"], "unknown strategy 'bogus'"),
        (["bench", "--strategy", "bogus", "--ticks", "1"], "unknown strategy 'bogus'"),
        (["calibrate", "--subject", "x", "--mass", "-3", "--height", "1.7"], "--mass"),
        (["run", "--sim", "--dry-run", "--strategy", "mba"], "one of --sim and --dry-run"),
    ],
)
def test_bad_arguments_are_one_line_and_status_2(tmp_path, monkeypatch, capsys, args, complaint):
    monkeypatch.chdir(tmp_path)
    code, text = cli(monkeypatch, capsys, *args)
    assert code == 2
    assert complaint in text


def test_a_negative_sim_duration_is_refused(tmp_path, monkeypatch, capsys):
    code, text = cli(
        monkeypatch, capsys, "run", "--sim", "--strategy", "mba", "--duration", "-1",
        "--out", str(tmp_path / "run"),
    )  # fmt: skip
    assert code == 2
    assert "--duration" in text


def test_an_unreachable_robot_is_a_clear_error(tmp_path, monkeypatch, capsys):
    robot = write(
        tmp_path, "robot.toml",
        '[drivers.ur]\nhost = "127.0.0.1"\n[drivers.netft]\nhost = "127.0.0.1"\nport = 9\n'
        '[drivers.base]\nhost = "127.0.0.1"\nport = 9\n',
    )  # fmt: skip
    code, text = cli(
        monkeypatch, capsys, "run", "--strategy", "mba", "--robot", str(robot),
        "--subject", str(DEFAULT_SUBJECT), "--duration", "1", "--out", str(tmp_path / "run"),
    )  # fmt: skip
    assert code == 2
    assert "error: " in text and "UR" in text  # no ur_rtde, or nothing at 127.0.0.1


def test_the_robot_needs_the_persons_own_profile(tmp_path, monkeypatch, capsys):
    code, text = cli(
        monkeypatch, capsys, "run", "--strategy", "mba", "--out", str(tmp_path / "run"),
    )  # fmt: skip
    assert code == 2
    assert "--subject is required on the robot" in text
    assert "Traceback" not in text
    assert not (tmp_path / "run").exists()


@pytest.fixture
def busy_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        yield sock.getsockname()[1]


def test_a_port_in_use_for_the_mocap_is_a_clear_error(tmp_path, monkeypatch, capsys, busy_port):
    code, text = cli(
        monkeypatch, capsys, "calibrate", "--subject", "x", "--mass", "70", "--height", "1.75",
        "--xsens", f"127.0.0.1:{busy_port}", "--out", str(tmp_path / "x.toml"),
    )  # fmt: skip
    assert code == 2
    assert f"cannot bind the Xsens MVN receiver to 127.0.0.1:{busy_port}" in text
    assert not (tmp_path / "x.toml").exists()


def test_a_port_in_use_for_the_netft_emulator_is_a_clear_error(monkeypatch, capsys, busy_port):
    code, text = cli(monkeypatch, capsys, "emulate", "netft", "--port", str(busy_port))
    assert code == 2
    assert f"127.0.0.1:{busy_port}" in text
