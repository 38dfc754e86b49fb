"""The loop's four roles for ``run`` (hardware) and ``run --dry-run`` (emulators), and the
start-up checks both go through before the F/T bias and the loop.

Hardware: the Xsens MVN receiver (first sender latched), the Net F/T client (its calibration
checked against the profile first) or the UR flange sensor (PolyScope 5.9+), the UR16e (its
watchdog armed) and the SUMMIT-XL base (its topics checked) behind :class:`KairosRobot`, paced
by the UR controller. Dry run: the Xsens and
Net F/T emulators on loopback free ports, streaming from background threads (the loop itself
stays single-threaded), a :class:`KinematicRobot` stand-in with the handle in front of the
synthetic person, paced by a :class:`RealTimeClock`. Frames as in docs/conventions.md#frames.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Iterator, Mapping
from contextlib import ExitStack, contextmanager
from dataclasses import fields, is_dataclass
from types import ModuleType
from typing import Any

import numpy as np

from balancebot.control.wrench import unloaded_reading_S
from balancebot.core.errors import DriverError
from balancebot.core.interfaces import WrenchSource
from balancebot.core.profiles import (
    RobotProfile,
    SubjectProfile,
    WrenchSection,
    XsensEndpoint,
)
from balancebot.drivers.base import SummitBase
from balancebot.drivers.emulators.netft import NetFTEmulator
from balancebot.drivers.emulators.synthetic_person import Motion, SyntheticPerson
from balancebot.drivers.emulators.xsens import XsensEmulator
from balancebot.drivers.kairos import KairosRobot
from balancebot.drivers.netft import NetFTClient, check_sensor_counts
from balancebot.drivers.ur import RtdeLibrary, URArm, URClock, URFlangeWrench
from balancebot.drivers.xsens import XsensReceiver
from balancebot.robot.model import (
    ARM,
    ARM_JOINTS,
    BASE,
    JOINT_NAMES,
    N_JOINTS,
    ROBOT_JOINTS,
    T_B_ft_sensor,
    T_B_handle,
    T_W_base,
    base_q_for_handle,
)
from balancebot.runtime.clock import RealTimeClock
from balancebot.runtime.kinematic_robot import KinematicRobot
from balancebot.runtime.realtime import die_with_parent
from balancebot.runtime.runner import Roles

LOOPBACK = "127.0.0.1"
Q_MIN, Q_MAX = ROBOT_JOINTS.q_min, ROBOT_JOINTS.q_max  # the joints' position limits
ARM_Q_TOLERANCE_RAD = 0.3  # largest start-up distance of an arm joint from ik.preferred_arm_q
STARTUP_TIMEOUT_S = 3.0  # for the first mocap sample and the first F/T reading
# Dry run: the handle at the synthetic person's right hand height, in front of them, in W [m]
# (the person's ankles are at x = 0, y = ±stance/2, the right hand near y = −0.18).
DRY_RUN_HANDLE_XY_W = (0.30, -0.18)
DRY_RUN_XSENS_RATE_HZ = 240.0  # MVN's usual network stream rate
DRY_RUN_NETFT_RATE_HZ = 500.0  # records per second, one per datagram (RDT real-time mode)
EMULATOR_START_S = 10.0  # s for the dry run's emulator process to bind and start


def handle_W(q: np.ndarray) -> np.ndarray:
    """Grip point (3,) of the handle in W [m] at joint state ``q`` (9)."""
    return (T_W_base(q[BASE]) @ T_B_handle(q[ARM]))[:3, 3]


def handle_weight_S(q: np.ndarray, wrench: WrenchSection) -> np.ndarray:
    """What an unloaded sensor reads at joint state ``q`` (9): the handle's weight in S,
    ``[f (N); τ (N·m)]`` with the moment about the sensor origin (mass and CoM from the profile).
    """
    return unloaded_reading_S((T_W_base(q[BASE]) @ T_B_ft_sensor(q[ARM]))[:3, :3], wrench)


#: White noise of the emulated sensor [N ×3, N·m ×3]: a live sensor's counts change every
#: sample, and the loop takes bit-identical repeats for a frozen sensor.
EMULATED_FT_NOISE = (0.05, 0.05, 0.05, 0.002, 0.002, 0.002)


class _HandleWeight:
    """The emulated sensor's wrench: :func:`handle_weight_S` at the stand-in's pose (recomputed
    only when the pose changed: the emulator asks faster than the loop moves) plus noise."""

    def __init__(self, q_of: Callable[[], np.ndarray], wrench: WrenchSection):
        self._q_of, self._wrench = q_of, wrench
        self._key = b""
        self._wrench_S = np.zeros(6)
        self._rng = np.random.default_rng(0)

    def __call__(self, _t: float) -> np.ndarray:
        q = self._q_of()
        if q.tobytes() != self._key:
            self._key, self._wrench_S = q.tobytes(), handle_weight_S(q, self._wrench)
        return self._wrench_S + self._rng.normal(0.0, EMULATED_FT_NOISE)


class _SharedStandIn(KinematicRobot):
    """The kinematic stand-in, its joint positions (9) also in shared memory for the
    emulators' process."""

    def __init__(self, shared_q: Any, *args: Any, **kwargs: Any):
        super().__init__(*args, **kwargs)
        self._shared_q = shared_q
        self._shared_q[:] = self.q.tolist()

    def command(self, qdot: np.ndarray) -> None:
        super().command(qdot)
        self._shared_q[:] = self.q.tolist()


