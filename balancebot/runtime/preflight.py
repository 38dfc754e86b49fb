"""``balancebot check``: every device of the robot profile, reached without moving anything.

Each check is a small function of a :class:`Rig` returning one :class:`CheckRow`; the table is
the list :data:`CHECKS` run in order (add a function to add a row). A check measures for
``listen_s`` seconds: the stream rate against the profile's, and the frame and units the device
reports. ``run`` on the robot runs the same checks first and refuses to start unless all pass.
``check --dry-run`` runs them against the emulators (:func:`dry_run_rig`).
"""

from __future__ import annotations

import ipaddress
import time
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np

from balancebot.core.errors import BalancebotError, DriverError
from balancebot.core.profiles import RobotProfile
from balancebot.drivers.base import SummitBase
from balancebot.drivers.netft import NetFTClient, counts_mismatch, fetch_counts_per_unit
from balancebot.drivers.ur import RtdeLibrary, URArm, URFlangeWrench
from balancebot.drivers.xsens import XsensReceiver
from balancebot.robot.model import T_B_handle
from balancebot.runtime.clock import RealTimeClock
from balancebot.runtime.realtime import Realtime

LISTEN_S = 1.0  # s each stream is measured for
HAND_HEIGHT_TOLERANCE_M = 0.15  # m, the hand segment's origin (wrist) to the grip, and more
RATE_TOLERANCE = 0.8  # a stream passes at this fraction of its expected rate or more
LOOPBACK = "127.0.0.1"
RTDE_RATE_FIX = "an e-Series controller publishes RTDE at 500 Hz: set control.rate_hz to it"


@dataclass(frozen=True)
class CheckRow:
    """One device's result. Rates in Hz (None: not measured); ``fix`` says what to change."""

    device: str
    passed: bool
    version: str = "—"  # firmware / controller / protocol version the device reports
    measured_hz: float | None = None
    expected_hz: float | None = None
    found: str = ""  # frame, units, topics, watchdog: what was detected
    detail: str = ""
    fix: str = ""


@dataclass(frozen=True)
class Rig:
    """How to reach the devices: the profile, and stand-ins for ur_rtde / roslibpy (None: the
    real libraries)."""

    robot: RobotProfile
    rtde: RtdeLibrary | None = None
    roslibpy: ModuleType | Any | None = None
    listen_s: float = LISTEN_S


Check = Callable[[Rig], CheckRow]


def _rate_ok(measured_hz: float, expected_hz: float) -> bool:
    return measured_hz >= RATE_TOLERANCE * expected_hz


def _rate_row(device: str, row: dict[str, Any], stream: str, fix: str, counted: str) -> CheckRow:
    """The row of a reachable device: passed when ``row``'s measured rate is at least
    RATE_TOLERANCE × the expected one, else failed naming the slow ``stream`` and the fix."""
    if _rate_ok(row["measured_hz"], row["expected_hz"]):
        return CheckRow(device, True, **row, detail=counted)
    return CheckRow(device, False, **row, detail=f"{stream} slower than expected", fix=fix)


def _listen(seconds: float, poll: Callable[[], object]) -> None:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        poll()
        time.sleep(0.0005)


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


