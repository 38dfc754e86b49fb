"""``balancebot report`` end to end on constructed logs: where it finds them, the trials it
segments, the files it writes, and its errors."""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from balancebot.analysis.indices import INDEX_NAMES
from balancebot.analysis.runlog import RunLogError
from balancebot.cli.report import find_logs, report
from balancebot.core.errors import UsageError
from balancebot.runtime.recording import RunLog

DT = 0.01  # s
FWD_X, BWD_X = 0.08, -0.05  # m, the DZ along x
SUBJECTS = {"S01": ("f", 60.0, 1.62), "S02": ("m", 80.0, 1.80)}


def cop_knots(fwd_peak_m: float, bwd_peak_m: float) -> list[tuple[float, float]]:
    """Quiet, a forward excursion peaking at 2 s, quiet, a backward one peaking at 5.5 s."""
    return [(0.0, 0.0), (1.0, 0.0), (2.0, fwd_peak_m), (3.0, 0.0), (4.5, 0.0),
            (5.5, bwd_peak_m), (6.5, 0.0), (7.5, 0.0)]  # fmt: skip


def write_log(
    path: Path, knots: Sequence[tuple[float, float]], step_s: float | None = None
) -> Path:
    """A run log whose CoP x follows ``knots``; the DZ state and distance follow from it, the
    human force pushes back (100 N per cm beyond the border along x, 40 % of it along z)."""
    t = np.arange(0.0, knots[-1][0] + DT / 2, DT)
    x = np.interp(t, *zip(*knots, strict=True))
    dist = np.maximum(x - FWD_X, BWD_X - x)
    with RunLog(path) as log:
        for k in range(len(t)):
            out = dist[k] > 0
            state = 0 if not out else 1 if k == 0 or dist[k - 1] <= 0 else 2
            f_x = -np.sign(x[k]) * 1e4 * max(dist[k], 0.0)
            step = step_s is not None and abs(t[k] - step_s) < DT / 2
            log.write(
                {"t": t[k], "cop_x": x[k], "cop_y": 0.0, "dz_state": state,
                 "dist_out": dist[k], "fresh": 1, "f_x": f_x, "f_y": 0.0, "f_z": 0.4 * abs(f_x),
                 "ee_x": 0.4 + 0.3 * x[k], "ee_y": -0.2, "ee_z": 1.0, "ref_x": 0.4,
                 "ref_y": -0.2, "ref_z": 1.0, "mode": "run", "fault": "step" if step else ""}
            )  # fmt: skip
    return path


def write_meta(path: Path, subject: str, strategy: str) -> None:
    sex, mass_kg, height_m = SUBJECTS[subject]
    meta = {"subject": subject, "sex": sex, "mass_kg": mass_kg, "height_m": height_m}
    path.write_text(json.dumps(meta | {"strategy": strategy}), encoding="utf-8")


def campaign(root: Path) -> Path:
    """Like ``balancebot sim``: runs/<subject>_<strategy>_1.csv + .meta.json. FSA lets the
    CoP go 4 cm beyond the border, MBA 1 cm (fwd) and 2 cm (bwd)."""
    peaks = {"fsa": (FWD_X + 0.04, BWD_X - 0.04), "mba": (FWD_X + 0.01, BWD_X - 0.02)}
    for subject in SUBJECTS:
        for strategy, (fwd, bwd) in peaks.items():
            log = write_log(root / "runs" / f"{subject}_{strategy}_1.csv", cop_knots(fwd, bwd))
            write_meta(log.with_suffix(".meta.json"), subject, strategy)
    return root


def run_dir(root: Path) -> Path:
    """Like ``balancebot run``: log.csv + meta.json; S01 with HWA steps in the forward fall."""
    write_log(root / "log.csv", cop_knots(FWD_X + 0.05, BWD_X - 0.01), step_s=2.0)
    write_meta(root / "meta.json", "S01", "hwa")
    return root


