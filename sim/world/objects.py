"""Objects on the terrain: placement, explicit objects, walls, buildings, changes.

Objects are placed by world position or along the route; changes (repeat only) are static
objects or mocap pedestrians.

Object yaw: ``yaw_deg`` is a world yaw for objects placed by ``position`` and relative to the
route heading for objects placed by ``along`` (a sign with yaw 180 faces an approaching vehicle).

Shapes (:func:`shape`): a uniform ``scale`` multiplies every part; a per-axis scale (or a
``size_m`` bounding box, turned into one by :func:`scale_vector`) stretches part centres and
sizes along the object's x, y, z: boxes and ellipsoids exactly, a sphere becomes an ellipsoid,
cylinders and capsules take their radius from x (the types made of them need sx = sy,
:data:`~sim.world.constants.ROUND_TYPES`) and keep their end faces at the stretched height.
``roll_deg`` / ``pitch_deg`` then tilt the object about its x / y axis, and the tilted object is
moved so that its bounding box is centred on the placement and rests on the ground.

Removed teach objects (``[[removals]]``, ``[[moves]]``) stay in the repeat world as geoms the
LiDAR does not see and nothing touches, so that the teach world's geoms and instances remain a
prefix of the repeat world's with the same ids; their instances are marked ``removed``. A change
lower than the vehicle's ground clearance (minus a margin) is ``drivable``: it has no contacts.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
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


def _part_rotation(p: C.Part) -> np.ndarray:
    """(3,3) rotation of a part in the object frame."""
    q = np.zeros(4)
    if p.quat is not None:
        q[:] = p.quat
    else:
        mujoco.mju_euler2Quat(q, np.asarray(p.euler, dtype=np.float64), "xyz")
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, q)
    return m.reshape(3, 3)


def _half_extents(p: C.Part) -> np.ndarray:
    """(3,) half-extents of a part's own bounding box [m], in the part frame."""
    if p.kind in ("box", "ellipsoid"):
        return np.asarray(p.size[:3], dtype=np.float64)
    if p.kind == "sphere":
        return np.full(3, float(p.size[0]))
    if p.kind == "cylinder":
        return np.array([p.size[0], p.size[0], p.size[1]], dtype=np.float64)
    if p.kind == "capsule":
        return np.array([p.size[0], p.size[0], p.size[1] + p.size[0]], dtype=np.float64)
    raise WorldBuildError(f"no bounding box for a {p.kind!r} part")


def parts_bbox(parts: Sequence[C.Part]) -> tuple[np.ndarray, np.ndarray]:
    """(lo (3,), hi (3,)) axis-aligned bounding box of parts in the object frame [m]."""
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for p in parts:
        half = np.abs(_part_rotation(p)) @ _half_extents(p)
        lo = np.minimum(lo, np.asarray(p.pos) - half)
        hi = np.maximum(hi, np.asarray(p.pos) + half)
    return lo, hi


def base_size(parts: Sequence[C.Part]) -> np.ndarray:
    """(3,) bounding-box size of an unscaled object [m]: x, y extents and the top above ground."""
    lo, hi = parts_bbox(parts)
    return np.array([hi[0] - lo[0], hi[1] - lo[1], hi[2]])


def scale_vector(kind: str, parts: Sequence[C.Part], scale: float | Sequence[float],
                 size_m: Sequence[float] | None = None) -> np.ndarray:
    """(3,) per-axis scale of an object from its ``scale`` or its ``size_m`` bounding box."""
    if size_m is not None:
        S = np.asarray(size_m, dtype=np.float64) / base_size(parts)
    elif isinstance(scale, (int, float)):
        S = np.full(3, float(scale))
    else:
        S = np.asarray(scale, dtype=np.float64).reshape(3)
    if kind in C.ROUND_TYPES and abs(S[0] - S[1]) > 1e-9 * max(S[0], S[1]):
        raise WorldBuildError(f"a {kind} is round: its x and y sizes must agree, got scale "
                              f"{np.round(S, 4).tolist()}")
    return S


def _rotation_quat(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R).ravel())
    return q


