"""Live 3D view of a session in meshcat: the robot, the person, the balance state, from the side.

:meth:`Viewer.update` publishes at most ``rate_hz`` times per second of loop time and of wall
time and costs a clock read in between; a publish sends one :class:`SceneFrame` (≈ 50 pipelined
commands; the polygons only when they change). A server that stops answering turns the viewer
off (:attr:`Viewer.failure`) instead of stopping the loop.

Drawn: the robot from the URDF's visual boxes and cylinders (one node per moving joint posed by
pinocchio's forward kinematics); the person as MVN's 23 segments, a skeleton (bones along MVN's
joints, the head): the suit's, with its hand segment on the handle, or the simulated body with
its arm in the same layout; the
support polygon and the DZ filled on the floor; the CoP coloured by its class (inside, outside,
hold, stop); the human force as an arrow from the handle, ``FORCE_M_PER_PCT_BW`` metres per % of
body weight; the admittance reference; the DZ edge the CoP is outside of (MBA's mirror line);
the registration residual as a bar beside the scene (``RESIDUAL_BAR_M_PER_M`` m per m).

The camera looks from the person's right (−y of F, their holding arm in front of the body) at
the point midway between the person's feet and the robot's base, VIEW_HEIGHT_M up: the scene's
root carries that view transform (x along the person's forward), re-anchored when the midpoint
moves or the feet turn (``VIEW_REANCHOR_M``), so the meshcat controls orbit around the session.
"""

from __future__ import annotations

import importlib
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from balancebot.core.closing import Closing
from balancebot.robot.model import URDF_PATH, translation
from balancebot.viz.channel import Channel, ViewerError, connect
from balancebot.viz.frame import (
    BONES,
    HEAD,
    SceneFrame,
    frame_from_tick,
    person_pose,
    pose_segments,
)

if TYPE_CHECKING:
    from balancebot.core.interfaces import RobotState
    from balancebot.runtime.loop import TickResult
    from balancebot.sim.person import Person

SCENE = "/meshcat/balancebot"  # the scene node of everything drawn here (in W)
HUD = "/meshcat/balancebot_hud"  # drawn in the view frame, beside the scene
CAMERA = "/Cameras/default/rotated/<object>"
#: Camera position in the view frame V [m] (origin midway between feet and base at
#: VIEW_HEIGHT_M, x the person's forward): from the person's right, a little above.
CAMERA_V = (0.25, -1.9, 0.95)
VIEW_HEIGHT_M = 0.7
VIEW_REANCHOR_M = 0.3  # m of the midpoint, or rad of the feet's heading
FORCE_M_PER_PCT_BW = 0.05  # arrow length per % of body weight (10 % BW = 0.5 m)
RESIDUAL_BAR_M_PER_M = 10.0  # residual bar height per metre of residual (1 cm = 0.1 m)
HEAD_RADIUS_M = 0.1
BONE_RADIUS_M = 0.025
POLYGON_TOLERANCE_M = 1e-3  # republish a polygon only when a vertex moved more than this
COLORS = {
    "base_link": 0x505560, "arm_base": 0x30343A, "ft_sensor": 0x202020, "handle": 0xFF8C00,
    "arm": 0xB8C4D0, "person": 0xE0B090, "hand": 0x8C564B, "support": 0x404040,
    "dz": 0x17BECF, "ref": 0xFF7F0E, "force": 0xC81E8C, "edge": 0xFFFFFF, "residual": 0xBCBD22,
}  # fmt: skip
#: CoP colours by COP_CLASSES: inside green, outside red, hold amber, stop black.
COP_COLORS = (0x2CA02C, 0xD62728, 0xFFBF00, 0x000000)
HIDDEN = np.diag([0.0, 0.0, 0.0, 1.0])  # a node's transform that hides it


