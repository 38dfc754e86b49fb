"""The rig of ``balancebot check --dry-run``: the profile's devices replaced by their loopback
emulators (suit, F/T sensor, RTDE controller, rosbridge base), each fault variant on demand."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from typing import Any

import numpy as np

from balancebot.core.profiles import RobotProfile
from balancebot.drivers.emulators.netft import NetFTEmulator
from balancebot.drivers.emulators.rosbridge import RosbridgeEmulator
from balancebot.drivers.emulators.synthetic_person import SyntheticPerson
from balancebot.drivers.emulators.ur import RtdeEmulator
from balancebot.drivers.emulators.xsens import XsensEmulator
from balancebot.robot.model import T_B_handle
from balancebot.runtime.preflight import LISTEN_S, LOOPBACK, Rig

#: In a dry run the emulators are threads of this process, and a busy machine stalls a Python
#: loop for 100 ms and more: the emulated controller's watchdog is at most this rate [Hz] there.
#: On the robot the profile's drivers.ur.watchdog_hz applies.
DRY_RUN_WATCHDOG_HZ = 5.0


@contextmanager
def dry_run_rig(
    robot: RobotProfile,
    *,
    xsens: dict[str, Any] | None = None,
    netft: dict[str, Any] | None = None,
    rtde: dict[str, Any] | None = None,
    rosbridge: dict[str, Any] | None = None,
    silent: frozenset[str] = frozenset(),
    listen_s: float = LISTEN_S,
    hand_drop_m: float = 0.0,
) -> Iterator[Rig]:
    """The profile pointed at emulators on loopback, each at the profile's expected rate.

    ``xsens`` / ``netft`` / ``rtde`` / ``rosbridge`` are keyword arguments of the emulators
    (faults: ``{"up": "y"}``, ``{"counts_per_torque": 1e9}``, ``{"polyscope": "5.8.0"}``,
    ``{"topics": (...)}``); ``silent`` names devices that do not answer ("mocap", "F/T",
    "arm", "base"); the person's hand is streamed on the handle, or ``hand_drop_m`` below it
    (nobody holds the handle).
    """
    drivers = robot.drivers
    arm_q = np.array(robot.ik.preferred_arm_q)
    hand_W = np.array((0.3, -0.18, T_B_handle(arm_q)[2, 3] - hand_drop_m))
    with ExitStack() as stack:
        receiver_port = _free_udp_port()
        if "mocap" not in silent:
            emulator = stack.enter_context(
                XsensEmulator(
                    SyntheticPerson("quiet", hand_W=lambda _t: hand_W),  # on the handle
                    LOOPBACK,
                    receiver_port,
                    drivers.xsens.rate_hz,
                    **(xsens or {}),
                )
            )
            emulator.start()
        ft_options = {"counts_per_force": drivers.netft.counts_per_force} | (netft or {})
        ft_options.setdefault("counts_per_torque", drivers.netft.counts_per_torque)
        ft = stack.enter_context(
            NetFTEmulator(
                LOOPBACK, 0, rate_hz=drivers.netft.rate_hz, serve_calibration=True, **ft_options
            )
        )
        if "F/T" in silent:
            ft.ignore_starts(1_000_000)
        rtde_emulator = RtdeEmulator(arm_q, reachable="arm" not in silent, **(rtde or {}))
        ros = RosbridgeEmulator(odometry="base" not in silent, **(rosbridge or {}))
        ros.stream_odometry(drivers.base.odom_rate_hz)
        stack.callback(ros.stop_streaming)
        emulated = drivers.model_copy(
            update={
                "xsens": drivers.xsens.model_copy(
                    update={"host": LOOPBACK, "port": receiver_port, "sender": LOOPBACK}
                ),
                "netft": drivers.netft.model_copy(
                    update={"host": LOOPBACK, "port": ft.address[1], "http_port": ft.http_port}
                ),
                "ur": drivers.ur.model_copy(
                    update={
                        "host": LOOPBACK,
                        "watchdog_hz": min(drivers.ur.watchdog_hz, DRY_RUN_WATCHDOG_HZ),
                    }
                ),
                "base": drivers.base.model_copy(update={"host": LOOPBACK}),
            }
        )
        yield Rig(
            robot.model_copy(update={"drivers": emulated}),
            rtde=rtde_emulator.library(),
            roslibpy=ros,
            listen_s=listen_s,
        )


def _free_udp_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind((LOOPBACK, 0))
        return int(sock.getsockname()[1])