def read_trials(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def test_report_of_a_campaign_and_a_run(tmp_path: Path) -> None:
    sim, session = campaign(tmp_path / "sim"), run_dir(tmp_path / "session")
    out = tmp_path / "report"
    result = CliRunner().invoke(report, [str(sim), str(session), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "Balance performance" in result.output and "10 trials of 2 subjects" in result.output

    rows = read_trials(out / "trials.csv")
    assert len(rows) == 10  # (2 subjects × 2 strategies + the HWA session) × (fwd, bwd)
    s01_fsa = [r for r in rows if r["subject"] == "S01" and r["strategy"] == "fsa"]
    assert [(r["direction"], r["trial"], r["success"]) for r in s01_fsa] == [
        ("fwd", "1", "1"), ("bwd", "2", "1"),
    ]  # fmt: skip
    # forward: out while 0.12 (t − 1) > 0.08 on the way up and down, i.e. 1.67 … 2.33 s
    assert float(s01_fsa[0]["dt_out_s"]) == pytest.approx(2 / 3, abs=2 * DT)
    assert float(s01_fsa[0]["dmax_cm"]) == pytest.approx(4.0, abs=0.05)
    mba_bwd = [r for r in rows if r["strategy"] == "mba" and r["direction"] == "bwd"]
    assert [float(r["dmax_cm"]) for r in mba_bwd] == pytest.approx([2.0, 2.0], abs=0.05)
    # F_max,X: 100 N/cm × 4 cm = 400 N over 60 kg × g
    assert float(s01_fsa[0]["fmax_x_pct"]) == pytest.approx(400 / (60 * 9.81) * 100, rel=0.02)

    hwa = [r for r in rows if r["strategy"] == "hwa"]
    assert [(r["direction"], r["success"], r["dt_out_s"]) for r in hwa] == [
        ("fwd", "0", ""), ("bwd", "1", "0.33"),
    ]  # fmt: skip
    assert float(hwa[0]["dmax_cm"]) == pytest.approx(5.0, abs=0.05)  # the step at the peak

    summary = json.loads((out / "summary.json").read_text())
    assert list(summary["results"]) == ["fsa", "mba", "hwa"]
    assert summary["results"]["hwa"]["fwd"]["n_success"] == 0
    assert summary["results"]["fsa"]["bwd"]["n_trials"] == 2
    assert summary["config"]["n_logs"] == 5
    assert summary["elbow"] == {}  # recorded-like logs: no person events, nothing to say
    assert (out / "table.md").read_text().startswith("# Balance performance per strategy")
    plots = sorted(p.name for p in (out / "plots").iterdir())
    assert plots == sorted(
        [f"box_{i}.png" for i in INDEX_NAMES] + [f"example_{s}.png" for s in ("fsa", "hwa", "mba")]
    )


def test_report_of_one_run_directory_writes_beside_the_log(tmp_path: Path) -> None:
    session = run_dir(tmp_path / "session")
    result = CliRunner().invoke(report, [str(session)])
    assert result.exit_code == 0, result.output
    assert len(read_trials(session / "trials.csv")) == 2
    again = CliRunner().invoke(report, [str(session)])  # trials.csv is not taken for a log
    assert again.exit_code == 0 and len(read_trials(session / "trials.csv")) == 2


def test_find_logs_orders_numbers_as_numbers(tmp_path: Path) -> None:
    for subject in ("S10", "S2", "S1"):
        log = write_log(tmp_path / "runs" / f"{subject}_fsa_1.csv", [(0.0, 0.0), (0.1, 0.0)])
        write_meta(log.with_suffix(".meta.json"), "S01", "fsa")
    names = [p.stem for p in find_logs([tmp_path])]
    assert names == ["S1_fsa_1", "S2_fsa_1", "S10_fsa_1"]


def invoke_error(args: list[str]) -> BaseException:
    result = CliRunner().invoke(report, args)
    assert result.exit_code != 0
    return result.exception


def test_a_directory_without_logs_is_a_clear_error(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "notes.csv").write_text("a,b\n1,2\n")
    err = invoke_error([str(tmp_path / "empty")])
    assert isinstance(err, UsageError)
    assert str(err).startswith(f"{tmp_path / 'empty'}: no run logs here")


def test_a_missing_meta_file_is_a_clear_error(tmp_path: Path) -> None:
    sim = campaign(tmp_path / "sim")
    (sim / "runs" / "S02_mba_1.meta.json").unlink()
    err = invoke_error([str(sim)])
    assert isinstance(err, RunLogError)
    assert str(err) == (
        f"{sim / 'runs' / 'S02_mba_1.csv'}: no meta file: "
        "expected S02_mba_1.meta.json or meta.json beside it"
    )


def test_a_meta_file_without_the_subject_data_is_a_clear_error(tmp_path: Path) -> None:
    session = run_dir(tmp_path / "session")
    (session / "meta.json").write_text(json.dumps({"subject": "S01", "strategy": "hwa"}))
    err = invoke_error([str(session)])
    assert isinstance(err, RunLogError) and "meta key 'sex' missing" in str(err)


def test_bad_inputs_are_clear_errors(tmp_path: Path) -> None:
    session, notes = run_dir(tmp_path / "session"), tmp_path / "notes.csv"
    notes.write_text("a,b\n1,2\n")
    assert "not a run log" in str(invoke_error([str(notes)]))
    err = invoke_error([str(session / "log.csv")])
    assert isinstance(err, UsageError) and "--out" in str(err)
    quiet = tmp_path / "quiet"
    write_log(quiet / "log.csv", [(0.0, 0.0), (2.0, 0.01)])
    write_meta(quiet / "meta.json", "S02", "fsa")
    assert "no trial (exit from the DZ) in the 1 logs" in str(invoke_error([str(quiet)]))
