"""Robot and subject profiles: TOML files validated into frozen models.

Every loading failure raises :class:`ProfileError` naming the file and the field, so the CLI can
print one line and exit non-zero. Units are SI unless the field name says otherwise.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import tomli_w
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from balancebot.core.errors import ProfileError
from balancebot.core.feet import nominal_support_F
from balancebot.core.geometry import is_convex_ccw, signed_distance

PROFILES_DIR = Path(__file__).resolve().parents[2] / "profiles"
DEFAULT_ROBOT = PROFILES_DIR / "robots" / "kairos.toml"
DEFAULT_SUBJECT = PROFILES_DIR / "subjects" / "demo.toml"

Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]
Vec6Pos = Annotated[tuple[Positive, Positive, Positive, Positive, Positive, Positive], Field()]
Vec3 = tuple[float, float, float]


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class ControlSection(_Section):
    rate_hz: Annotated[float, Field(gt=0, le=2000)] = 500.0

    @property
    def dt(self) -> float:
        return 1.0 / self.rate_hz


class AdmittanceSection(_Section):
    """Stable-state (transparent) admittance, equal in all directions: M ẍ + D ẋ = λ_h."""

    mass: Vec6Pos = (10.0, 10.0, 10.0, 1.0, 1.0, 1.0)  # kg ×3, kg·m² ×3
    damping: Vec6Pos = (120.0, 120.0, 120.0, 10.0, 10.0, 10.0)  # N·s/m ×3, N·m·s/rad ×3


class HwaSection(_Section):
    """Horizontal Wall Assistance (our parameters, not from Xing et al.)."""

    threshold_drop: Annotated[float, Field(ge=0, le=0.5)] = 0.03  # m below the start height
    wall_stiffness: Positive = 20000.0  # N/m
    wall_damping: NonNegative = 400.0  # N·s/m


class StrategySection(_Section):
    k_p1: Positive = 1500.0  # N/m, FSA and MBA spring along p1
    stiffness_ramp_s: Annotated[float, Field(gt=0, le=5)] = 0.5  # s, ramp of K in and out
    hwa: HwaSection = HwaSection()


class BalanceSection(_Section):
    use_xcom: bool = False  # extrapolated CoM (Hof 2005) instead of the CoM projection
    border_tolerance: NonNegative = 0.0  # m, hysteresis on the DZ border


class WrenchSection(_Section):
    """Handle wrench processing: bias, gravity compensation, low-pass, deadband."""

    handle_mass: NonNegative = 0.6  # kg beyond the sensor
    handle_com_S: Vec3 = (0.0, 0.0, 0.06)  # m, handle CoM in the sensor frame
    filter_cutoff_hz: Positive = 15.0
    deadband_force: NonNegative = 1.0  # N
    deadband_torque: NonNegative = 0.1  # N·m
    bias_samples: Annotated[int, Field(ge=1)] = 200
    force_range: Positive = 1000.0  # N; beyond it the reading is a fault
    torque_range: Positive = 100.0  # N·m


class LimitsSection(_Section):
    base_speed: Positive = 1.0  # m/s (controller allows 1.5)
    base_yaw_rate: Positive = 1.0  # rad/s
    hand_speed: Positive = 1.0  # m/s
    hand_acceleration: Positive = 2.0  # m/s², x_d and the IK feedback stay within it
    hand_angular_acceleration: Positive = 4.0  # rad/s²
    joint_speed_scale: Annotated[float, Field(gt=0, le=1)] = 1.0  # × the URDF joint speed limits
    arm_acceleration: Positive = 4.0  # rad/s², speedJ acceleration and stop ramps
    base_acceleration: Positive = 2.0  # m/s²
    base_yaw_acceleration: Positive = 3.0  # rad/s² (base controller limit)


class IkSection(_Section):
    ee_position_weight: Positive = 1.0e4
    ee_orientation_weight: Positive = 1.0e4
    posture_weight: Positive = 1.0
    regularization: NonNegative = 1.0e-6
    clik_gain: Annotated[float, Field(gt=0, le=1000)] = 50.0  # 1/s, pose error feedback
    posture_gain: Annotated[float, Field(gt=0, le=100)] = 2.0  # 1/s, arm drift to preferred_arm_q
    posture_load_N: NonNegative = 2.0  # N: below it (nobody loads the handle) the arm holds still
    base_odometry_tau_s: Positive = 0.5  # s, the base pose follows odometry this slowly
    preferred_arm_q: tuple[float, float, float, float, float, float] = (
        -0.50,
        -1.65,
        1.53,
        0.12,
        1.07,
        -1.57,
    )


class SafetySection(_Section):
    mocap_stale_s: Positive = 0.1
    ft_stale_s: Positive = 0.02
    ft_stuck_s: Positive = 0.25  # s of bit-identical F/T readings = a frozen sensor
    force_cap_body_weight: Annotated[float, Field(gt=0, le=2)] = 0.5  # × m g of the subject
    stop_time_s: Positive = 0.3  # s, shortest controlled deceleration (longer if limits need it)
    hold_stiffness: Positive = 2000.0  # N/m, isotropic spring that holds the handle (mocap stale)
    tracking_bound_m: Positive = 0.05  # largest ‖x_d − handle‖: the admittance never winds up
    tracking_bound_rad: Positive = 0.3  # largest rotation between x_d and the handle
    tracking_hold_s: Positive = 0.5  # s of x_d held at a bound that bring a hold
    handle_drop_max: Positive = 0.35  # m, lowest handle below its height at the start
    handle_rise_max: Positive = 0.10  # m, highest above it (the arm's reach: ~0.15 m, ours)
    handle_z_min: Positive = 0.5  # m above the floor, lowest handle whatever the start
    handle_z_max: Positive = 1.3  # m above the floor, highest handle whatever the start
    reach_max: Positive = 0.95  # m, horizontal distance arm base → handle (UR16e reach 0.9 m)
    rest_speed: Positive = 0.01  # m/s (base, hand) and rad/s (joints) below which the robot rests
    # A strategy's force field (MBA's push) of at least grip_field_min_N while the measured hand
    # force stays below grip_min_force_N for grip_lost_s = nobody holds the handle → hold
    grip_min_force_N: Positive = 2.0
    grip_field_min_N: Positive = 5.0
    grip_lost_s: Positive = 0.05

    @model_validator(mode="after")
    def _height_range(self) -> SafetySection:
        if self.handle_z_min >= self.handle_z_max:
            raise ValueError("handle_z_min must be below handle_z_max")
        return self


class RegistrationSection(_Section):
    """Mocap world → robot world registration (see balance/registration.py)."""

    duration_s: Annotated[float, Field(gt=0, le=10)] = 1.2  # s of the start-up motion
    amplitude_m: Annotated[float, Field(gt=0, le=0.1)] = 0.02  # m, fore-aft handle motion
    residual_max_m: Positive = 0.02  # m RMS: refuse to start above, hold during the run above
    min_spread_m: Positive = 0.005  # m RMS along the motion: below, the heading is not refitted
    window_s: Positive = 2.0  # s of hand/handle pairs kept during the run
    refit_period_s: Positive = 0.25  # s between refits during the run


class RealtimeSection(_Section):
    """Real-time hygiene of the robot's loop process (Linux)."""

    priority: Annotated[int, Field(ge=0, le=99)] = 80  # SCHED_FIFO priority; 0 = don't ask
    gc_every_ticks: Annotated[int, Field(ge=1)] = 50  # young-generation collection between ticks


