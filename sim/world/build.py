"""World builder: MJCF generated from a scenario, with per-geom ground-truth labels.

``build_world(scenario, phase)`` reads like the recipe: the terrain (:mod:`sim.world.terrain`),
the static scene (explicit objects, walls and buildings, :mod:`sim.world.objects`, and a seeded
procedural scatter of trees, rocks and poles that keeps out of the route corridor,
:mod:`sim.world.scatter`), the vehicle, and, in the repeat phase only, the changes (static
objects and kinematic pedestrians); then the MJCF text (:mod:`sim.world.mjcf`) is compiled and
each geom gets its label. Geom order is: terrain and static scene, vehicle, then changes, so the
teach world's geoms are a prefix of the repeat world's and share ids (instance ids too, which
the teach record's per-point instance labels rely on: a removed or moved teach object stays in
the repeat world as invisible, contact-free geoms marked ``removed``; a move adds its object at
the new pose as a change, after the scenario's changes).

Contacts (values in :mod:`sim.geometry.constants`): condim 3 (sliding friction only), friction 1.0
tire/ground, solref (0.02 s, 1.0), implicitfast integration at ``repeat.physics_hz``; each wheel
hangs on a sprung slide joint so the load is shared on uneven ground. Pedestrians use their
own collision bit, so they touch the vehicle but never the static scene.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import mujoco
import numpy as np

from sim.config import Scenario
from sim.geometry.route import Route
from sim.geometry.vehicle import ground_clearance_m
from sim.world.mjcf import (
    VEHICLE_INSTANCE,
    GeomLabel,
    MjcfBuilder,
    WorldBuildError,
    document,
    vehicle_body,
)
from sim.world.objects import (
    PedestrianSpec,
    Placer,
    change_bodies,
    explicit_objects,
    locate_changes,
)
from sim.world.pedestrian import Pedestrian, PedestrianPath
from sim.world.scatter import scatter
from sim.world.terrain import Terrain, ground_mjcf
from sim.world.types import CLASS_ID, REFLECTIVITY, RETROREFLECTIVE, GeomLabels, WorldInfo
from sim.world.vehicle import Vehicle

Phase = Literal["teach", "repeat"]
HeightFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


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
        return self.vehicle.terrain_geom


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
    b = MjcfBuilder()
    placer = Placer(b, terrain, route, sc.world.extent_m, path)
    placer.clearance_m = ground_clearance_m(sc.vehicle)
    ground = ground_mjcf(b, terrain, placer.half)
    removed = sc.removed_ids() if phase == "repeat" else set()
    objects, avoid = explicit_objects(placer, sc.world.objects, removed)
    changes = locate_changes(placer, [*sc.changes, *sc.moved_changes()])
    walls = [placer.wall(i, w) for i, w in enumerate(sc.world.walls)]
    buildings = [placer.building(i, bl) for i, bl in enumerate(sc.world.buildings)]
    trees_rocks_poles = scatter(placer, rng, sc.world, avoid + [c.xy for c in changes])
    start, quat = start_pose(route, terrain, sc.vehicle.length_m, sc.vehicle.width_m)
    vehicle = vehicle_body(b, sc.vehicle, start, float(route.yaw[0]), quat)
    change_xml, peds = change_bodies(placer, changes) if phase == "repeat" else ([], [])
    static = [ground.geom, *objects, *walls, *buildings, *trees_rocks_poles]
    xml = document(sc, ground.assets, static, vehicle, change_xml)
    model, data = _compile(xml, ground.hfield)
    movers = _pedestrians(model, peds, terrain, route)
    info = WorldInfo(labels=_geom_labels(model, b.labels), instances=b.instances, movers=movers)
    world = World(model, data, info, route, Vehicle(model, data, sc.vehicle), terrain, sc,
                  phase, xml)
    set_mocap_poses(world, 0.0)  # mocap bodies start at their t=0 pose
    mujoco.mj_forward(model, data)
    return world


def start_pose(route: Route, terrain: Terrain, length_m: float, width_m: float
               ) -> tuple[np.ndarray, tuple[float, float, float, float] | None]:
    """The vehicle's start: position (3,) [m] and orientation (w, x, y, z), None when level.

    At the route's first point, heading along the route, 1 cm above the terrain. On a slope
    the vehicle stands on the terrain's tangent plane there (its z axis the terrain normal), and
    is lifted by whatever of the terrain's curvature under its footprint rises above that
    plane: a level body spawned on a side slope of 20 deg would have its uphill wheels 0.2 m in
    the ground, and the contact solver would throw it over.
    """
    x, y = route.xy[0]
    yaw = float(route.yaw[0])
    z = float(terrain.height(x, y))
    e = 0.05
    gx = float(terrain.height(x + e, y) - terrain.height(x - e, y)) / (2 * e)
    gy = float(terrain.height(x, y + e) - terrain.height(x, y - e)) / (2 * e)
    n = np.array([-gx, -gy, 1.0]) / np.sqrt(gx * gx + gy * gy + 1.0)
    c, s = np.cos(yaw), np.sin(yaw)  # forward: the route's heading, tilted into the plane
    ax = np.array([c, s, -(n[0] * c + n[1] * s) / n[2]])
    ax /= np.linalg.norm(ax)
    R = np.column_stack([ax, np.cross(n, ax), n])
    base = np.array([x, y, z])
    corners = np.array([[sx * length_m / 2, sy * width_m / 2, 0.0]
                        for sx in (-1, 0, 1) for sy in (-1, 0, 1)]) @ R.T + base
    lift = max(0.0, float(np.max(terrain.height(corners[:, 0], corners[:, 1]) - corners[:, 2])))
    if gx == 0.0 and gy == 0.0:  # level there: the heading alone (flat ground: as ever)
        return np.array([x, y, z + 0.01 + lift]), None
    pos = base + np.array([0.0, 0.0, (0.01 + lift) / n[2]])  # over the route's first point
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, R.reshape(-1))
    return pos, (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def _compile(xml: str, hfield: np.ndarray | None) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """MjModel (heightfield samples copied in) and MjData after ``mj_forward``."""
    try:
        model = mujoco.MjModel.from_xml_string(xml)
    except ValueError as exc:  # an invalid size etc. that validation did not catch
        raise WorldBuildError(f"MuJoCo rejected the generated model: {exc}") from None
    if hfield is not None:
        model.hfield_data[:] = hfield.ravel().astype(np.float32)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


def _geom_labels(model: mujoco.MjModel, labels: list[GeomLabel]) -> GeomLabels:
    """Per-geom-id ground truth from the labels recorded while writing the MJCF."""
    out = GeomLabels.empty(model.ngeom)
    for lab in labels:
        gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, lab.name)
        out.instance[gid] = lab.instance
        out.cls[gid] = CLASS_ID[lab.cls]
        out.changed[gid] = lab.changed
        out.reflectivity[gid] = RETROREFLECTIVE if lab.retro else REFLECTIVITY[lab.cls]
        out.lidar_visible[gid] = lab.visible
        out.moving[gid] = lab.moving
    return out


def _pedestrians(model: mujoco.MjModel, specs: list[PedestrianSpec],
                 terrain: Terrain, route: Route) -> list[Pedestrian]:
    """The kinematic movers: each pedestrian's walk, mocap body, geoms and trigger.

    A route-relative walk (``route_waypoints``) is converted to world xy on the smoothed route.
    """
    movers = []
    for spec in specs:
        c, xy = spec.placed.config, spec.placed.xy
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, spec.body)
        triggered = c.trigger_distance_m is not None or c.trigger_s_m is not None
        start = None if triggered else c.start_time_s + c.dwell_s
        if c.route_waypoints:
            sq = np.asarray(c.route_waypoints, dtype=np.float64)
            points = route.point_at(sq[:, 0], sq[:, 1])
        else:
            points = np.vstack([xy, xy + np.asarray(c.waypoints, np.float64).reshape(-1, 2)])
        if c.leg_speeds_mps or c.waypoint_dwell_s or c.dwell_s or triggered:
            walk = PedestrianPath(points, c.speed_mps, start, c.loop, terrain.height,
                                  leg_speeds_mps=c.leg_speeds_mps or None,
                                  waypoint_dwell_s=c.waypoint_dwell_s or None)
        else:  # the original constant-speed walk
            walk = PedestrianPath.from_relative(xy, c.waypoints, c.speed_mps, c.start_time_s,
                                                c.loop, terrain.height)
        gids = np.flatnonzero(model.geom_bodyid == bid)
        movers.append(Pedestrian(walk, bid, int(model.body_mocapid[bid]), gids, spec.instance,
                                 trigger_distance_m=c.trigger_distance_m,
                                 trigger_s_m=c.trigger_s_m, dwell_s=c.dwell_s))
    return movers


def set_mocap_poses(world: World, t: float) -> None:
    """Move every mover's mocap body to its pose at sim time ``t`` [s].

    Called before every physics step: a mover's quaternion is kept while its rotation is
    unchanged (a walker on a straight leg, or standing), and computed anew when it turns.
    """
    for m in world.info.movers:
        T = m.pose_at(np.array([t]))[0]
        world.data.mocap_pos[m.mocap_id] = T[:3, 3]  # type: ignore[attr-defined]
        R = T[:3, :3].ravel()
        key = R.tobytes()  # bit for bit: a rotation differing in a zero's sign is another one
        last = _LAST_QUAT.get(m)
        if last is None or last[0] != key:
            q = np.zeros(4)
            mujoco.mju_mat2Quat(q, R)
            last = _LAST_QUAT[m] = (key, q)
        world.data.mocap_quat[m.mocap_id] = last[1]  # type: ignore[attr-defined]


# mover -> (its last rotation's bytes, that rotation's quaternion); dropped with the mover
_LAST_QUAT: weakref.WeakKeyDictionary[Any, tuple[bytes, np.ndarray]] = \
    weakref.WeakKeyDictionary()


__all__ = ["World", "Terrain", "build_world", "set_mocap_poses", "WorldBuildError",
           "VEHICLE_INSTANCE", "HeightFn", "Phase"]