def _emulate(
    shared_q: Any, stop: Any, ready: Any, robot: RobotProfile, stance_width_m: float,
    motion: Motion, T_M_O: np.ndarray, xsens_port: int,
) -> None:  # fmt: skip
    """The dry run's suit and F/T box in a process of their own, as on the robot they are other
    machines (in the loop's process their Python threads would hold the GIL the loop waits for
    at every numpy call): the person's hand on the stand-in's handle, in the MVN world."""
    die_with_parent()

    def q() -> np.ndarray:
        return np.array(shared_q[:])

    person = SyntheticPerson(
        motion,
        stance_width_m=stance_width_m,
        hand_W=lambda _t: T_M_O[:3, :3] @ handle_W(q()) + T_M_O[:3, 3],
    )
    netft = robot.drivers.netft
    with (
        XsensEmulator(person, LOOPBACK, xsens_port, DRY_RUN_XSENS_RATE_HZ) as xsens,
        NetFTEmulator(
            LOOPBACK, 0, rate_hz=DRY_RUN_NETFT_RATE_HZ,
            counts_per_force=netft.counts_per_force, counts_per_torque=netft.counts_per_torque,
            wrench=_HandleWeight(q, robot.wrench),
        ) as ft,
    ):  # fmt: skip
        xsens.start()
        ready.send(ft.address[1])
        stop.wait()


@contextmanager
def hardware_roles(
    robot: RobotProfile,
    *,
    rtde: RtdeLibrary | None = None,
    roslibpy: ModuleType | Any | None = None,
) -> Iterator[Roles]:
    """Connect to the arm, the base, the mocap and the F/T sensor named in the robot profile.

    The UR paces the loop (:class:`URClock`); ``drivers.wrench`` picks the Net F/T box or the
    UR flange sensor. ``rtde`` / ``roslibpy`` replace ur_rtde and roslibpy (emulators). A
    DriverError names what does not match the profile. Leaving the context stops the robot and
    closes every connection.
    """
    drivers = robot.drivers
    if drivers.wrench == "netft":
        check_sensor_counts(drivers.netft)
    with ExitStack() as stack:
        arm = stack.enter_context(URArm(drivers.ur, robot.limits, robot.control, rtde=rtde))
        clock = URClock(arm)
        mocap = stack.enter_context(XsensReceiver(drivers.xsens, clock.now, latch_sender=True))
        wrench_source: WrenchSource
        if drivers.wrench == "netft":
            wrench_source = stack.enter_context(NetFTClient(drivers.netft, clock))
        else:
            wrench_source = URFlangeWrench(arm, clock)
        base = stack.enter_context(SummitBase(drivers.base, roslibpy=roslibpy))
        kairos = stack.enter_context(KairosRobot(arm, base, clock))
        arm.arm_watchdog()  # last: the start-up checks command (and kick) from here on
        yield Roles(mocap=mocap, wrench_source=wrench_source, robot=kairos, clock=clock)