class Endpoint(_Section):
    host: str
    port: Annotated[int, Field(ge=1, le=65535)]


class XsensEndpoint(Endpoint):
    host: str = "127.0.0.1"  # interface to bind; on the robot not a loopback address
    port: Annotated[int, Field(ge=1, le=65535)] = 9763
    # Accept only this source address; "" = any in simulation and dry runs, and on the robot
    # the first sender is latched and every other one rejected (and counted).
    sender: str = ""
    hand: Literal["right", "left"] = "right"  # the hand on the handle (HumanSample.hand_W)
    rate_hz: Positive = 240.0  # the stream rate set in MVN's network streamer (checked)


class NetftEndpoint(Endpoint):
    host: str = "192.168.1.1"
    port: Annotated[int, Field(ge=1, le=65535)] = 49152
    counts_per_force: Positive = 1.0e6  # per N; must match the sensor's netftapi2.xml
    counts_per_torque: Positive = 1.0e6  # per N·m; idem
    http_port: Annotated[int, Field(ge=1, le=65535)] = 80  # the sensor's web server
    rate_hz: Positive = 500.0  # RDT output rate set in the sensor's web page (checked)


class UrEndpoint(_Section):
    host: str = "192.168.1.102"
    # The controller stops the arm when not kicked at this rate (ur_rtde setWatchdog); the
    # loop kicks it every tick, so 50 Hz trips after 20 ms, ten 500 Hz periods.
    watchdog_hz: Annotated[float, Field(ge=1, le=500)] = 50.0
    state_stale_s: Positive = 0.02  # s without a new controller timestamp = stale arm state