def check_mocap(rig: Rig) -> CheckRow:
    """Xsens MVN: bind, latch the sender, measure the sample rate, the up axis and the units."""
    xsens = rig.robot.drivers.xsens
    device = f"mocap (Xsens MVN, UDP {xsens.host}:{xsens.port})"
    if _is_loopback(xsens.host) and not (xsens.sender and _is_loopback(xsens.sender)):
        return CheckRow(
            device,
            False,
            detail="bound to a loopback address: a separate MVN PC's datagrams never arrive",
            fix="set drivers.xsens.host to the interface facing the MVN PC (and sender to its "
            "address), or sender to 127.0.0.1 when MVN runs on this PC",
        )
    counters: list[tuple[float, int]] = []
    with XsensReceiver(xsens, time.monotonic, latch_sender=True) as receiver:

        def poll() -> None:
            sample = receiver.latest()
            if sample is not None:
                counters.append((sample.t, sample.counter))

        _listen(rig.listen_s, poll)
        stats = receiver.stats
    measured = _counter_rate(counters)
    units = {None: "units undecided", 1.0: "positions in m", 0.01: "positions in cm (scaled)"}
    found = f"up {stats.up_axis or '?'}, {units.get(stats.pose_scale, 'units ?')}"
    if stats.sender:
        found += f", sender {stats.sender}"
    version = "pre-2018 header" if stats.legacy_headers else "2018+ header"
    row: dict[str, Any] = {"version": version if stats.received else "—", "measured_hz": measured}
    row |= {"expected_hz": xsens.rate_hz, "found": found}
    if stats.up_axis not in (None, "+z"):
        return CheckRow(
            device,
            False,
            **row,
            detail=f"the pelvis is above the feet along MVN's {stats.up_axis} axis",
            fix="stream Z-up (the default of Position + Quaternion) from MVN's network streamer",
        )
    if not counters:
        rejected = ", ".join(f"{n}× {reason}" for reason, n in stats.rejected.items())
        return CheckRow(
            device,
            False,
            **row,
            detail=f"no sample in {rig.listen_s:g} s ({stats.received} datagrams, "
            f"{stats.foreign} foreign{', rejected: ' + rejected if rejected else ''})",
            fix="start MVN's network streamer to this address (UDP; Position + Quaternion, "
            "Joint angles, Center of Mass) and check drivers.xsens",
        )
    return _rate_row(
        device,
        row,
        "stream",
        f"set the stream rate in MVN's network streamer to {xsens.rate_hz:g} Hz, or "
        "drivers.xsens.rate_hz to what it streams",
        f"{stats.delivered} samples",
    )


def _counter_rate(counters: list[tuple[float, int]]) -> float:
    """Sender samples per second: counter span over arrival-time span (0 with < 2 samples)."""
    if len(counters) < 2 or counters[-1][0] <= counters[0][0]:
        return 0.0
    return (counters[-1][1] - counters[0][1]) / (counters[-1][0] - counters[0][0])


def check_wrench(rig: Rig) -> CheckRow:
    """The F/T source of ``drivers.wrench``: the Net F/T's calibration and RDT rate, or the UR
    flange sensor's availability and rate."""
    if rig.robot.drivers.wrench == "ur":
        return _check_flange_wrench(rig)
    netft = rig.robot.drivers.netft
    device = f"F/T (Net F/T, {netft.host}:{netft.port})"
    counts = fetch_counts_per_unit(netft.host, http_port=netft.http_port)
    found = (
        f"{counts.counts_per_force:g} counts/N, {counts.counts_per_torque:g} counts/N·m "
        f"(box units {counts.force_unit}, {counts.torque_unit})"
    )
    row: dict[str, Any] = {"version": counts.product or "not in netftapi2.xml", "found": found}
    mismatch = counts_mismatch(netft, counts)
    if mismatch:
        return CheckRow(
            device, False, **row, detail="counts per unit differ from the profile", fix=mismatch
        )
    with NetFTClient(netft, RealTimeClock(rig.robot.control.dt)) as client:
        _listen(rig.listen_s, lambda: client.latest())
        stats = client.stats
    measured = stats.received / rig.listen_s
    row |= {"measured_hz": measured, "expected_hz": netft.rate_hz}
    if stats.faults:
        return CheckRow(
            device,
            False,
            **row,
            detail=f"{stats.faults} records with a fault status: {stats.last_fault}",
            fix="see the sensor's web page (status) and ATI's manual for the status bits",
        )
    return _rate_row(
        device,
        row,
        "RDT stream",
        f"set the RDT output rate in the sensor's web page to {netft.rate_hz:g} Hz, or "
        "drivers.netft.rate_hz to it",
        f"{stats.received} records, {stats.lost} lost",
    )


