"""Reports: exact files, columns and keys, null where undefined, and non-empty plots."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from rich.console import Console
from test_trials import BWD_KNOTS, FWD_KNOTS, FWD_X, synthetic_log

from balancebot.analysis.indices import INDEX_NAMES, SubjectInfo, TrialResult
from balancebot.analysis.report import analyse_logs, render_table, write_report
from balancebot.analysis.runlog import RunLogError

TRIAL_COLUMNS = [
    "subject", "sex", "mass_kg", "height_m", "strategy", "direction", "trial", "success",
    "dt_out_s", "dmax_cm", "fmax_x_pct", "fmax_z_pct",
]  # fmt: skip
SESSION_KNOTS = [*FWD_KNOTS, *((t + 7.0, x) for t, x in BWD_KNOTS[1:])]  # fwd then bwd
STEP_KNOTS = [(0.0, 0.0), (1.0, 0.0), (2.0, FWD_X), (3.0, FWD_X + 0.06), (3.5, 0.0), (4.0, 0.0)]
META = {"subject": "S01", "sex": "m", "mass_kg": 70.0, "height_m": 1.75}


def _recordings(root: Path) -> dict[str, Path]:
    """An FSA session (fwd, bwd) in a run directory, an HWA one (a step) with a named meta."""
    fsa = synthetic_log(root / "S01_fsa" / "log.csv", SESSION_KNOTS)
    (fsa.parent / "meta.json").write_text(json.dumps(META | {"strategy": "fsa"}))
    hwa = synthetic_log(root / "S01_hwa.csv", STEP_KNOTS, steps_s=[2.5])
    (root / "S01_hwa.meta.json").write_text(json.dumps(META | {"strategy": "hwa"}))
    return {"fsa": fsa, "hwa": hwa}


def _cohort() -> list[TrialResult]:
    """Eight more subjects for whom FSA always has the larger D_max than MBA (p = 0.0078)."""
    results = []
    for k in range(2, 10):
        for strategy, dmax in (("fsa", 3.0 + 0.1 * k), ("mba", 1.5)):
            results.append(
                TrialResult(
                    f"S{k:02d}", "f", 60.0, 1.6, strategy, "fwd", 1, True, 1.2, dmax, 4.0, 2.0
                )
            )
    return results


def test_indices_from_logs(tmp_path: Path) -> None:
    logs = _recordings(tmp_path)
    results = analyse_logs([logs["fsa"], logs["hwa"]]).results
    assert [(r.strategy, r.direction, r.trial, r.success) for r in results] == [
        ("fsa", "fwd", 1, True), ("fsa", "bwd", 2, True), ("hwa", "fwd", 1, False),
    ]  # fmt: skip
    assert results[0].dt_out_s == pytest.approx(1.5) and results[2].dt_out_s is None
    assert (results[0].subject, results[0].mass_kg) == ("S01", 70.0)
    heavier = analyse_logs([logs["fsa"]], {"S01": SubjectInfo("S01", "m", 140.0, 1.75)}).results
    assert heavier[0].fmax_x_pct == pytest.approx(results[0].fmax_x_pct / 2)


def test_missing_meta_is_a_clear_error(tmp_path: Path) -> None:
    log = synthetic_log(tmp_path / "bare.csv", FWD_KNOTS)
    with pytest.raises(RunLogError, match="no meta file"):
        analyse_logs([log])
    (tmp_path / "bare.meta.json").write_text(json.dumps({"subject": "S01", "strategy": "fsa"}))
    with pytest.raises(RunLogError, match=r"bare\.meta\.json: meta key 'sex' missing"):
        analyse_logs([log])


def test_write_report(tmp_path: Path) -> None:
    logs = _recordings(tmp_path / "rec")
    results = analyse_logs(logs.values()).results + _cohort()
    summary = write_report(tmp_path / "out", results, {"seed": 7, "k_p1": 900.0}, logs)
    out = tmp_path / "out"

    rows = list(csv.reader((out / "trials.csv").read_text().splitlines()))
    assert rows[0] == TRIAL_COLUMNS and len(rows) == 1 + len(results)
    hwa_row = dict(zip(TRIAL_COLUMNS, rows[3], strict=True))
    assert hwa_row["strategy"] == "hwa" and hwa_row["success"] == "0" and hwa_row["dt_out_s"] == ""
    assert float(hwa_row["dmax_cm"]) == pytest.approx(3.0)

    data = json.loads((out / "summary.json").read_text())
    assert data == json.loads(json.dumps(summary))
    assert list(data) == ["config", "results", "sign_tests", "elbow"]
    assert data["config"]["seed"] == 7 and data["elbow"] == {}  # no elbow changes given
    assert list(data["results"]) == ["fsa", "mba", "hwa"]
    hwa_fwd = data["results"]["hwa"]["fwd"]
    assert list(hwa_fwd) == ["n_trials", "n_success", *INDEX_NAMES]
    assert (hwa_fwd["n_trials"], hwa_fwd["n_success"]) == (1, 0)
    assert hwa_fwd["dt_out_s"] == {"mean": None, "std": None}  # failed: undefined
    assert hwa_fwd["dmax_cm"]["std"] is None and hwa_fwd["dmax_cm"]["mean"] == pytest.approx(3.0)
    assert data["results"]["mba"]["bwd"]["n_trials"] == 0
    assert all(
        list(t) == ["index", "direction", "a", "b", "n", "p_value"] for t in data["sign_tests"]
    )
    dmax = next(
        t for t in data["sign_tests"]
        if (t["index"], t["direction"], t["a"], t["b"]) == ("dmax_cm", "fwd", "fsa", "mba")
    )  # fmt: skip
    assert dmax["n"] == 8 and dmax["p_value"] == pytest.approx(2 / 256)
    assert any(t["p_value"] is None for t in data["sign_tests"])

    table = (out / "table.md").read_text()
    assert "| FSA | FWD | 9/9 |" in table and "| HWA | FWD | 0/1 | — |" in table
    assert "0.0078 **" in table and "±" in table
    assert "Elbow" not in table

    plots = sorted(p.name for p in (out / "plots").iterdir())
    assert plots == sorted(
        ["example_fsa.png", "example_hwa.png", *(f"box_{i}.png" for i in INDEX_NAMES)]
    )
    for png in (out / "plots").iterdir():
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000


def test_render_table(tmp_path: Path) -> None:
    summary = write_report(tmp_path, _cohort(), {})
    table = render_table(summary)
    assert table.row_count == 4 and len(table.columns) == 3 + len(INDEX_NAMES)
    console = Console(record=True, width=140)
    console.print(table)
    text = console.export_text()
    assert "Δt_out [s]" in text and "1.50 ± 0.00" in text and "8/8" in text