def _absolute_topic(name: str) -> str:
    if not name.startswith("/"):
        raise ValueError(
            f"{name!r} is relative: rosbridge resolves it in its own namespace; give the "
            "absolute name, e.g. /robot/robotnik_base_control/cmd_vel"
        )
    return name


class BaseEndpoint(Endpoint):
    host: str = "192.168.0.200"
    port: Annotated[int, Field(ge=1, le=65535)] = 9090
    # Robotnik's controller runs in the robot namespace (id_robot, "robot" by default).
    cmd_topic: str = "/robot/robotnik_base_control/cmd_vel"
    odom_topic: str = "/robot/robotnik_base_control/odom"
    odom_stale_s: Positive = 0.1  # s without new odometry = stale base state
    odom_rate_hz: Positive = 100.0  # Robotnik's controller configuration publishes 100 Hz

    _topics_absolute = field_validator("cmd_topic", "odom_topic")(_absolute_topic)


class DriversSection(_Section):
    wrench: Literal["netft", "ur"] = "netft"
    xsens: XsensEndpoint = XsensEndpoint()
    netft: NetftEndpoint = NetftEndpoint()
    ur: UrEndpoint = UrEndpoint()
    base: BaseEndpoint = BaseEndpoint()


class RobotProfile(_Section):
    name: str = "kairos"
    control: ControlSection = ControlSection()
    admittance: AdmittanceSection = AdmittanceSection()
    strategy: StrategySection = StrategySection()
    balance: BalanceSection = BalanceSection()
    wrench: WrenchSection = WrenchSection()
    limits: LimitsSection = LimitsSection()
    ik: IkSection = IkSection()
    safety: SafetySection = SafetySection()
    registration: RegistrationSection = RegistrationSection()
    realtime: RealtimeSection = RealtimeSection()
    drivers: DriversSection = DriversSection()

    @model_validator(mode="after")
    def _posture_step(self) -> RobotProfile:
        """The IK's posture drift per tick, λ = ik.posture_gain × control.dt, in (0, 1]."""
        step = self.ik.posture_gain * self.control.dt
        if not 0.0 < step <= 1.0:
            raise ValueError(  # names both fields: either may be the one to change
                f"ik.posture_gain, control.rate_hz: the posture step ik.posture_gain / "
                f"control.rate_hz = {step:g} must be in (0, 1]"
            )
        return self


class DzSection(_Section):
    polygon: list[tuple[float, float]] = Field(min_length=3)  # m, feet frame, counter-clockwise

    @field_validator("polygon")
    @classmethod
    def _convex(cls, polygon: list[tuple[float, float]]) -> list[tuple[float, float]]:

        if not is_convex_ccw(np.asarray(polygon, dtype=float)):
            raise ValueError("the deadband zone must be a convex polygon listed counter-clockwise")
        return polygon

    @property
    def polygon_F(self) -> np.ndarray:
        return np.asarray(self.polygon, dtype=float)