def _check_flange_wrench(rig: Rig) -> CheckRow:
    ur = rig.robot.drivers.ur
    device = f"F/T (UR flange sensor, {ur.host})"
    with URArm(ur, rig.robot.limits, rig.robot.control, rtde=rig.rtde) as arm:
        # DriverError before PolyScope 5.9
        source = URFlangeWrench(arm, RealTimeClock(rig.robot.control.dt))
        measured, polls = _rtde_rate(arm, rig.listen_s, source.latest)
    row: dict[str, Any] = {"version": arm.polyscope_version, "measured_hz": measured}
    row |= {"expected_hz": rig.robot.control.rate_hz}
    row |= {"found": "raw wrench in the flange frame [N, N·m]"}
    return _rate_row(device, row, "flange wrench", RTDE_RATE_FIX, f"{polls} readings")


def _rtde_rate(arm: URArm, listen_s: float, read: Callable[[], object]) -> tuple[float, int]:
    """Arm the watchdog, then kick it and ``read()`` for ``listen_s``; the controller's rate
    [Hz] is one over the smallest step between the distinct timestamps seen (a slow poll skips
    steps, never shortens one), with the number of polls."""
    arm.arm_watchdog()
    timestamps: list[float] = []

    def poll() -> None:
        arm.kick_watchdog()
        read()
        timestamps.append(float(arm.receive_interface.getTimestamp()))

    _listen(listen_s, poll)
    steps = np.diff(sorted(set(timestamps)))
    return (1.0 / float(steps.min()) if len(steps) else 0.0), len(timestamps)


def check_arm(rig: Rig) -> CheckRow:
    """UR16e over RTDE: controller version, watchdog armed, receive rate; nothing moves."""
    ur = rig.robot.drivers.ur
    device = f"arm (UR, RTDE {ur.host})"
    with URArm(ur, rig.robot.limits, rig.robot.control, rtde=rig.rtde) as arm:
        measured, polls = _rtde_rate(arm, rig.listen_s, arm.read)
    row: dict[str, Any] = {"version": arm.polyscope_version, "measured_hz": measured}
    row |= {"expected_hz": rig.robot.control.rate_hz}
    row |= {"found": f"watchdog armed at {ur.watchdog_hz:g} Hz"}
    return _rate_row(
        device,
        row,
        "controller state",
        RTDE_RATE_FIX,
        f"{polls} states read",
    )


def check_base(rig: Rig) -> CheckRow:
    """SUMMIT-XL base over rosbridge: the topics exist, the odometry rate; a zero twist only."""
    base = rig.robot.drivers.base
    device = f"base (rosbridge ws://{base.host}:{base.port})"
    with SummitBase(base, roslibpy=rig.roslibpy) as summit:
        first = summit.odometry_received
        _listen(rig.listen_s, lambda: None)
        received = summit.odometry_received - first
    measured = received / rig.listen_s
    row: dict[str, Any] = {"measured_hz": measured, "expected_hz": base.odom_rate_hz}
    row |= {"found": f"{base.odom_topic} published, {base.cmd_topic} subscribed"}
    return _rate_row(
        device,
        row,
        "odometry",
        "check the base controller (robotnik_base_control) is running, or set "
        "drivers.base.odom_rate_hz to its odometry rate",
        f"{received} odometry messages",
    )