def shape(parts: Sequence[C.Part], S: np.ndarray, roll: float = 0.0, pitch: float = 0.0
          ) -> tuple[C.Part, ...]:
    """Parts stretched by ``S`` (3,) along the object axes, then tilted by roll/pitch [rad].

    A tilted object is moved so that its bounding box is centred on the origin in xy and its
    lowest point is on the ground (z = 0). The returned parts are used at scale 1.
    """
    sx, sy, sz = (float(v) for v in S)
    out = []
    for p in parts:
        if np.any(np.asarray(p.euler) != 0.0) or p.quat is not None:
            raise WorldBuildError("a rotated part cannot be stretched per axis")
        if p.kind in ("box", "ellipsoid"):
            kind, size = p.kind, (p.size[0] * sx, p.size[1] * sy, p.size[2] * sz)
        elif p.kind == "sphere":
            kind, size = "ellipsoid", (p.size[0] * sx, p.size[0] * sy, p.size[0] * sz)
        elif p.kind == "cylinder":
            kind, size = "cylinder", (p.size[0] * sx, p.size[1] * sz)
        elif p.kind == "capsule":  # the caps' tips stay at the stretched height
            r = p.size[0] * sx
            kind, size = "capsule", (r, max((p.size[1] + p.size[0]) * sz - r, 0.0))
        else:
            raise WorldBuildError(f"cannot stretch a {p.kind!r} part")
        pos = (p.pos[0] * sx, p.pos[1] * sy, p.pos[2] * sz)
        out.append(C.Part(kind, size, pos, p.retro))
    if roll == 0.0 and pitch == 0.0:
        return tuple(out)
    cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
    R = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]]) @ \
        np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    q = tuple(float(v) for v in _rotation_quat(R))
    tilted = [C.Part(p.kind, p.size, tuple(float(v) for v in R @ np.asarray(p.pos)), p.retro,
                     quat=q) for p in out]  # type: ignore[arg-type]
    lo, hi = parts_bbox(tilted)
    shift = np.array([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])
    return tuple(C.Part(p.kind, p.size, tuple(float(v) for v in np.asarray(p.pos) + shift),
                        p.retro, quat=p.quat) for p in tilted)  # type: ignore[arg-type]


@dataclass(frozen=True)
class ObjectShape:
    """An object's parts and the scale to write them at, with its footprint and height [m]."""

    parts: tuple[C.Part, ...]
    scale: float
    radius_m: float
    height_m: float


def object_shape(kind: str, scale: float | Sequence[float] = 1.0,
                 size_m: Sequence[float] | None = None, roll_deg: float = 0.0,
                 pitch_deg: float = 0.0, rng: np.random.Generator | None = None,
                 size: float | None = None, height: float | None = None) -> ObjectShape:
    """The shape of one object: a uniform, untilted one keeps its parts and scale as they are."""
    parts = object_parts(kind, rng, size, height)
    S = scale_vector(kind, parts, scale, size_m)
    if S[0] == S[1] == S[2] and roll_deg == 0 and pitch_deg == 0:
        s = float(S[0])
        return ObjectShape(parts, s, footprint_radius(kind, s, size),
                           float(parts_bbox(parts)[1][2]) * s)
    shaped = shape(parts, S, float(np.deg2rad(roll_deg)), float(np.deg2rad(pitch_deg)))
    lo, hi = parts_bbox(shaped)
    if roll_deg == 0 and pitch_deg == 0:
        radius = footprint_radius(kind, float(max(S[0], S[1])), size)
    else:
        radius = float(max(hi[0], hi[1]))
    return ObjectShape(shaped, 1.0, radius, float(hi[2]))