class SubjectProfile(_Section):
    id: str = Field(min_length=1)
    mass: Annotated[float, Field(gt=20, lt=250)]  # kg
    height: Annotated[float, Field(gt=1.0, lt=2.3)]  # m
    sex: Literal["f", "m"]
    foot_length: Annotated[float, Field(gt=0.15, lt=0.40)]  # m, heel to toe tip
    foot_width: Annotated[float, Field(gt=0.05, lt=0.20)]  # m
    stance_width: Annotated[float, Field(gt=0.0, lt=0.8)] = 0.20  # m, ankle to ankle
    heel_offset_frac: Annotated[float, Field(gt=0.05, lt=0.5)] = 0.23  # ankle→heel / foot length
    dz: DzSection | None = None

    @model_validator(mode="after")
    def _dz_inside_support(self) -> SubjectProfile:
        """The DZ must lie inside the support polygon of this subject's feet (parallel feet
        ``stance_width`` apart), within 1 mm."""
        if self.dz is not None:
            support_F = nominal_support_F(self)
            worst = max(signed_distance(support_F, p) for p in self.dz.polygon_F)
            if worst > 1e-3:
                raise ValueError(
                    f"dz.polygon: the deadband zone reaches {100 * worst:.1f} cm outside the "
                    "support polygon of the feet (foot_length, foot_width, stance_width, "
                    "heel_offset_frac)"
                )
        return self


def _read(path: Path) -> dict[str, Any]:
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ProfileError(path, "", "no such file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise ProfileError(path, "", f"cannot read: {err}") from None
    except tomllib.TOMLDecodeError as err:
        raise ProfileError(path, "", f"not valid TOML: {err}") from None


def _validate(source: Path | str, data: Mapping[str, Any], model: type[BaseModel]) -> BaseModel:
    """``data`` as ``model``; a :class:`ProfileError` naming ``source`` and the first field."""
    try:
        return model.model_validate(data)
    except ValidationError as err:
        first = err.errors()[0]
        field, problem = ".".join(str(p) for p in first["loc"]), first["msg"]
        if not field:  # a check across fields names its field: ValueError("dz.polygon: …")
            field, _, problem = problem.removeprefix("Value error, ").partition(": ")
        more = f" (and {err.error_count() - 1} more problems)" if err.error_count() > 1 else ""
        raise ProfileError(source, field or "(top level)", problem + more) from None


def _load(path: Path, model: type[BaseModel]) -> BaseModel:
    return _validate(path, _read(path), model)


def overlaid(base: Mapping[str, Any], overlay: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``overlay`` on top, table by table: a table merges field by field, any
    other value (numbers, strings, lists) replaces the base's whole."""
    merged = dict(base)
    for key, value in overlay.items():
        if isinstance(value, Mapping) and isinstance(merged.get(key), Mapping):
            merged[key] = overlaid(merged[key], value)
        else:
            merged[key] = value
    return merged


def load_robot(path: Path | str = DEFAULT_ROBOT) -> RobotProfile:
    """A robot profile. Any file but the default profile may be partial (an overlay such as
    ``balancebot tune`` writes): it is laid over the default profile (:func:`overlaid`) and
    the result validated as a whole, errors naming ``path`` and the field."""
    path = Path(path)
    data = _read(path)
    if path.resolve() != DEFAULT_ROBOT.resolve():
        data = overlaid(_read(DEFAULT_ROBOT), data)
    return _validate(path, data, RobotProfile)  # type: ignore[return-value]


def robot_with(robot: RobotProfile, overlay: Mapping[str, Any], source: str) -> RobotProfile:
    """``robot`` with the nested ``overlay`` ({section: {field: value}}) laid over it,
    validated like a file (errors name ``source`` and the field)."""
    return _validate(source, overlaid(robot.model_dump(), overlay), RobotProfile)  # type: ignore[return-value]


def load_subject(path: Path | str = DEFAULT_SUBJECT) -> SubjectProfile:
    subject = _load(Path(path), SubjectProfile)
    return subject  # type: ignore[return-value]


def write_subject(subject: SubjectProfile, path: Path | str) -> Path:
    """Write a subject profile TOML (the format ``load_subject`` reads back)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = subject.model_dump(exclude_none=True)
    if subject.dz is not None:
        data["dz"] = {"polygon": [[round(x, 5), round(y, 5)] for x, y in subject.dz.polygon]}
    path.write_text(tomli_w.dumps(data), encoding="utf-8")
    return path
