"""Objects on the terrain: placement, explicit objects, walls, buildings, changes.

Objects are placed by world position or along the route; changes (repeat only) are static
objects or mocap pedestrians.

Object yaw: ``yaw_deg`` is a world yaw for objects placed by ``position`` and relative to the
route heading for objects placed by ``along`` (a sign with yaw 180 faces an approaching vehicle).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.config import (
    BuildingConfig,
    ChangeConfig,
    PlacedObject,
    ScenarioError,
    WallConfig,
)
from sim.world import constants as C
from sim.world.mjcf import GeomLabel, MjcfBuilder, WorldBuildError, vec, yaw_quat
from sim.world.route import Route, RouteError
from sim.world.terrain import Terrain


def object_parts(kind: str, rng: np.random.Generator | None = None, size: float | None = None,
                 height: float | None = None) -> tuple[C.Part, ...]:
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


def footprint_radius(kind: str, scale: float, size: float | None = None) -> float:
    """Footprint radius [m] of an object (for metrics, plots and clearance)."""
    return (size if size is not None else C.OBJECT_RADIUS_M.get(kind, 0.5)) * scale


@dataclass(frozen=True)
class PlacedChange:
    """A change of the scenario at its world ``xy`` (2,) [m] and ``yaw`` [rad]."""

    config: ChangeConfig
    xy: np.ndarray
    yaw: float


@dataclass(frozen=True)
class PedestrianSpec:
    """A pedestrian change written into the MJCF: its instance id and mocap body name."""

    instance: int
    body: str
    placed: PlacedChange


class Placer:
    """Writes objects onto the terrain of one world (``extent_m`` (2,) [m], centred on 0).

    ``path`` names the scenario file in :class:`~sim.config.ScenarioError` messages.
    """

    def __init__(self, b: MjcfBuilder, terrain: Terrain, route: Route,
                 extent_m: tuple[float, float], path: str) -> None:
        self.b, self.terrain, self.route, self.path = b, terrain, route, path
        self.extent_m = extent_m
        self.half = np.asarray(extent_m) / 2

    def locate(self, position: tuple[float, float] | None, along: tuple[float, float] | None,
               yaw_deg: float, where: str) -> tuple[np.ndarray, float]:
        """World xy (2,) and yaw [rad] of an object placed by position or along=(s, q)."""
        if position is not None:
            xy, yaw = np.asarray(position, dtype=np.float64), float(np.deg2rad(yaw_deg))
        else:
            assert along is not None
            try:
                xy = self.route.point_at(along[0], along[1])
                heading = float(self.route.heading_at(along[0]))
            except RouteError as exc:
                raise ScenarioError(self.path, f"{where}.along", str(exc)) from None
            yaw = heading + np.deg2rad(yaw_deg)
        if np.any(np.abs(xy) > self.half):
            raise ScenarioError(self.path, where, f"position {np.round(xy, 2).tolist()} is "
                                f"outside the world extent {list(self.extent_m)}")
        return xy, yaw

    def object(self, kind: str, xy: np.ndarray, yaw: float, scale: float, changed: bool,
               name: str, size: float | None = None, height: float | None = None,
               rng: np.random.Generator | None = None) -> list[str]:
        """Geoms of one object standing on the terrain at ``xy`` (world frame)."""
        parts = object_parts(kind, rng, size, height)
        iid = self.b.new_instance(kind, name, changed, xy, footprint_radius(kind, scale, size))
        z = float(self.terrain.height(xy[0], xy[1]))
        origin = np.array([xy[0], xy[1], z])
        return self.b.parts(parts, f"{'c' if changed else 's'}{iid}", iid, kind, changed,
                            origin, yaw, scale)

    def wall(self, i: int, w: WallConfig) -> str:
        """A wall box from ``w.start`` to ``w.end`` standing on the terrain at its middle."""
        a, e = np.asarray(w.start), np.asarray(w.end)
        length = float(np.linalg.norm(e - a))
        if length < 1e-6:
            raise ScenarioError(self.path, f"world.walls[{i}]", "start and end coincide")
        mid = (a + e) / 2
        iid = self.b.new_instance("wall", f"wall{i}", False, mid, length / 2)
        yaw = float(np.arctan2(*(e - a)[::-1]))
        z = float(self.terrain.height(mid[0], mid[1]))
        return self.b.geom(GeomLabel(f"s{iid}_0", iid, "wall", False), "box",
                           (length / 2, w.thickness_m / 2, w.height_m / 2),
                           np.array([mid[0], mid[1], z + w.height_m / 2]), yaw_quat(yaw))

    def building(self, i: int, bl: BuildingConfig) -> str:
        """A box building standing on the terrain at its centre."""
        c = np.asarray(bl.center)
        iid = self.b.new_instance("building", f"building{i}", False, c,
                                  float(np.hypot(bl.size_m[0], bl.size_m[1]) / 2))
        z = float(self.terrain.height(c[0], c[1]))
        return self.b.geom(GeomLabel(f"s{iid}_0", iid, "building", False), "box",
                           tuple(s / 2 for s in bl.size_m),
                           np.array([c[0], c[1], z + bl.size_m[2] / 2]),
                           yaw_quat(np.deg2rad(bl.yaw_deg)))


def explicit_objects(p: Placer, objects: list[PlacedObject]) -> tuple[list[str], list[np.ndarray]]:
    """Geoms of the scenario's explicit static objects, and their xy (scatter keeps away)."""
    geoms, xys = [], []
    for i, o in enumerate(objects):
        xy, yaw = p.locate(o.position, o.along, o.yaw_deg, f"world.objects[{i}]")
        xys.append(xy)
        geoms += p.object(o.type, xy, yaw, o.scale, False, f"object{i}_{o.type}")
    return geoms, xys


def locate_changes(p: Placer, changes: list[ChangeConfig]) -> list[PlacedChange]:
    """Where each change goes (located in both phases: the scatter keeps away from them)."""
    out = []
    for i, c in enumerate(changes):
        xy, yaw = p.locate(c.position, c.along, c.yaw_deg, f"changes[{i}]")
        out.append(PlacedChange(c, xy, yaw))
    return out


def change_bodies(p: Placer, changes: list[PlacedChange]
                  ) -> tuple[list[str], list[PedestrianSpec]]:
    """One ``<body>`` per change; pedestrians are mocap bodies with geoms in the body frame."""
    xml: list[str] = []
    peds: list[PedestrianSpec] = []
    for i, pc in enumerate(changes):
        c, xy = pc.config, pc.xy
        name = f"change{i}_{c.type}"
        if c.type == "pedestrian":
            iid = p.b.new_instance("pedestrian", name, True, xy,
                                   footprint_radius("pedestrian", c.scale))
            geoms = p.b.parts(C.HUMAN_PARTS, f"c{iid}", iid, "pedestrian", True, np.zeros(3),
                              0.0, c.scale, world_frame=False, contype=C.BIT_PEDESTRIAN,
                              conaffinity=0, moving=True)
            z = float(p.terrain.height(xy[0], xy[1]))
            xml += [f'<body name="{name}" mocap="true" pos="{vec((*xy, z))}">', *geoms,
                    "</body>"]
            peds.append(PedestrianSpec(iid, name, pc))
        else:
            geoms = p.object(c.type, xy, pc.yaw, c.scale, True, name)
            xml += [f'<body name="{name}">', *geoms, "</body>"]
    return xml, peds