@contextmanager
def dry_run_roles(
    robot: RobotProfile, subject: SubjectProfile, motion: Motion = "lean-fwd"
) -> Iterator[Roles]:
    """Emulated streams on loopback and a kinematic stand-in: everything but the motors.

    A :class:`SyntheticPerson` doing ``motion`` with the subject's stance streams MVN datagrams
    in the MVN world (the person's: x the way they face); the stand-in reports its base in its
    odometry frame, its pose at the start, facing the person with the handle at
    :data:`DRY_RUN_HANDLE_XY_W` of the MVN world, so the two worlds differ by a turn of π and a
    shift, as on the robot, and the loop must register them. The person's right hand is
    streamed where the stand-in's handle is (they hold it); the Net F/T emulator reads the
    handle's weight at the stand-in's current pose (nobody loads the handle).
    """
    clock = RealTimeClock(robot.control.dt)
    arm_q = np.array(robot.ik.preferred_arm_q)
    T_M_O = T_W_base(base_q_for_handle(np.array(DRY_RUN_HANDLE_XY_W), arm_q))  # odometry in M
    context = multiprocessing.get_context("fork")
    shared_q = context.Array("d", N_JOINTS, lock=False)
    stand_in = _SharedStandIn(
        shared_q, np.r_[0.0, 0.0, 0.0, arm_q], robot.control.dt, Q_MIN, Q_MAX, now=clock.now
    )
    # port 0 (an ephemeral port) is below the profile's range, hence model_construct
    endpoint = XsensEndpoint.model_construct(host=LOOPBACK, port=0, sender=LOOPBACK)
    with ExitStack() as stack:
        mocap = stack.enter_context(XsensReceiver(endpoint, clock.now))
        stop, (ready_out, ready_in) = context.Event(), context.Pipe(duplex=False)
        emulators = context.Process(
            target=_emulate,
            args=(
                shared_q,
                stop,
                ready_in,
                robot,
                subject.stance_width,
                motion,
                T_M_O,
                mocap.port,
            ),  # fmt: skip
            daemon=True,
        )
        emulators.start()
        stack.callback(_end_process, emulators, stop)
        if not ready_out.poll(EMULATOR_START_S):
            raise DriverError(f"the dry run's emulators did not start within {EMULATOR_START_S} s")
        netft = robot.drivers.netft
        ft_endpoint = netft.model_copy(update={"host": LOOPBACK, "port": ready_out.recv()})
        wrench_source = stack.enter_context(NetFTClient(ft_endpoint, clock))
        yield Roles(mocap=mocap, wrench_source=wrench_source, robot=stand_in, clock=clock)


def _end_process(process: Any, stop: Any) -> None:
    stop.set()
    process.join(timeout=2.0)
    if process.is_alive():
        process.kill()
        process.join()


