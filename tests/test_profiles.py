"""Profile loading: the shipped profiles load; every bad input names the file and the field."""

from __future__ import annotations

import contextlib
import tempfile
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from balancebot.core.errors import ProfileError
from balancebot.core.profiles import (
    DEFAULT_ROBOT,
    DEFAULT_SUBJECT,
    DzSection,
    load_robot,
    load_subject,
    write_subject,
)


def test_shipped_profiles_load() -> None:
    robot = load_robot(DEFAULT_ROBOT)
    subject = load_subject(DEFAULT_SUBJECT)
    assert robot.control.rate_hz == 500.0
    assert robot.control.dt == pytest.approx(0.002)
    assert subject.dz is not None and subject.dz.polygon_F.shape == (4, 2)


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "p.toml"
    path.write_text(text)
    return path


BOWTIE = "[dz]\npolygon = [[0, 0], [0.1, 0.1], [0.1, 0], [0, 0.1]]\n"
SUBJECT = (
    """id = "s1"\nmass = {mass}\nheight = 1.7\nsex = "f"\nfoot_length = 0.25\nfoot_width = 0.09\n"""
)


@pytest.mark.parametrize(
    ("text", "field"),
    [
        (SUBJECT.format(mass=-70), "mass"),
        (SUBJECT.format(mass='"heavy"'), "mass"),
        (SUBJECT.format(mass=70).replace('"f"', '"x"'), "sex"),
        (SUBJECT.format(mass=70) + BOWTIE, "dz.polygon"),
        (SUBJECT.format(mass=70) + "shoe = 3\n", "shoe"),
    ],
)  # fmt: skip
def test_bad_subject_names_the_field(tmp_path: Path, text: str, field: str) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(ProfileError) as err:
        load_subject(path)
    assert err.value.field == field
    assert str(path) in str(err.value)


def test_bad_robot_field_is_named(tmp_path: Path) -> None:
    path = _write(tmp_path, "[admittance]\nmass = [10, 10, 10, 1, 1, -1]\n")
    with pytest.raises(ProfileError) as err:
        load_robot(path)
    assert err.value.field == "admittance.mass.5"


def test_missing_and_malformed_files(tmp_path: Path) -> None:
    with pytest.raises(ProfileError, match="no such file"):
        load_robot(tmp_path / "absent.toml")
    with pytest.raises(ProfileError, match="not valid TOML"):
        load_robot(_write(tmp_path, "[control\nrate_hz = 5"))


def test_subject_round_trip(tmp_path: Path) -> None:
    subject = load_subject(DEFAULT_SUBJECT)
    again = load_subject(write_subject(subject, tmp_path / "s.toml"))
    assert again == subject


@given(st.binary(max_size=200))
def test_random_bytes_never_escape_as_other_errors(data: bytes) -> None:
    with tempfile.NamedTemporaryFile(suffix=".toml") as f:
        f.write(data)
        f.flush()
        with contextlib.suppress(ProfileError):
            load_subject(f.name)


def test_dz_must_be_convex() -> None:
    with pytest.raises(ValueError, match="convex"):
        DzSection(polygon=[(0, 0), (0.1, 0.1), (0.1, 0), (0, 0.1)])


def test_a_partial_robot_profile_is_laid_over_the_default(tmp_path: Path) -> None:
    path = _write(
        tmp_path, "[strategy]\nk_p1 = 800.0\n[admittance]\ndamping = [60, 60, 60, 5, 5, 5]\n"
    )
    robot = load_robot(path)
    default = load_robot(DEFAULT_ROBOT)
    assert robot.strategy.k_p1 == 800.0 and robot.admittance.damping[0] == 60.0
    assert robot.strategy.hwa == default.strategy.hwa  # the rest of the table from the default
    assert (
        robot.model_copy(update={"strategy": default.strategy, "admittance": default.admittance})
        == default
    )
    with pytest.raises(ProfileError) as err:
        load_robot(_write(tmp_path, "[strategy]\nk_p1 = -5.0\n"))
    assert err.value.field == "strategy.k_p1"
    with pytest.raises(ProfileError) as err:
        load_robot(_write(tmp_path, "[strategy]\nkp1 = 5.0\n"))
    assert err.value.field == "strategy.kp1"


def test_the_posture_drift_per_tick_is_checked(tmp_path: Path) -> None:
    """λ = ik.posture_gain × control.dt must be in (0, 1]: 50/s at 10 Hz is 5 per tick."""
    path = _write(tmp_path, "[control]\nrate_hz = 10\n[ik]\nposture_gain = 50\n")
    with pytest.raises(ProfileError, match=r"posture_gain / control.rate_hz = 5 must") as err:
        load_robot(path)
    assert err.value.field == "ik.posture_gain, control.rate_hz"