def check_hand_on_handle(rig: Rig) -> CheckRow:
    """What the registration of the mocap world to the robot's needs, without moving: the suit
    streams the hand segment, and it is at the handle's height (heights need no registration:
    both worlds are z-up on the floor). The planar fit itself needs the start-up motion of
    ``run`` (registration.duration_s of fore-aft handle motion)."""
    reg = rig.robot.registration
    device = "registration (MVN hand ↔ handle)"
    with ExitStack() as stack:
        receiver = stack.enter_context(
            XsensReceiver(rig.robot.drivers.xsens, time.monotonic, latch_sender=True)
        )
        arm = stack.enter_context(
            URArm(rig.robot.drivers.ur, rig.robot.limits, rig.robot.control, rtde=rig.rtde)
        )
        hands: list[float] = []

        def poll() -> None:
            sample = receiver.latest()
            if sample is not None and sample.hand_W is not None:
                hands.append(float(sample.hand_W[2]))

        _listen(rig.listen_s, poll)
        arm_q, _ = arm.read()
        handle_z = float(T_B_handle(arm_q)[2, 3])
    found = f"start-up motion {100 * reg.amplitude_m:g} cm × {reg.duration_s:g} s, "
    found += f"residual ≤ {100 * reg.residual_max_m:g} cm"
    if not hands:
        return CheckRow(
            device, False, found=found, detail="no hand segment in the pose datagrams",
            fix="stream Position + Quaternion (type 02) with all segments from MVN",
        )  # fmt: skip
    gap = float(np.median(hands)) - handle_z
    detail = f"hand {100 * gap:+.1f} cm from the handle's height"
    if abs(gap) > HAND_HEIGHT_TOLERANCE_M:
        return CheckRow(
            device, False, found=found, detail=detail,
            fix="the person holds the handle with the hand of drivers.xsens.hand; "
            "check MVN's floor level (the suit's z = 0 on the floor)",
        )  # fmt: skip
    return CheckRow(device, True, found=found, detail=detail)


def check_realtime(rig: Rig) -> CheckRow:
    """This PC's scheduling for the loop: SCHED_FIFO where the process may (a row that passes
    either way, saying what ``run`` will get)."""
    with Realtime(rig.robot.realtime) as realtime:
        report = realtime.report
    found = f"{report.scheduler}; memory {report.memory_locked}"
    if report.realtime:
        return CheckRow("real time (this PC)", True, found=found)
    return CheckRow(
        "real time (this PC)", True, found=found,
        detail="not real-time: under load ticks may overrun (counted in the run log)",
        fix="run as root, or grant rtprio and memlock in /etc/security/limits.conf",
    )  # fmt: skip


CHECKS: tuple[tuple[str, Check], ...] = (
    ("mocap", check_mocap),
    ("F/T", check_wrench),
    ("arm", check_arm),
    ("base", check_base),
    ("registration", check_hand_on_handle),
    ("real time", check_realtime),
)


def run_checks(rig: Rig, checks: tuple[tuple[str, Check], ...] = CHECKS) -> list[CheckRow]:
    """Every check in order; a device that cannot be reached is a failed row, never a raise."""
    rows = []
    for device, check in checks:
        try:
            rows.append(check(rig))
        except BalancebotError as err:
            rows.append(CheckRow(device, False, detail="refused at connection", fix=str(err)))
    return rows


def require_all_passed(rows: list[CheckRow]) -> None:
    """DriverError with the table unless every row passed."""
    failed = [row.device for row in rows if not row.passed]
    if failed:
        raise DriverError(
            f"preflight: {len(failed)} of {len(rows)} devices failed the checks:\n"
            + format_table(rows)
        )


def _hz(row: CheckRow) -> str:
    if row.expected_hz is None:
        return "—"
    measured = "—" if row.measured_hz is None else f"{row.measured_hz:.0f}"
    return f"{measured} / {row.expected_hz:.0f}"


def format_table(rows: list[CheckRow]) -> str:
    """A plain-text table, one line per device, then what to change for every failed row."""
    header = ("device", "ok", "version", "Hz (measured / expected)", "found", "detail")
    lines = [
        (r.device, "ok" if r.passed else "FAIL", r.version, _hz(r), r.found, r.detail) for r in rows
    ]
    widths = [max(len(str(line[i])) for line in (header, *lines)) for i in range(len(header))]
    text = [
        " | ".join(str(cell).ljust(w) for cell, w in zip(line, widths, strict=True)).rstrip()
        for line in (header, *lines)
    ]
    text.insert(1, "-+-".join("-" * w for w in widths))
    fixes = [f"- {r.device}: {r.fix}" for r in rows if not r.passed and r.fix]
    return "\n".join(text + (["", "to change:", *fixes] if fixes else []))