def startup_checks(roles: Roles, robot: RobotProfile, timeout_s: float = STARTUP_TIMEOUT_S) -> None:
    """Before the bias: the robot answers, the mocap and the F/T sensor stream, the joints are
    within their limits and the arm near ``ik.preferred_arm_q``.

    Zero velocities are commanded while waiting (the loop's ticks are the robot's heartbeat).
    Raises one :class:`DriverError` listing every failed check with what to do about it.
    """
    try:
        state = roles.robot.read()
    except DriverError as err:
        raise DriverError(f"start-up check failed: the robot does not answer: {err}") from None
    sample_seen = reading_seen = False
    t0 = roles.clock.now()
    while not (sample_seen and reading_seen) and roles.clock.now() - t0 < timeout_s:
        roles.robot.command(np.zeros(N_JOINTS))
        sample_seen = roles.mocap.latest() is not None or sample_seen
        reading_seen = roles.wrench_source.latest() is not None or reading_seen
        roles.clock.wait()
    failures = []
    if not sample_seen:
        failures.append(_no_mocap(roles, robot, timeout_s))
    if not reading_seen:
        failures.append(_no_wrench(roles, robot, timeout_s))
    failures += _joint_problems(state.q, robot)
    if failures:
        raise DriverError("start-up checks failed:\n  - " + "\n  - ".join(failures))


def stream_counts(roles: Roles) -> dict[str, dict[str, object]]:
    """Health counters of the mocap and F/T streams (malformed, lost, …), where they keep them."""
    counts = {}
    for name, source in (("mocap", roles.mocap), ("wrench", roles.wrench_source)):
        stats = getattr(source, "stats", None)
        if is_dataclass(stats):
            counts[name] = {f.name: _plain(getattr(stats, f.name)) for f in fields(stats)}
    return counts


def _plain(value: object) -> object:
    """A counter value as JSON-ready data (read-only mappings and tuples copied)."""
    if isinstance(value, Mapping):
        return dict(value)
    return list(value) if isinstance(value, tuple) else value


def _no_mocap(roles: Roles, robot: RobotProfile, timeout_s: float) -> str:
    xsens = robot.drivers.xsens
    where = f"UDP {xsens.host}:{getattr(roles.mocap, 'port', xsens.port)}"
    stats = getattr(roles.mocap, "stats", None)
    seen = (
        f" ({stats.received} datagrams accepted, {sum(stats.malformed.values())} malformed, "
        f"{stats.foreign} from other senders)"
        if stats is not None
        else ""
    )
    sender = f" from {xsens.sender}" if xsens.sender else ""
    return (
        f"no Xsens MVN sample on {where}{sender} within {timeout_s:g} s{seen}: start the MVN "
        "network streamer (UDP, position + quaternion, joint angles, centre of mass) to this "
        "address, and check drivers.xsens in the robot profile"
    )


def _no_wrench(roles: Roles, robot: RobotProfile, timeout_s: float) -> str:
    if robot.drivers.wrench == "ur":
        return (
            f"no reading from the UR flange F/T sensor at {robot.drivers.ur.host} within "
            f"{timeout_s:g} s: check the RTDE connection and that the robot is not in "
            "protective stop"
        )
    address = getattr(roles.wrench_source, "address", robot.drivers.netft.host)
    return (
        f"no reading from the Net F/T at {address} within {timeout_s:g} s: check its power, "
        "cable and IP address (drivers.netft) and that RDT output is enabled in its web page"
    )


def _joint_problems(q: np.ndarray, robot: RobotProfile) -> list[str]:
    problems = []
    for name, value, low, high in zip(JOINT_NAMES, q, Q_MIN, Q_MAX, strict=True):
        if not low <= value <= high:
            problems.append(
                f"joint {name} at {value:.3f} is outside its limits [{low:.3f}, {high:.3f}]: "
                "bring it back inside before running"
            )
    preferred = np.array(robot.ik.preferred_arm_q)
    far = np.abs(q[ARM] - preferred) > ARM_Q_TOLERANCE_RAD
    if far.any():
        names = ", ".join(
            f"{name} {value:.2f} rad (preferred {want:.2f})"
            for name, value, want, is_far in zip(ARM_JOINTS, q[ARM], preferred, far, strict=True)
            if is_far
        )
        problems.append(
            f"the arm is more than {ARM_Q_TOLERANCE_RAD:g} rad from ik.preferred_arm_q: {names}; "
            "move it to the preferred configuration with the pendant before running"
        )
    return problems
