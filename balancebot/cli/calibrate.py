"""``balancebot calibrate``: record a person's widest oscillations, derive their deadband zone.

The person stands in the suit and sways as far as they can without stepping, forward,
backward and to both sides, for ``--duration`` seconds from the first sample. A live line shows
how far the CoP (the CoM ground projection) has gone so far in the feet frame F (origin midway
between the ankles, x forward, y left). The DZ is the polygon of robust extremes clipped to the
support polygon (:mod:`balancebot.balance.calibration`); it is written with the subject's
profile (``[dz] polygon`` in metres in F) and drawn in a PNG beside it. Malformed or foreign
datagrams are counted and reported, never fatal.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import click
from pydantic import ValidationError
from rich.console import Console
from rich.live import Live
from rich.text import Text

from balancebot.analysis.plots import plot_calibration
from balancebot.balance.calibration import CalibrationRecorder, Excursions
from balancebot.cli.options import robot_option
from balancebot.core.anthropometry import foot_size
from balancebot.core.errors import UsageError
from balancebot.core.geometry import area
from balancebot.core.profiles import (
    PROFILES_DIR,
    DzSection,
    SubjectProfile,
    load_robot,
    write_subject,
)
from balancebot.drivers.xsens import XsensReceiver
from balancebot.runtime.calibration import Recording, record_oscillations

NO_SAMPLE_TIMEOUT_S = 3.0  # no sample at all this long after the start → error
FEEDBACK_PERIOD_S = 0.1  # live line refresh
SUBJECT_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")  # also the profile's file name


class LiveFeedback:
    """The live line: elapsed time and the CoP excursions so far, refreshed at most every
    :data:`FEEDBACK_PERIOD_S`."""

    def __init__(self, live: Live, duration_s: float):
        self._live, self._duration_s = live, duration_s
        self._last = -math.inf

    def __call__(self, elapsed_s: float, excursions: Excursions) -> None:
        now = time.monotonic()
        if now - self._last < FEEDBACK_PERIOD_S:
            return
        self._last = now
        self._live.update(feedback_line(elapsed_s, self._duration_s, excursions))
        self._live.refresh()


def feedback_line(elapsed_s: float, duration_s: float, excursions: Excursions) -> Text:
    """`` 12.3/60 s  CoP so far: forward 9.8 backward 4.9 left 6.1 right 5.7 cm``."""
    line = Text(f"{elapsed_s:5.1f}/{duration_s:g} s  CoP so far:")
    for name, value in (
        ("forward", excursions.forward_cm),
        ("backward", excursions.backward_cm),
        ("left", excursions.left_cm),
        ("right", excursions.right_cm),
    ):
        line.append(f" {name} ")
        line.append(f"{value:.1f}", style="bold")
    line.append(" cm")
    return line


def summary_lines(recording: Recording, subject: SubjectProfile) -> list[str]:
    """The end-of-calibration summary printed to the terminal."""
    result, stats = recording.result, recording.stats
    e = result.excursions
    dz, sp = 100.0 * result.dz_F, 100.0 * result.support_F
    return [
        f"calibration of {subject.id!r}: {len(result.cop_F)} samples in "
        f"{recording.duration_s:.1f} s",
        f"CoP excursions from the ankle midpoint: forward {e.forward_cm:.1f} cm, backward "
        f"{e.backward_cm:.1f} cm, left {e.left_cm:.1f} cm, right {e.right_cm:.1f} cm",
        f"deadband zone: x {dz[:, 0].min():+.1f} to {dz[:, 0].max():+.1f} cm, y "
        f"{dz[:, 1].min():+.1f} to {dz[:, 1].max():+.1f} cm, {len(dz)} vertices, "
        f"{area(dz):.0f} cm² (support polygon x {sp[:, 0].min():+.1f} to "
        f"{sp[:, 0].max():+.1f} cm, y {sp[:, 1].min():+.1f} to {sp[:, 1].max():+.1f} cm)",
        f"stance width {100.0 * subject.stance_width:.1f} cm (ankle to ankle); feet "
        f"{100.0 * subject.foot_length:.1f} × {100.0 * subject.foot_width:.1f} cm",
        f"stream: {stats.received} datagrams accepted, {stats.delivered} samples used; "
        f"malformed {_by_reason(stats.malformed)}; from other senders {stats.foreign}; "
        f"other types or characters {stats.skipped}; incomplete samples {stats.incomplete}; "
        f"rejected samples {_by_reason(stats.rejected)}",
        *stats.notes,
    ]


def _by_reason(counts: Mapping[str, int]) -> str:
    """``7 (bad identifier 3, truncated 4)``, or ``0``."""
    detail = ", ".join(f"{reason} {n}" for reason, n in counts.items())
    return f"{sum(counts.values())} ({detail})" if detail else "0"


def _endpoint(
    _ctx: click.Context, _param: click.Parameter, text: str | None
) -> tuple[str, int] | None:
    if text is None:
        return None
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise click.BadParameter(f"{text!r} is not HOST:PORT (e.g. 0.0.0.0:9763)")
    return host, int(port)


def _subject_id(_ctx: click.Context, _param: click.Parameter, text: str) -> str:
    if not SUBJECT_ID.fullmatch(text):
        raise click.BadParameter(
            f"{text!r}: use letters, digits, '_', '-' or '.', starting with a letter or digit"
        )
    return text


@click.command("calibrate")
@click.option("--subject", "subject_id", required=True, callback=_subject_id, help="Subject id.")
@click.option(
    "--mass", type=click.FloatRange(20, 250, min_open=True, max_open=True), required=True,
    help="Body mass [kg].",
)  # fmt: skip
@click.option(
    "--height", type=click.FloatRange(1.0, 2.3, min_open=True, max_open=True), required=True,
    help="Body height [m], e.g. 1.72.",
)  # fmt: skip
@click.option(
    "--sex", type=click.Choice(["f", "m"]), default="m", show_default=True,
    help="For the foot-size defaults.",
)  # fmt: skip
@click.option(
    "--foot-length", type=click.FloatRange(0.15, 0.40, min_open=True, max_open=True),
    help="Heel to toe tip [m]  [default: from the height and sex, de Leva 1996].",
)  # fmt: skip
@click.option(
    "--foot-width", type=click.FloatRange(0.05, 0.20, min_open=True, max_open=True),
    help="Foot width [m]  [default: 0.055 × height, Winter].",
)  # fmt: skip
@click.option(
    "--duration", "duration_s", type=click.FloatRange(0, min_open=True), default=60.0,
    show_default=True, help="Seconds to record, from the first sample.",
)  # fmt: skip
@click.option(
    "--xsens", "xsens_endpoint", callback=_endpoint, metavar="HOST:PORT",
    help="Address to receive MVN on  [default: drivers.xsens of the robot profile].",
)  # fmt: skip
@robot_option
@click.option(
    "--out", "out_path", type=click.Path(path_type=Path, dir_okay=False),
    help="Subject profile to write  [default: profiles/subjects/ID.toml].",
)  # fmt: skip
def calibrate(
    subject_id: str,
    mass: float,
    height: float,
    sex: str,
    foot_length: float | None,
    foot_width: float | None,
    duration_s: float,
    xsens_endpoint: tuple[str, int] | None,
    robot_path: Path,
    out_path: Path | None,
) -> None:
    """Record the widest oscillations a person can make and write their deadband zone.

    Ask the person to sway as far as they can without stepping or lifting their heels or
    toes: forward, backward, left and right, then in circles. The DZ (robust extremes of the
    CoP, clipped to the support polygon) is written to the subject profile, with a PNG beside it.
    """
    xsens = load_robot(robot_path).drivers.xsens
    if xsens_endpoint is not None:
        xsens = xsens.model_copy(update=dict(zip(("host", "port"), xsens_endpoint, strict=True)))
    default_length, default_width = foot_size(height, sex)  # type: ignore[arg-type]
    subject = _subject(
        id=subject_id,
        mass=mass,
        height=height,
        sex=sex,
        foot_length=foot_length or default_length,
        foot_width=foot_width or default_width,
    )
    out_path = out_path or PROFILES_DIR / "subjects" / f"{subject_id}.toml"
    console = Console()
    with XsensReceiver(xsens, time.monotonic) as receiver:
        click.echo(
            f"listening for Xsens MVN on {xsens.host}:{receiver.port}; recording "
            f"{duration_s:g} s from the first sample: sway as far as you can without stepping"
        )
        with Live(
            Text("waiting for the first sample…"),
            console=console,
            auto_refresh=False,
            transient=True,  # replaced by the final line below, terminal or not
        ) as live:
            recording = record_oscillations(
                receiver,
                CalibrationRecorder(subject),
                duration_s,
                LiveFeedback(live, duration_s),
                NO_SAMPLE_TIMEOUT_S,
            )
    result = recording.result
    console.print(feedback_line(recording.duration_s, duration_s, result.excursions))
    dz_F = result.dz_F
    subject = _subject(
        **subject.model_dump(exclude={"dz", "stance_width"}),
        stance_width=round(recording.stance_width_m, 4),
        dz=DzSection(polygon=[(float(x), float(y)) for x, y in dz_F]),
    )
    write_subject(subject, out_path)
    plot_path = plot_calibration(result, subject_id, out_path.with_suffix(".png"))
    for line in summary_lines(recording, subject):
        click.echo(line)
    click.echo(f"wrote {out_path} and {plot_path}")


def _subject(**fields: Any) -> SubjectProfile:
    """A validated subject profile; a value out of range is a :class:`UsageError`."""
    try:
        return SubjectProfile(**fields)
    except ValidationError as err:
        first = err.errors()[0]
        field = ".".join(str(p) for p in first["loc"])
        raise UsageError(f"subject profile field {field}: {first['msg']}") from None