@dataclass
class ViewerCost:
    """Wall time spent in :meth:`Viewer.update`: in total and in the calls that published."""

    calls: int = 0
    publishes: int = 0
    total_s: float = 0.0
    publish_s: float = 0.0

    @property
    def per_publish_ms(self) -> float:
        return 1e3 * self.publish_s / self.publishes if self.publishes else 0.0

    @property
    def per_call_us(self) -> float:
        """Amortised cost per control tick (every tick calls ``update``)."""
        return 1e6 * self.total_s / self.calls if self.calls else 0.0

    def as_dict(self) -> dict[str, float]:
        return {
            "calls": self.calls,
            "publishes": self.publishes,
            "per_publish_ms": self.per_publish_ms,
            "per_call_us": self.per_call_us,
        }


def segment_columns(a: list[float], b: list[float], min_length_m: float = 1e-3) -> list[float]:
    """The 4×4 that maps meshcat's unit cylinder (height 1 along y, centred) onto a → b, as
    its 16 cells column by column.

    Plain float arithmetic: ``np.cross`` would cost ten times the whole function.
    """
    ax, ay, az = a[0], a[1], a[2]
    bx, by, bz = b[0], b[1], b[2]
    dx, dy, dz = bx - ax, by - ay, bz - az
    length = math.sqrt(dx * dx + dy * dy + dz * dz)
    if length > 1e-12:
        dx, dy, dz = dx / length, dy / length, dz / length
    else:
        dx, dy, dz = 0.0, 0.0, 1.0
    # x ⟂ y = d: d × e_z, or d × e_x when d is nearly vertical; then z = x × y.
    xx, xy, xz = (dy, -dx, 0.0) if abs(dz) < 0.9 else (0.0, dz, -dy)
    n = math.sqrt(xx * xx + xy * xy + xz * xz)
    xx, xy, xz = xx / n, xy / n, xz / n
    zx, zy, zz = xy * dz - xz * dy, xz * dx - xx * dz, xx * dy - xy * dx
    s = max(length, min_length_m)
    return [
        xx, xy, xz, 0.0, dx * s, dy * s, dz * s, 0.0, zx, zy, zz, 0.0,
        (ax + bx) / 2, (ay + by) / 2, (az + bz) / 2, 1.0,
    ]  # fmt: skip


