"""World builder: MJCF generated from a scenario, with per-geom ground-truth labels.

``build_world(scenario, phase)`` makes the terrain (plane or heightfield), the static scene
(explicit objects, walls, buildings, and a seeded procedural scatter of trees, rocks and poles
that keeps out of the route corridor), the vehicle, and, in the repeat phase only, the changes
(static objects and kinematic pedestrians). Geom order is: terrain and static scene, vehicle,
then changes, so the teach world's geoms are a prefix of the repeat world's and share ids.

Contacts (values in :mod:`sim.world.constants`): condim 3 (sliding friction only), friction 1.0
tire/ground, solref (0.02 s, 1.0), implicitfast integration at ``repeat.physics_hz``; each wheel
hangs on a sprung slide joint so the load is shared on uneven ground. Pedestrians use their
own collision bit, so they touch the vehicle but never the static scene.

Object yaw: ``yaw_deg`` is a world yaw for objects placed by ``position`` and relative to the
route heading for objects placed by ``along`` (a sign with yaw 180 faces an approaching vehicle).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import mujoco
import numpy as np

from sim.config import ChangeConfig, Scenario, ScenarioError, TerrainConfig
from sim.world import constants as C
from sim.world.pedestrian import Pedestrian, PedestrianPath
from sim.world.route import Route, RouteError
from sim.world.types import (
    CLASS_ID,
    REFLECTIVITY,
    RETROREFLECTIVE,
    GeomLabels,
    InstanceInfo,
    WorldInfo,
)
from sim.world.vehicle import Vehicle

Phase = Literal["teach", "repeat"]
VEHICLE_INSTANCE = 1  # instance id of the vehicle (its struts are the only visible parts)


class WorldBuildError(ValueError):
    """The scenario cannot be turned into a world (reported as a ScenarioError by the CLI)."""


# --------------------------------------------------------------------------- terrain
class Terrain:
    """Ground height z(x, y) [m], world frame: zero (flat) or a seeded smooth sum of sines.

    Rolling terrain: three plane waves with wavelengths (1, 1.7, 0.6) x ``wavelength_m``,
    seeded directions and phases, weights (1, 0.5, 0.25) normalised so ``|z| <= amplitude_m``.
    """

    WAVE_SCALES = (1.0, 1.7, 0.6)
    WAVE_WEIGHTS = (1.0, 0.5, 0.25)

    def __init__(self, cfg: TerrainConfig, rng: np.random.Generator) -> None:
        self.kind = cfg.kind
        self.resolution_m = cfg.resolution_m
        angles = rng.uniform(0.0, np.pi, size=3)
        self.phases = rng.uniform(0.0, 2 * np.pi, size=3)
        k = 2 * np.pi / (cfg.wavelength_m * np.asarray(self.WAVE_SCALES))
        self.kx, self.ky = k * np.cos(angles), k * np.sin(angles)
        w = np.asarray(self.WAVE_WEIGHTS)
        self.weights = cfg.amplitude_m * w / w.sum()
        if self.kind == "flat":
            self.weights = np.zeros(3)

    def height(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        """Terrain height [m] at world ``x``, ``y`` (any broadcastable shapes), float64."""
        x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
        z = np.zeros(np.broadcast(x, y).shape)
        for kx, ky, ph, wt in zip(self.kx, self.ky, self.phases, self.weights, strict=True):
            if wt != 0.0:
                z = z + wt * np.sin(kx * x + ky * y + ph)
        return z


# --------------------------------------------------------------------------- MJCF helpers
def _f(v: float) -> str:
    return f"{v:.6g}"


def _vec(v: tuple[float, ...] | np.ndarray) -> str:
    return " ".join(_f(float(a)) for a in v)


def _yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    return (float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2)))


@dataclass
class _GeomLabel:
    name: str
    instance: int
    cls: str
    changed: bool
    retro: bool = False
    visible: bool = True
    moving: bool = False


class _Builder:
    """Accumulates MJCF text and the label of every named geom."""

    def __init__(self) -> None:
        self.labels: list[_GeomLabel] = []
        self.instances: list[InstanceInfo] = []
        self.next_instance = VEHICLE_INSTANCE + 1

    def new_instance(self, cls: str, name: str, changed: bool, xy: np.ndarray, r: float) -> int:
        iid = self.next_instance
        self.next_instance += 1
        self.instances.append(
            InstanceInfo(iid, cls, name, changed, (float(xy[0]), float(xy[1])), float(r))
        )
        return iid

    def geom(self, label: _GeomLabel, kind: str, size: tuple[float, ...], pos: np.ndarray,
             quat: tuple[float, ...] | None = None, contype: int = C.BIT_STATIC,
             conaffinity: int = C.BIT_STATIC, extra: str = "") -> str:
        self.labels.append(label)
        q = f' quat="{_vec(quat)}"' if quat is not None else ""
        rgba = "1 0.45 0 1" if label.cls == "cone" else "0.6 0.6 0.6 1"
        return (f'<geom name="{label.name}" type="{kind}" size="{_vec(size)}" pos="{_vec(pos)}"{q}'
                f' contype="{contype}" conaffinity="{conaffinity}" condim="{C.CONDIM}"'
                f' rgba="{rgba}"{extra}/>')


def _rotz(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _parts_geoms(b: _Builder, parts: tuple[C.Part, ...], prefix: str, iid: int, cls: str,
                 changed: bool, origin: np.ndarray, yaw: float, scale: float,
                 world_frame: bool = True, contype: int = C.BIT_STATIC,
                 conaffinity: int = C.BIT_STATIC, moving: bool = False) -> list[str]:
    """Geoms of a part list placed at ``origin`` (3,) with ``yaw``; body frame if not world."""
    R = _rotz(yaw) if world_frame else np.eye(3)
    out = []
    for k, p in enumerate(parts):
        pos = (origin if world_frame else np.zeros(3)) + R @ (np.asarray(p.pos) * scale)
        q = np.zeros(4)
        mujoco.mju_euler2Quat(q, np.asarray(p.euler, dtype=np.float64), "xyz")
        qz = np.asarray(_yaw_quat(yaw if world_frame else 0.0))
        qq = np.zeros(4)
        mujoco.mju_mulQuat(qq, qz, q)
        label = _GeomLabel(f"{prefix}_{k}", iid, cls, changed, retro=p.retro, moving=moving)
        size = tuple(v * scale for v in p.size)
        out.append(b.geom(label, p.kind, size, pos, tuple(qq), contype, conaffinity))
    return out


def _object_parts(kind: str, scale: float, rng: np.random.Generator | None = None,
                  size: float | None = None, height: float | None = None) -> tuple[C.Part, ...]:
    """Primitive parts of an object type at scale 1 (per-instance sizes for pole/rock/tree)."""
    if kind in C.OBJECT_PARTS:
        return C.OBJECT_PARTS[kind]
    if kind == "pole":
        r = size or C.DEFAULT_POLE_RADIUS_M
        h = height or C.DEFAULT_POLE_HEIGHT_M
        return (C.Part("cylinder", (r, h / 2), (0.0, 0.0, h / 2)),)
    if kind == "rock":
        r = size or C.DEFAULT_ROCK_RADIUS_M
        b, c = (0.8, 0.55) if rng is None else (rng.uniform(0.6, 1.0), rng.uniform(0.4, 0.7))
        return (C.Part("ellipsoid", (r, r * b, r * c), (0.0, 0.0, 0.25 * r * c)),)
    if kind == "tree":
        r = size or C.DEFAULT_TREE_RADIUS_M
        h = height or C.DEFAULT_TREE_HEIGHT_M
        cr = min(2.0, 0.18 * h)
        return (
            C.Part("cylinder", (r, 0.35 * h), (0.0, 0.0, 0.35 * h)),
            C.Part("ellipsoid", (cr, cr, 0.2 * h), (0.0, 0.0, 0.75 * h)),
        )
    raise WorldBuildError(f"unknown object type {kind!r}")


def _radius(kind: str, scale: float, size: float | None = None) -> float:
    return (size if size is not None else C.OBJECT_RADIUS_M.get(kind, 0.5)) * scale


# --------------------------------------------------------------------------- vehicle MJCF
def _vehicle_mjcf(b: _Builder, sc: Scenario, start: np.ndarray, yaw: float) -> str:
    v = sc.vehicle
    lab = lambda name, vis=False: _GeomLabel(name, VEHICLE_INSTANCE, "vehicle", False,  # noqa: E731
                                            visible=vis)
    top = v.height_m - 0.15
    half_w = (v.track_width_m - C.WHEEL_WIDTH_M) / 2 - 0.02
    chassis_mass = v.mass_kg - 4 * C.WHEEL_MASS_KG
    if chassis_mass <= 0:
        raise WorldBuildError(f"vehicle.mass_kg {v.mass_kg} is below the wheels' mass")
    half_h = (top - C.CHASSIS_BOTTOM_M) / 2
    lines = [
        f'<body name="{C.VEHICLE_BODY}" pos="{_vec(start)}" quat="{_vec(_yaw_quat(yaw))}">',
        f'<freejoint name="{C.VEHICLE_JOINT}"/>',
        b.geom(lab("chassis"), "box", (v.length_m / 2, half_w, half_h),
               np.array([0.0, 0.0, C.CHASSIS_BOTTOM_M + half_h]), contype=C.BIT_VEHICLE,
               conaffinity=C.BIT_VEHICLE, extra=f' mass="{_f(chassis_mass)}"'),
        f'<site name="{C.LIDAR_SITE}" pos="0 0 {_f(v.lidar_mount_z_m)}" size="0.02"/>',
        b.geom(lab("lidar_housing"), "cylinder", (C.LIDAR_HOUSING_RADIUS_M,
               C.LIDAR_HOUSING_HALF_M), np.array([0.0, 0.0, v.lidar_mount_z_m]), contype=0,
               conaffinity=0, extra=' mass="0.5"'),
    ]
    if v.struts:
        z0, z1 = top, v.lidar_mount_z_m + 0.08
        for k, (dx, dy) in enumerate(C.STRUT_OFFSETS_XY):
            lines.append(b.geom(lab(f"{C.STRUT_PREFIX}_{k}", True), "cylinder",
                                (C.STRUT_RADIUS_M, (z1 - z0) / 2),
                                np.array([dx, dy, (z0 + z1) / 2]), contype=0, conaffinity=0,
                                extra=' mass="0.3"'))
        lines.append(b.geom(lab("strut_bar", True), "box", (0.02, 0.12, 0.015),
                            np.array([C.STRUT_OFFSETS_XY[0][0], 0.0, z1]), contype=0,
                            conaffinity=0, extra=' mass="0.2"'))
    r = v.wheel_radius_m
    # Suspension: a vertical spring per wheel shares the load between the four wheels on
    # uneven ground (a rigid 4-wheel body rests on 3); springref cancels the static sag.
    k = C.SUSPENSION_STIFFNESS_NPM
    sag = chassis_mass * 9.81 / 4 / k
    damp = 2 * C.SUSPENSION_DAMPING_RATIO * np.sqrt(k * chassis_mass / 4)
    for name in C.WHEEL_NAMES:
        x = v.wheelbase_m / 2 * (1 if name[-2] == "f" else -1)
        y = v.track_width_m / 2 * (1 if name[-1] == "l" else -1)
        lines += [
            f'<body name="{name}" pos="{_f(x)} {_f(y)} {_f(r)}">',
            f'<joint name="{name}_susp" type="slide" axis="0 0 1" stiffness="{_f(k)}"'
            f' damping="{_f(damp)}" springref="{_f(-sag)}" range="-0.08 0.08" limited="true"/>',
            f'<joint name="{name}_joint" type="hinge" axis="0 1 0" damping="0.5"'
            f' armature="0.05"/>',
            b.geom(lab(name), "cylinder", (r, C.WHEEL_WIDTH_M / 2), np.zeros(3),
                   quat=(0.7071068, 0.7071068, 0.0, 0.0), contype=C.BIT_VEHICLE,
                   conaffinity=C.BIT_VEHICLE,
                   extra=f' mass="{_f(C.WHEEL_MASS_KG)}" friction="{_vec(C.WHEEL_FRICTION)}"'),
            "</body>",
        ]
    lines.append("</body>")
    return "\n".join(lines)


# --------------------------------------------------------------------------- world
@dataclass
class World:
    """A built world. ``terrain_height(x, y) -> z`` is vectorised (world frame, metres)."""

    model: mujoco.MjModel
    data: mujoco.MjData
    info: WorldInfo
    route: Route
    vehicle: Vehicle
    terrain: Terrain
    scenario: Scenario
    phase: Phase
    xml: str

    def terrain_height(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        """Ground height z [m] at world x, y (broadcastable), float64."""
        return self.terrain.height(x, y)

    @property
    def terrain_geom_id(self) -> int:
        """MuJoCo geom id of the ground (plane or heightfield)."""
        return int(mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, C.TERRAIN_GEOM))


def _place(route: Route, position: tuple[float, float] | None, along: tuple[float, float] | None,
           yaw_deg: float, where: str, path: str) -> tuple[np.ndarray, float]:
    """World xy (2,) and yaw [rad] of an object placed by position or along=(s, q)."""
    if position is not None:
        return np.asarray(position, dtype=np.float64), np.deg2rad(yaw_deg)
    assert along is not None
    try:
        xy = route.point_at(along[0], along[1])
        heading = float(route.heading_at(along[0]))
    except RouteError as exc:
        raise ScenarioError(path, f"{where}.along", str(exc)) from None
    return xy, heading + np.deg2rad(yaw_deg)


def _scatter(rng: np.random.Generator, n: int, half: np.ndarray, route: Route, keep_out: float,
             avoid: np.ndarray) -> np.ndarray:
    """``n`` candidate xy uniformly in the extent, minus those near the route or ``avoid``."""
    if n == 0:
        return np.zeros((0, 2))
    xy = rng.uniform(-half + 1.0, half - 1.0, size=(n, 2))
    ok = route.distance_to(xy) >= keep_out
    if len(avoid):
        d = np.linalg.norm(xy[:, None] - avoid[None], axis=-1).min(axis=1)
        ok &= d >= C.SCATTER_MIN_SEPARATION_M
    return xy[ok]


def build_world(scenario: Scenario, phase: Phase, *, path: str = "<scenario>") -> World:
    """Build the MuJoCo world of ``scenario`` for the ``"teach"`` or ``"repeat"`` phase.

    Deterministic given ``scenario.seed``: terrain phases and procedural placement come from
    ``np.random.default_rng(seed)`` in a fixed order and never depend on the phase.
    Raises :class:`~sim.config.ScenarioError` if a placement is impossible (``path`` names the
    file in the message).
    """
    if phase not in ("teach", "repeat"):
        raise ValueError(f"phase must be 'teach' or 'repeat', got {phase!r}")
    sc = scenario
    rng = np.random.default_rng(sc.seed)
    route = Route.from_config(sc.route)
    terrain = Terrain(sc.world.terrain, rng)
    half = np.asarray(sc.world.extent_m) / 2
    b = _Builder()
    static: list[str] = []

    def inside(xy: np.ndarray, where: str) -> None:
        if np.any(np.abs(xy) > half):
            raise ScenarioError(path, where, f"position {np.round(xy, 2).tolist()} is outside "
                                             f"the world extent {list(sc.world.extent_m)}")

    # ---- terrain
    if sc.world.terrain.kind == "flat":
        assets = ""
        static.append(b.geom(_GeomLabel(C.TERRAIN_GEOM, 0, "ground", False), "plane",
                             (half[0], half[1], 0.1), np.zeros(3),
                             extra=f' friction="{_vec(C.GROUND_FRICTION)}"'))
        hf = None
    else:
        res = sc.world.terrain.resolution_m
        ncol = int(np.ceil(2 * half[0] / res)) + 1
        nrow = int(np.ceil(2 * half[1] / res)) + 1
        gx = np.linspace(-half[0], half[0], ncol)
        gy = np.linspace(-half[1], half[1], nrow)
        hf = terrain.height(gx[None, :], gy[:, None])  # (nrow, ncol), row = y
        lo, hi = float(hf.min()), float(hf.max())
        zrange = max(hi - lo, 1e-3)
        assets = (f'<asset><hfield name="{C.HFIELD_NAME}" nrow="{nrow}" ncol="{ncol}" '
                  f'size="{_f(half[0])} {_f(half[1])} {_f(zrange)} 1"/></asset>')
        hf = ((hf - lo) / zrange, lo)
        static.append(b.geom(_GeomLabel(C.TERRAIN_GEOM, 0, "ground", False), "hfield", (),
                             np.array([0.0, 0.0, lo]),
                             extra=f' hfield="{C.HFIELD_NAME}" friction="'
                                   f'{_vec(C.GROUND_FRICTION)}"').replace(' size=""', ""))

    # ---- explicit static objects
    def add_object(kind: str, xy: np.ndarray, yaw: float, scale: float, changed: bool,
                   name: str, size: float | None = None, height: float | None = None,
                   orng: np.random.Generator | None = None) -> list[str]:
        parts = _object_parts(kind, scale, orng, size, height)
        iid = b.new_instance(kind, name, changed, xy, _radius(kind, scale, size))
        z = float(terrain.height(xy[0], xy[1]))
        origin = np.array([xy[0], xy[1], z])
        return _parts_geoms(b, parts, f"{'c' if changed else 's'}{iid}", iid, kind, changed,
                            origin, yaw, scale)

    avoid = []
    for i, o in enumerate(sc.world.objects):
        xy, yaw = _place(route, o.position, o.along, o.yaw_deg, f"world.objects[{i}]", path)
        inside(xy, f"world.objects[{i}]")
        avoid.append(xy)
        static += add_object(o.type, xy, yaw, o.scale, False, f"object{i}_{o.type}")
    change_xy = []
    for i, c in enumerate(sc.changes):
        xy, yaw = _place(route, c.position, c.along, c.yaw_deg, f"changes[{i}]", path)
        inside(xy, f"changes[{i}]")
        change_xy.append((xy, yaw))
        avoid.append(xy)
    for i, w in enumerate(sc.world.walls):
        a, e = np.asarray(w.start), np.asarray(w.end)
        length = float(np.linalg.norm(e - a))
        if length < 1e-6:
            raise ScenarioError(path, f"world.walls[{i}]", "start and end coincide")
        mid = (a + e) / 2
        iid = b.new_instance("wall", f"wall{i}", False, mid, length / 2)
        yaw = float(np.arctan2(*(e - a)[::-1]))
        z = float(terrain.height(mid[0], mid[1]))
        static.append(b.geom(_GeomLabel(f"s{iid}_0", iid, "wall", False), "box",
                             (length / 2, w.thickness_m / 2, w.height_m / 2),
                             np.array([mid[0], mid[1], z + w.height_m / 2]), _yaw_quat(yaw)))
    for i, bl in enumerate(sc.world.buildings):
        c = np.asarray(bl.center)
        iid = b.new_instance("building", f"building{i}", False, c,
                             float(np.hypot(bl.size_m[0], bl.size_m[1]) / 2))
        z = float(terrain.height(c[0], c[1]))
        static.append(b.geom(_GeomLabel(f"s{iid}_0", iid, "building", False), "box",
                             tuple(s / 2 for s in bl.size_m),
                             np.array([c[0], c[1], z + bl.size_m[2] / 2]),
                             _yaw_quat(np.deg2rad(bl.yaw_deg))))

    # ---- procedural scatter (never places changes; keeps out of the corridor)
    av = np.asarray(avoid).reshape(-1, 2)
    f = sc.world.forest
    area = float(np.prod(2 * half))
    n_trees = int(rng.poisson(f.density_per_100m2 * area / 100.0)) if f.density_per_100m2 else 0
    for k, xy in enumerate(_scatter(rng, n_trees, half, route, f.keep_out_m, av)):
        r, h = rng.uniform(*f.trunk_radius_m), rng.uniform(*f.height_m)
        static += add_object("tree", xy, 0.0, 1.0, False, f"tree{k}", size=r, height=h)
    for kind, cfg in (("rock", sc.world.rocks), ("pole", sc.world.poles)):
        for k, xy in enumerate(_scatter(rng, cfg.count, half, route, cfg.keep_out_m, av)):
            size = rng.uniform(*cfg.size_m)
            height = rng.uniform(3.0, 5.0) if kind == "pole" else None
            static += add_object(kind, xy, rng.uniform(0, 2 * np.pi), 1.0, False, f"{kind}{k}",
                                 size=size, height=height, orng=rng)

    # ---- vehicle at the route start, on the terrain, heading along the route
    start_xy = route.xy[0]
    z0 = float(terrain.height(start_xy[0], start_xy[1])) + 0.01
    vehicle_xml = _vehicle_mjcf(b, sc, np.array([start_xy[0], start_xy[1], z0]),
                                float(route.yaw[0]))

    # ---- changes (repeat only)
    change_xml: list[str] = []
    ped_specs: list[tuple[int, str, ChangeConfig, np.ndarray, float]] = []
    if phase == "repeat":
        for i, (c, (xy, yaw)) in enumerate(zip(sc.changes, change_xy, strict=True)):
            name = f"change{i}_{c.type}"
            if c.type == "pedestrian":
                iid = b.new_instance("pedestrian", name, True, xy, _radius("pedestrian", c.scale))
                geoms = _parts_geoms(b, C.HUMAN_PARTS, f"c{iid}", iid, "pedestrian", True,
                                     np.zeros(3), 0.0, c.scale, world_frame=False,
                                     contype=C.BIT_PEDESTRIAN, conaffinity=0, moving=True)
                z = float(terrain.height(xy[0], xy[1]))
                change_xml += [f'<body name="{name}" mocap="true" pos="{_vec((*xy, z))}">',
                               *geoms, "</body>"]
                ped_specs.append((iid, name, c, xy, yaw))
            else:
                geoms = add_object(c.type, xy, yaw, c.scale, True, name)
                change_xml += [f'<body name="{name}">', *geoms, "</body>"]

    opt = sc.repeat
    xml = "\n".join([
        '<mujoco model="lasersam_world">',
        f'<option timestep="{_f(1.0 / opt.physics_hz)}" integrator="implicitfast"/>',
        f'<default><geom solref="{_vec(C.CONTACT_SOLREF)}"/></default>',
        assets,
        "<worldbody>",
        *static,
        vehicle_xml,
        *change_xml,
        "</worldbody>",
        "<actuator>",
        *(f'<velocity name="act_{w}" joint="{w}_joint" kv="{_f(C.WHEEL_KV)}" forcelimited="true"'
          f' forcerange="{_f(-sc.vehicle.wheel_torque_limit_nm)} '
          f'{_f(sc.vehicle.wheel_torque_limit_nm)}"/>' for w in C.WHEEL_NAMES),
        "</actuator>",
        "</mujoco>",
    ])
    try:
        model = mujoco.MjModel.from_xml_string(xml)
    except ValueError as exc:  # an invalid size etc. that validation did not catch
        raise WorldBuildError(f"MuJoCo rejected the generated model: {exc}") from None
    if hf is not None:
        model.hfield_data[:] = hf[0].ravel().astype(np.float32)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)

    labels = GeomLabels.empty(model.ngeom)
    for lab in b.labels:
        gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, lab.name)
        labels.instance[gid] = lab.instance
        labels.cls[gid] = CLASS_ID[lab.cls]
        labels.changed[gid] = lab.changed
        labels.reflectivity[gid] = RETROREFLECTIVE if lab.retro else REFLECTIVITY[lab.cls]
        labels.lidar_visible[gid] = lab.visible
        labels.moving[gid] = lab.moving
    movers = []
    for iid, name, c, xy, _yaw in ped_specs:
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
        ped_path = PedestrianPath.from_relative(xy, c.waypoints, c.speed_mps, c.start_time_s,
                                                c.loop, terrain.height)
        gids = np.flatnonzero(model.geom_bodyid == bid)
        movers.append(Pedestrian(ped_path, bid, int(model.body_mocapid[bid]), gids, iid))
    info = WorldInfo(labels=labels, instances=b.instances, movers=movers)
    vehicle = Vehicle(model, data, sc.vehicle)
    world = World(model, data, info, route, vehicle, terrain, sc, phase, xml)
    for m in movers:  # mocap bodies start at their t=0 pose
        _set_mocap(world, m, 0.0)
    mujoco.mj_forward(model, data)
    return world


def _set_mocap(world: World, mover: Pedestrian, t: float) -> None:
    T = mover.pose_at(np.array([t]))[0]
    world.data.mocap_pos[mover.mocap_id] = T[:3, 3]
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, T[:3, :3].ravel())
    world.data.mocap_quat[mover.mocap_id] = q


def set_mocap_poses(world: World, t: float) -> None:
    """Move every mover's mocap body to its pose at sim time ``t`` [s]."""
    for m in world.info.movers:
        _set_mocap(world, m, t)  # type: ignore[arg-type]


HeightFn = Callable[[np.ndarray, np.ndarray], np.ndarray]
__all__ = ["World", "Terrain", "build_world", "set_mocap_poses", "WorldBuildError",
           "VEHICLE_INSTANCE", "HeightFn"]
