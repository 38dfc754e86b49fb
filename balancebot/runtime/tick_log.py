"""The run log's row of one control tick (its columns: ``recording.LOG_COLUMNS``)."""

from __future__ import annotations

import math

import numpy as np

from balancebot.core.interfaces import RobotState
from balancebot.runtime.loop import TickResult


def log_row(
    t: float,
    tick: TickResult,
    state: RobotState,
    elbow_rad: float | None,
    tick_us: float,
    events: str = "",
) -> list[object]:
    """The run-log row of one tick: values in the order of recording.LOG_COLUMNS.

    The ``fault`` cell holds the tick's note and ``events`` (of the plant or a driver), joined
    by ``;``.

    The person's side (CoP, human wrench, handle, reference, x_d) is written in the feet frame F
    (x the way the person faces, from the mocap), the robot's joints as measured (odometry for
    the base), the registration as ``T_W_M`` (x, y, yaw) and its residual, and the feet frame
    as ``T_W_F`` (x, y, yaw), which places the person's side in W.
    """
    b = tick.balance
    note = "" if tick.note is None else str(tick.note)
    fx, fy, c, s = b.T_W_F

    def in_F(p: np.ndarray) -> tuple[float, float, float]:
        x, y, z = p.tolist()
        return c * (x - fx) + s * (y - fy), -s * (x - fx) + c * (y - fy), z

    def rotated(v: np.ndarray) -> tuple[float, float, float]:
        x, y, z = v.tolist()
        return c * x + s * y, -s * x + c * y, z

    cop_x, cop_y, _ = in_F(np.array((*b.cop_W.tolist(), 0.0)))
    fit = tick.registration
    registration = (
        (fit.T_W_M[0], fit.T_W_M[1], fit.yaw_rad, fit.residual_m)
        if fit is not None
        else (None,) * 4
    )
    return [
        t, cop_x, cop_y, int(b.state), b.distance_out_m, b.fresh,
        *rotated(tick.wrench_W[:3]), *rotated(tick.wrench_W[3:]),
        *in_F(tick.T_W_handle[:3, 3]),
        *in_F(tick.setpoint.T_W_ref[:3, 3]),
        *in_F(tick.target.T_W_d[:3, 3]),
        tick.setpoint.k_p.item(0), tick.assist_N,
        *state.q.tolist(),
        *registration, fx, fy, math.atan2(s, c),
        elbow_rad, tick.mode, ";".join(filter(None, (note, events))), tick_us,
    ]  # fmt: skip
