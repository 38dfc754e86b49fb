"""Record a person's widest oscillations from the suit's stream into the DZ calibration
(:mod:`balancebot.balance.calibration`), for ``balancebot calibrate``."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from balancebot.balance.calibration import CalibrationRecorder, CalibrationResult, Excursions
from balancebot.core.errors import DriverError
from balancebot.drivers.xsens import XsensReceiver, XsensStats

POLL_S = 0.002  # sleep between socket drains when nothing arrived
Progress = Callable[[float, Excursions], None]  # elapsed s, excursions so far


@dataclass(frozen=True)
class Recording:
    """What the receiver loop collected: the calibration trace and the stream's health."""

    result: CalibrationResult
    stance_width_m: float  # median ankle-to-ankle distance over the recording
    duration_s: float  # from the first sample to the last
    stats: XsensStats


def record_oscillations(
    receiver: XsensReceiver,
    recorder: CalibrationRecorder,
    duration_s: float,
    progress: Progress,
    no_sample_timeout_s: float,
) -> Recording:
    """Drain ``receiver`` into ``recorder`` for ``duration_s`` from the first sample.

    Raises :class:`DriverError` when no sample arrives within ``no_sample_timeout_s``.
    """
    start = now = time.monotonic()
    first: float | None = None
    stances: list[float] = []
    while first is None or now - first < duration_s:
        sample = receiver.latest()
        now = time.monotonic()
        if sample is not None:
            first = now if first is None else first
            excursions = recorder.ingest(sample)
            stances.append(math.dist(sample.T_W_foot_left[:2, 3], sample.T_W_foot_right[:2, 3]))
            progress(now - first, excursions)
        elif first is None and now - start > no_sample_timeout_s:
            raise DriverError(_no_samples_message(receiver, no_sample_timeout_s))
        else:
            time.sleep(POLL_S)
    return Recording(
        result=recorder.finish(),
        stance_width_m=float(np.median(stances)),
        duration_s=time.monotonic() - first,
        stats=receiver.stats,
    )


def _no_samples_message(receiver: XsensReceiver, timeout_s: float) -> str:
    stats = receiver.stats
    return (
        f"no Xsens MVN sample on UDP port {receiver.port} within {timeout_s:g} s (heard "
        f"{stats.received} datagrams: {sum(stats.malformed.values())} malformed, "
        f"{sum(stats.rejected.values())} samples rejected; {stats.foreign} from other senders): "
        "start the MVN network streamer (position + quaternion, joint angles, centre of mass) "
        "to this computer, or check --xsens and drivers.xsens in the robot profile"
    )
