"""`balancebot sweep`: dotted paths checked against the schemas, a small grid end to end, and
common random numbers (the grid point at the profile's own values is the plain campaign)."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
from click.testing import CliRunner

from balancebot.cli.app import cli
from balancebot.core.errors import ProfileError, UsageError
from balancebot.core.profiles import DEFAULT_SUBJECT, load_robot
from balancebot.experiment.campaign import CampaignConfig, run_campaign
from balancebot.experiment.cohort import drawn_people
from balancebot.experiment.executor import LocalPool
from balancebot.experiment.sweep import parse_axes
from balancebot.sim.params import parse_path, parse_values, with_person_values, with_robot_values

ROBOT = load_robot()
K_P1 = ROBOT.strategy.k_p1  # the profile's own spring
CONFIG = CampaignConfig(subjects=1, trials=1, strategies=("mba",), seed=5)
PEOPLE = drawn_people(CONFIG)


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("strategy.kp1=3", "unknown field 'kp1' in strategy"),
        ("admittance.damping=60:240:4", "list of 6 numbers"),
        ("admittance.damping.0-6=60", "out of 0–5"),
        ("drivers.base.host=1", "not a number field"),
        ("person.ankle.kp=1", "unknown field 'kp' in ankle"),
        ("person.grip_stiffness_N_m=soft", "not a number"),
        ("strategy.k_p1=1:2", "FIRST:LAST:COUNT"),
        ("strategy.k_p1=100,50%", "all absolute or all in per cent"),
        ("strategy.k_p1", "PATH=VALUES"),
        ("admittance.damping.2-3=50%", "elements differ"),
    ],
)
def test_bad_paths_and_values_are_named(spec: str, message: str) -> None:
    with pytest.raises(UsageError, match=message):
        parse_axes([spec], ROBOT, PEOPLE)


def test_a_value_out_of_range_names_the_field() -> None:
    with pytest.raises(ProfileError) as err:
        parse_axes(["strategy.k_p1=300,-1"], ROBOT, PEOPLE)
    assert err.value.field == "strategy.k_p1"
    assert "greater than 0" in str(err.value)


def test_values_set_where_the_path_points() -> None:
    path = parse_path("admittance.damping.0-2", ROBOT, None)
    robot = with_robot_values(ROBOT, [(path, 60.0)])
    assert robot.admittance.damping == (60.0, 60.0, 60.0, 10.0, 10.0, 10.0)
    assert robot.strategy == ROBOT.strategy
    assert parse_path("robot.strategy.k_p1", ROBOT, None).fields == ("strategy", "k_p1")
    person = PEOPLE.persons[0]
    k_p = parse_path("person.ankle.k_p", ROBOT, person)
    changed = with_person_values(person, [(k_p, 2.0 * person.ankle.k_p)])
    assert changed.ankle.k_p == 2.0 * person.ankle.k_p
    assert changed.ankle.k_int == person.ankle.k_int and changed.arm == person.arm
    assert parse_values("x", "60:240:4").numbers == (60.0, 120.0, 180.0, 240.0)
    assert parse_values("x", "70%,130%").numbers == (0.7, 1.3)


def test_a_grid_runs_end_to_end_with_common_random_numbers(tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    args = [
        "sweep", "--subjects", "1", "--trials", "1", "--seed", "5",
        "--set", f"strategy.k_p1={K_P1:g},3000", "--set", "person.grip_stiffness_N_m=100%,80%",
        "--out", str(out),
    ]  # fmt: skip
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    rows = list(csv.DictReader((out / "sweep.csv").read_text().splitlines()))
    grid = [(r["strategy.k_p1"], r["person.grip_stiffness_N_m [×]"]) for r in rows]
    own = f"{K_P1:g}"
    assert grid == [(own, "1"), (own, "0.8"), ("3000", "1"), ("3000", "0.8")]
    assert {f"sweep_{i}.png" for i in ("dt_out_s", "dmax_cm")} <= {
        p.name for p in (out / "plots").iterdir()
    }
    assert (out / "table.md").read_text().startswith("# Sweep")
    with LocalPool(2) as pool:
        plain = run_campaign(CONFIG, ROBOT, tmp_path / "plain", executor=pool).results
    (trial,) = plain
    first = rows[0]  # the profile's own k_p1 and the person's own grip: the plain campaign
    assert first["direction"] == trial.direction and first["n_trials"] == "1"
    assert float(first["dmax_cm_mean"]) == pytest.approx(trial.dmax_cm, rel=1e-5)
    assert float(first["fmax_x_pct_mean"]) == pytest.approx(trial.fmax_x_pct, rel=1e-5)
    stiffer = rows[2]  # same person and noise, a stiffer spring: a smaller excursion
    assert float(stiffer["dmax_cm_mean"]) < float(first["dmax_cm_mean"])


def test_one_persons_profile_is_swept_without_calibration(tmp_path: Path) -> None:
    args = [
        "sweep", "--subject", str(DEFAULT_SUBJECT), "--trials", "1",
        "--set", "strategy.k_p1=1500", "--out", str(tmp_path),
    ]  # fmt: skip
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    assert "calibration" not in result.output
    (row,) = csv.DictReader((tmp_path / "sweep.csv").read_text().splitlines())
    assert row["n_trials"] == "1" and row["strategy"] == "mba"