def segment_T(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """:func:`segment_columns` as a 4×4 array."""
    a_, b_ = np.asarray(a, dtype=float)[:3].tolist(), np.asarray(b, dtype=float)[:3].tolist()
    return np.array(segment_columns(a_, b_)).reshape(4, 4).T


def planar_T(x: float, y: float, c: float, s: float, z: float = 0.0) -> np.ndarray:
    """The 4×4 of the planar pose (x, y, cos ψ, sin ψ) lifted to height ``z``."""
    return np.array(((c, -s, 0.0, x), (s, c, 0.0, y), (0.0, 0.0, 1.0, z), (0.0, 0.0, 0.0, 1.0)))


def fan_mesh(polygon: np.ndarray, z: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (N, 3) at height ``z`` and fan triangles (N − 2, 3) of a convex polygon."""
    n = len(polygon)
    vertices = np.column_stack([polygon, np.full(n, z)])
    faces = np.array([(0, k, k + 1) for k in range(1, n - 1)], dtype=np.uint32).reshape(-1, 3)
    return vertices, faces


# URDF cylinders run along z, meshcat's along y: turn them by +90° about x.
_Y_TO_Z = np.array([[1.0, 0, 0, 0], [0, 0, -1.0, 0], [0, 1.0, 0, 0], [0, 0, 0, 1.0]])


class _RobotScene:
    """The URDF visuals under one node per joint; ``pose(q)`` sets those nodes' W poses."""

    def __init__(self, channel: Channel, root: str, urdf_path: Path):
        import meshcat.geometry as g
        import pinocchio as pin

        self._pin, self._channel = pin, channel
        self.model, visuals = pin.buildModelsFromUrdf(
            str(urdf_path), geometry_types=pin.GeometryType.VISUAL
        )
        self.data = self.model.createData()
        self.nodes: dict[int, str] = {}
        for geom in visuals.geometryObjects:
            joint = geom.parentJoint
            node = self.nodes.setdefault(joint, f"{root}/robot/{self.model.names[joint]}")
            shape = geom.geometry
            if hasattr(shape, "halfSide"):
                obj, local = g.Box(2 * np.asarray(shape.halfSide)), geom.placement.homogeneous
            else:
                obj = g.Cylinder(2 * shape.halfLength, shape.radius)
                local = geom.placement.homogeneous @ _Y_TO_Z
            color = COLORS.get(geom.name.rsplit("_", 1)[0], COLORS["arm"])
            channel.set_object(f"{node}/{geom.name}", obj, g.MeshLambertMaterial(color=color))
            channel.set_transform(f"{node}/{geom.name}", local)

    def pose(self, q: np.ndarray) -> None:
        self._pin.forwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        for joint, node in self.nodes.items():
            self._channel.set_transform(node, self.data.oMi[joint].homogeneous)


class Viewer(Closing):
    """A meshcat scene of the session, updated from the control loop (module docstring).

    ``rate_hz``: publishing rate limit; ``zmq_url``: an already running meshcat server (else
    one is started); ``timeout_s``: how long the server may leave commands unanswered.
    Use as a context manager, or call :meth:`close`, to stop a server started here.
    """

    def __init__(
        self,
        rate_hz: float = 30.0,
        zmq_url: str | None = None,
        urdf_path: Path | str = URDF_PATH,
        timeout_s: float = 2.0,
    ):
        if rate_hz <= 0:
            raise ViewerError(f"rate_hz must be > 0, got {rate_hz}")
        self.period_s = 1.0 / rate_hz
        self.cost = ViewerCost()
        self.failure = ""
        self._vis = connect(zmq_url, timeout_s)
        self._channel = Channel(self._vis.window.zmq_url, timeout_s)
        self._g = importlib.import_module("meshcat.geometry")
        self._last_t = self._last_wall = -math.inf
        self._polygons: dict[str, np.ndarray] = {}
        self._cop_class: int | None = None
        self._shown: dict[str, bool] = {}
        self._view_anchor: tuple[float, float, float, float] | None = None
        self._skeleton: tuple[np.ndarray | None, np.ndarray | None] = (None, None)
        try:
            self._channel.delete(SCENE)
            self._channel.delete(HUD)
            self._robot = _RobotScene(self._channel, SCENE, Path(urdf_path))
            self._static_objects()
            x, y, z = CAMERA_V
            self._channel.set_property(CAMERA, "position", [x, z, -y])  # three.js is y-up
            self._channel.drain(wait=True)
        except Exception:
            self.close()
            raise

    @property
    def web_url(self) -> str:
        """Where a browser shows the scene."""
        return str(self._vis.url())

    @property
    def server_pid(self) -> int | None:
        """The process id of the meshcat server this viewer started (None when it connected
        to a server already running): an operator's ``kill`` target when the view hangs."""
        proc = getattr(self._vis.window, "server_proc", None)
        return None if proc is None else int(proc.pid)

    def _material(self, name: str) -> object:
        """Unlit: the colour as given from every side (and in a screenshot)."""
        return self._g.MeshBasicMaterial(color=COLORS[name])

    def _static_objects(self) -> None:
        g, ch = self._g, self._channel
        ch.set_object(f"{SCENE}/ref", g.Sphere(0.025), self._material("ref"))
        arrow = g.Cylinder(1.0, radiusTop=0.0, radiusBottom=0.03)
        ch.set_object(f"{SCENE}/force", arrow, self._material("force"))
        ch.set_object(f"{SCENE}/edge", g.Cylinder(1.0, 0.008), self._material("edge"))
        skin = self._material("person")
        self._bone_paths = [f"{SCENE}/skeleton/bone{k}" for k in range(len(BONES))]
        for path in self._bone_paths:
            ch.set_object(path, g.Cylinder(1.0, BONE_RADIUS_M), skin)
        ch.set_object(f"{SCENE}/skeleton/head", g.Sphere(HEAD_RADIUS_M), skin)
        ch.set_object(f"{SCENE}/suit_hand", g.Sphere(0.03), self._material("hand"))
        ch.set_object(f"{HUD}/residual", g.Box([0.04, 0.04, 1.0]), self._material("residual"))
        for node in ("edge", "skeleton", "suit_hand"):
            self._show(f"{SCENE}/{node}", False)
        self._show(f"{HUD}/residual", False)

    def _show(self, node: str, visible: bool, T: np.ndarray | None = None) -> None:
        """Hide ``node`` (a zero scale), or show it at ``T`` (identity when None)."""
        if visible and T is not None:
            self._channel.set_transform(node, T)
        elif visible != self._shown.get(node):
            self._channel.set_transform(node, np.eye(4) if visible else HIDDEN)
        self._shown[node] = visible

    # -- publishing --------------------------------------------------------------------------

    def update(self, t: float, frame: Callable[[], SceneFrame]) -> bool:
        """Publish ``frame()`` if ``period_s`` has passed in loop time ``t`` [s] and in wall
        time since the last publish; True when it did. A ``t`` that goes back (a new session
        on the same viewer) restarts the loop-time count."""
        start = time.perf_counter()
        self.cost.calls += 1
        if t < self._last_t:
            self._last_t = -math.inf
        due = t - self._last_t >= self.period_s and start - self._last_wall >= self.period_s
        published = due and not self.failure
        if published:
            self._last_t, self._last_wall = t, start
            published = self.publish(frame())
            self.cost.publishes += published
            self.cost.publish_s += time.perf_counter() - start
        self.cost.total_s += time.perf_counter() - start
        return published

    def callback(
        self,
        mass_kg: float,
        person: Person | None = None,
        T_W_person: np.ndarray | None = None,
    ) -> Callable[[float, TickResult, RobotState], None]:
        """``on_tick(t, tick, state)`` for the loop, for a person of ``mass_kg``: the suit's
        newest segments from ``tick.sample_W``, or a simulated person drawn in its own world P,
        placed in W (the robot's) by ``T_W_person`` (4×4)."""
        self._skeleton = (None, None)
        self._view_anchor = None
        T = np.eye(4) if T_W_person is None else np.asarray(T_W_person, dtype=float)

        def on_tick(t: float, tick: TickResult, state: RobotState) -> None:
            sample = tick.sample_W
            if sample is not None and sample.segments_W is not None:
                self._skeleton = (sample.segments_W, sample.hand_W)

            def frame() -> SceneFrame:
                skeleton, hand = self._skeleton
                if person is not None:
                    skeleton = pose_segments(person_pose(person)) @ T[:3, :3].T + T[:3, 3]
                return frame_from_tick(tick, state.q, mass_kg, skeleton, hand)

            self.update(t, frame)

        return on_tick

    def publish(self, frame: SceneFrame) -> bool:
        """Send ``frame`` now (no rate limit); False, with :attr:`failure` set, when the
        server has stopped answering (the viewer then stays off)."""
        import zmq

        ch = self._channel
        try:
            ch.drain()
            self._view(frame)
            self._robot.pose(frame.q)
            self._balance(frame)
            ch.set_transform(f"{SCENE}/ref", translation(*frame.ref_W))
            direction = frame.force_W / max(float(np.linalg.norm(frame.force_W)), 1e-9)
            tip = frame.handle_W + FORCE_M_PER_PCT_BW * frame.force_pct_bw * direction
            ch.set_transform(f"{SCENE}/force", segment_T(frame.handle_W, tip))
            self._skeleton_drawing(frame.skeleton_W, frame.hand_W)
            self._residual(frame.residual_m)
        except (ViewerError, zmq.ZMQError) as err:
            self.failure = f"{err}; viewer off"
            return False
        return True

    def _view(self, frame: SceneFrame) -> None:
        """Re-anchor the view on the session when its centre has moved (module doc)."""
        fx, fy, c, s = frame.T_W_F
        bx, by = frame.q[:2].tolist()
        centre = (0.5 * (fx + bx), 0.5 * (fy + by), c, s)
        anchor = self._view_anchor
        if anchor is not None:
            moved = math.hypot(centre[0] - anchor[0], centre[1] - anchor[1])
            turned = abs(math.atan2(s * anchor[2] - c * anchor[3], c * anchor[2] + s * anchor[3]))
            if moved <= VIEW_REANCHOR_M and turned <= VIEW_REANCHOR_M:
                return
        self._channel.set_transform(SCENE, np.linalg.inv(planar_T(*centre, VIEW_HEIGHT_M)))
        self._channel.set_transform(HUD, translation(-1.4, 0.0, -VIEW_HEIGHT_M))
        self._view_anchor = centre

    def _balance(self, frame: SceneFrame) -> None:
        g, ch = self._g, self._channel
        self._polygon("support", frame.support_W, 0.002)
        self._polygon("dz", frame.dz_W, 0.004)
        if frame.cop_class != self._cop_class:
            material = g.MeshBasicMaterial(color=COP_COLORS[frame.cop_class])
            ch.set_object(f"{SCENE}/cop", g.Sphere(0.03), material)
            self._cop_class = frame.cop_class
        ch.set_transform(f"{SCENE}/cop", translation(frame.cop_W[0], frame.cop_W[1], 0.03))
        edge = frame.edge_W
        if edge is None:
            self._show(f"{SCENE}/edge", False)
        else:
            a, b = (np.array((*p[:2], 0.008)) for p in edge)
            self._show(f"{SCENE}/edge", True, segment_T(a, b))

    def _polygon(self, name: str, polygon: np.ndarray, z: float) -> None:
        last = self._polygons.get(name)
        same = last is not None and last.shape == polygon.shape
        if same and np.max(np.abs(last - polygon), initial=0.0) <= POLYGON_TOLERANCE_M:
            return
        g = self._g
        vertices, faces = fan_mesh(polygon, z)
        mesh = g.TriangularMeshGeometry(vertices, faces)
        self._channel.set_object(f"{SCENE}/floor/{name}", mesh, self._material(name))
        self._polygons[name] = polygon.copy()

    def _skeleton_drawing(self, segments_W: np.ndarray | None, hand_W: np.ndarray | None) -> None:
        node = f"{SCENE}/skeleton"
        self._show(node, segments_W is not None)
        if segments_W is not None:
            points, set_columns = segments_W.tolist(), self._channel.set_columns
            for path, (parent, child) in zip(self._bone_paths, BONES, strict=True):
                set_columns(path, segment_columns(points[parent], points[child]))
            head = segments_W[HEAD] + (0.0, 0.0, HEAD_RADIUS_M)
            self._channel.set_transform(f"{node}/head", translation(*head))
        hand = f"{SCENE}/suit_hand"
        self._show(hand, hand_W is not None, None if hand_W is None else translation(*hand_W))

    def _residual(self, residual_m: float | None) -> None:
        node = f"{HUD}/residual"
        if residual_m is None:
            self._show(node, False)
            return
        height = max(1e-3, min(1.0, RESIDUAL_BAR_M_PER_M * residual_m))
        T = translation(0.0, 0.0, height / 2)
        T[2, 2] = height
        self._show(node, True, T)

    # -- lifetime ----------------------------------------------------------------------------

    def close(self) -> None:
        """Close the sockets and stop the server if this viewer started it."""
        self._channel.close()
        window = self._vis.window
        window.zmq_socket.close(linger=0)
        if window.server_proc is not None:
            window.server_proc.kill()
            window.server_proc.wait()
            window.server_proc = None
