"""Figures: one trial's time course, and box plots of an index per strategy and direction.

Figures are drawn on :class:`matplotlib.figure.Figure` objects (Agg, no display, no pyplot).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from balancebot.analysis.indices import INDEX_LABELS, TrialResult
from balancebot.analysis.runlog import RunLogData
from balancebot.analysis.statistics import PairedSignTest, stars, strategy_order
from balancebot.analysis.trials import DIRECTIONS, Trial
from balancebot.balance.calibration import CalibrationResult


def dz_limits_x(log: RunLogData, trials: Sequence[Trial]) -> tuple[float | None, float | None]:
    """(backward, forward) DZ limits along x [m], from the CoP and ``dist_out`` while outside.

    Beyond the forward border it lies at ``cop_x − dist_out``, beyond the backward one at
    ``cop_x + dist_out`` (borders taken ⟂ x); the median over every out tick of the trials in
    that direction. None for a direction without trials.
    """
    cop_x, dist, dz = log["cop_x"], log["dist_out"], log["dz_state"]
    limits: dict[str, float | None] = {}
    for direction, sign in (("bwd", 1.0), ("fwd", -1.0)):
        rows = [np.arange(tr.start, tr.stop) for tr in trials if tr.direction == direction]
        idx = np.concatenate(rows) if rows else np.array([], dtype=int)
        idx = idx[dz[idx] != 0]
        border = cop_x[idx] + sign * dist[idx]
        border = border[np.isfinite(border)]
        limits[direction] = float(np.median(border)) if border.size else None
    return limits["bwd"], limits["fwd"]


def _shade_out(ax: Axes, t: np.ndarray, out: np.ndarray) -> None:
    edges = np.diff(np.concatenate(([0], out.astype(np.int8), [0])))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    for k, (a, b) in enumerate(zip(starts, ends, strict=True)):
        label = "out of DZ" if k == 0 else None
        ax.axvspan(t[a], t[b - 1], color="tab:red", alpha=0.12, lw=0, label=label)


def plot_trial(
    log: RunLogData,
    trial: Trial,
    out_path: Path | str,
    title: str,
    dz_x: tuple[float | None, float | None] | None = None,
    margin_s: tuple[float, float] = (2.0, 1.0),
) -> Path:
    """Four panels of one trial, ``margin_s`` before the exit and after the end, to a PNG.

    Left, on a shared time axis: CoP x with the DZ limits ``dz_x`` = (backward, forward) [m]
    (derived with :func:`dz_limits_x` from this trial when not given) and the out-of-DZ periods
    shaded; the human force on the handle; the elbow angle; a failed trial's end marked.
    Right: the hand and the admittance reference in the x–z plane.
    """
    t = log["t"]
    window = (t >= trial.t_exit_s - margin_s[0]) & (t <= trial.t_end_s + margin_s[1])
    tw = t[window]
    out = (log["dz_state"][window] != 0) & np.isfinite(log["dz_state"][window])
    bwd_x, fwd_x = dz_x if dz_x is not None else dz_limits_x(log, [trial])

    fig = Figure(figsize=(11, 8), layout="constrained")
    grid = fig.add_gridspec(3, 2, width_ratios=(1.6, 1))
    ax_cop = fig.add_subplot(grid[0, 0])
    ax_f = fig.add_subplot(grid[1, 0], sharex=ax_cop)
    ax_el = fig.add_subplot(grid[2, 0], sharex=ax_cop)
    ax_path = fig.add_subplot(grid[:, 1])

    ax_cop.plot(tw, log["cop_x"][window], color="k", label="CoP x")
    for x, name, style in ((fwd_x, "DZ forward limit", "--"), (bwd_x, "DZ backward limit", ":")):
        if x is not None:
            ax_cop.axhline(x, color="tab:blue", ls=style, label=name)
    ax_cop.set_ylabel("CoP x [m]")

    for column, color in (("f_x", "tab:red"), ("f_y", "tab:green"), ("f_z", "tab:blue")):
        if column in log:
            ax_f.plot(tw, log[column][window], color=color, label=column)
    ax_f.set_ylabel("human force [N]")

    if "elbow_rad" in log and np.isfinite(log["elbow_rad"][window]).any():
        ax_el.plot(tw, np.degrees(log["elbow_rad"][window]), color="tab:purple", label="elbow")
    else:
        ax_el.text(0.5, 0.5, "elbow angle not recorded", transform=ax_el.transAxes, ha="center")
    ax_el.set_ylabel("elbow flexion [deg]")
    ax_el.set_xlabel("time [s]")
    for ax in (ax_cop, ax_f, ax_el):
        _shade_out(ax, tw, out)
        if not trial.success:
            ax.axvline(trial.t_end_s, color="k", ls="-.", label=trial.outcome.replace("_", " "))
        ax.legend(loc="best", fontsize="small")
        ax.grid(alpha=0.3)

    ax_path.plot(log["ee_x"][window], log["ee_z"][window], color="k", label="hand (ee)")
    ax_path.plot(
        log["ref_x"][window], log["ref_z"][window], color="tab:orange", ls="--", marker="x",
        markevery=max(1, int(window.sum()) // 25), label="reference",
    )  # fmt: skip
    exit_xz = log["ee_x"][trial.start], log["ee_z"][trial.start]
    ax_path.plot(*exit_xz, "o", color="tab:red", label="hand at exit")
    ax_path.set_xlabel("x [m]")
    ax_path.set_ylabel("z [m]")
    ax_path.set_aspect("equal", adjustable="datalim")
    ax_path.legend(loc="best", fontsize="small")
    ax_path.grid(alpha=0.3)
    fig.suptitle(title)
    return save_figure(fig, out_path)


def draw_bracket(ax: Axes, x_a: float, x_b: float, y: float, tick: float, text: str) -> None:
    ax.plot([x_a, x_a, x_b, x_b], [y - tick, y, y, y - tick], color="k", lw=0.8)
    ax.text((x_a + x_b) / 2, y, text, ha="center", va="bottom")


def plot_index_boxes(
    results: Sequence[TrialResult],
    index: str,
    out_path: Path | str,
    tests: Sequence[PairedSignTest] = (),
) -> Path:
    """Box plots of ``index`` over the trials, per strategy, one panel per direction, to a PNG.

    Significant sign tests of this index (p < 0.05) are drawn as brackets with stars.
    """
    strategies = strategy_order(r.strategy for r in results)
    fig = Figure(figsize=(4 + 1.2 * len(strategies), 4), layout="constrained")
    axes = fig.subplots(1, len(DIRECTIONS), sharey=True, squeeze=False)[0]
    for ax, direction in zip(axes, DIRECTIONS, strict=True):
        data = [
            [v for r in results if r.strategy == s and r.direction == direction
             if (v := getattr(r, index)) is not None]
            for s in strategies
        ]  # fmt: skip
        ax.boxplot(data)
        ax.set_xticks(range(1, len(strategies) + 1), [s.upper() for s in strategies])
        top = max((max(d) for d in data if d), default=1.0)
        step = 0.08 * (abs(top) or 1.0)
        level = top
        for test in tests:
            mark = stars(test.test.p_value)
            if test.index == index and test.direction == direction and mark:
                level += step
                x_a, x_b = strategies.index(test.a) + 1, strategies.index(test.b) + 1
                draw_bracket(ax, x_a, x_b, level, step / 4, mark)
        ax.set_title(direction.upper())
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel(INDEX_LABELS[index])
    return save_figure(fig, out_path)


def save_figure(fig: Figure, out_path: Path | str) -> Path:
    path = Path(out_path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path


def plot_calibration(result: CalibrationResult, subject_id: str, path: Path) -> Path:
    """PNG of the CoP trace with the DZ and the support polygon, feet frame F, in cm."""
    fig = Figure(figsize=(6.4, 6.4), layout="constrained")
    ax = fig.add_subplot()
    cop_cm, dz_cm, support_cm = (100.0 * a for a in (result.cop_F, result.dz_F, result.support_F))
    ax.fill(*_closed(support_cm).T, color="0.92", label="support polygon")
    ax.plot(*_closed(support_cm).T, color="0.4", lw=1.0)
    ax.plot(*cop_cm.T, color="tab:blue", lw=0.6, alpha=0.7, label="CoP (CoM ground projection)")
    ax.fill(*_closed(dz_cm).T, color="tab:green", alpha=0.25, label="deadband zone")
    ax.plot(*_closed(dz_cm).T, color="tab:green", lw=1.5)
    ax.plot(0.0, 0.0, "k+", ms=10, label="ankle midpoint")
    ax.set_aspect("equal")
    ax.set_xlabel("x forward [cm] (feet frame)")
    ax.set_ylabel("y left [cm] (feet frame)")
    ax.set_title(f"Calibration of {subject_id}: {len(cop_cm)} samples")
    ax.grid(True, lw=0.3)
    ax.legend(loc="best", fontsize="small")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    return path


def _closed(polygon: np.ndarray) -> np.ndarray:
    return np.vstack([polygon, polygon[:1]])