@dataclass(frozen=True)
class PlacedChange:
    """A change of the scenario at its world ``xy`` (2,) [m] and ``yaw`` [rad]."""

    config: ChangeConfig
    xy: np.ndarray
    yaw: float
    where: str = ""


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

    #: Ground clearance of the vehicle [m]; changes lower than it minus the margin are
    #: drivable (set by the world builder; None: nothing is drivable).
    clearance_m: float | None = None

    def object(self, kind: str, xy: np.ndarray, yaw: float, scale: float | Sequence[float],
               changed: bool, name: str, size: float | None = None, height: float | None = None,
               rng: np.random.Generator | None = None, size_m: Sequence[float] | None = None,
               roll_deg: float = 0.0, pitch_deg: float = 0.0, removed: bool = False,
               where: str = "") -> list[str]:
        """Geoms of one object standing on the terrain at ``xy`` (world frame).

        ``removed``: a teach object absent from this world (invisible, no contacts).
        """
        try:
            sh = object_shape(kind, scale, size_m, roll_deg, pitch_deg, rng, size, height)
        except WorldBuildError as exc:
            raise ScenarioError(self.path, where or name, str(exc)) from None
        drivable = bool(changed and self.clearance_m is not None
                        and sh.height_m < self.clearance_m - C.DRIVE_OVER_MARGIN_M)
        iid = self.b.new_instance(kind, name, changed, xy, sh.radius_m, height_m=sh.height_m,
                                  removed=removed, drivable=drivable)
        z = float(self.terrain.height(xy[0], xy[1]))
        origin = np.array([xy[0], xy[1], z])
        bits = 0 if removed or drivable else C.BIT_STATIC
        return self.b.parts(sh.parts, f"{'c' if changed else 's'}{iid}", iid, kind, changed,
                            origin, yaw, sh.scale, contype=bits, conaffinity=bits,
                            visible=not removed)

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


def explicit_objects(p: Placer, objects: list[PlacedObject], removed_ids: set[str] | None = None
                     ) -> tuple[list[str], list[np.ndarray]]:
    """Geoms of the scenario's explicit static objects, and their xy (scatter keeps away).

    Objects whose ``id`` is in ``removed_ids`` (the repeat's removals and moves) are written
    invisible and contact-free (see the module docstring).
    """
    geoms, xys = [], []
    removed_ids = removed_ids or set()
    for i, o in enumerate(objects):
        where = f"world.objects[{i}]"
        xy, yaw = p.locate(o.position, o.along, o.yaw_deg, where)
        xys.append(xy)
        geoms += p.object(o.type, xy, yaw, o.scale, False, f"object{i}_{o.type}",
                          size_m=o.size_m, roll_deg=o.roll_deg, pitch_deg=o.pitch_deg,
                          removed=o.id is not None and o.id in removed_ids, where=where)
    return geoms, xys


def locate_changes(p: Placer, changes: Sequence[ChangeConfig | tuple[str, ChangeConfig]]
                   ) -> list[PlacedChange]:
    """Where each change goes (located in both phases: the scatter keeps away from them).

    ``changes``: configs (named ``changes[i]`` in messages) or (field path, config) pairs.
    """
    out = []
    for i, item in enumerate(changes):
        where, c = item if isinstance(item, tuple) else (f"changes[{i}]", item)
        xy, yaw = p.locate(c.position, c.start_along, c.yaw_deg, where)
        out.append(PlacedChange(c, xy, yaw, where))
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
            try:
                sh = object_shape("pedestrian", c.scale, c.size_m)
            except WorldBuildError as exc:
                raise ScenarioError(p.path, pc.where, str(exc)) from None
            iid = p.b.new_instance("pedestrian", name, True, xy, sh.radius_m,
                                   height_m=sh.height_m)
            geoms = p.b.parts(sh.parts, f"c{iid}", iid, "pedestrian", True, np.zeros(3),
                              0.0, sh.scale, world_frame=False, contype=C.BIT_PEDESTRIAN,
                              conaffinity=0, moving=True)
            z = float(p.terrain.height(xy[0], xy[1]))
            xml += [f'<body name="{name}" mocap="true" pos="{vec((*xy, z))}">', *geoms,
                    "</body>"]
            peds.append(PedestrianSpec(iid, name, pc))
        else:
            geoms = p.object(c.type, xy, pc.yaw, c.scale, True, name, size_m=c.size_m,
                             roll_deg=c.roll_deg, pitch_deg=c.pitch_deg, where=pc.where)
            xml += [f'<body name="{name}">', *geoms, "</body>"]
    return xml, peds
