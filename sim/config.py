"""Scenario files: typed, validated configuration sections loaded from one TOML file.

One pydantic model per section (world, route, vehicle, lidar, teach, changes, perception,
localization, planner, repeat, criteria) under a root :class:`Scenario`. Every model forbids
unknown fields and uses strict types (``true`` is not a number, ``"3"`` is not a number), so a
typo is an error that names the field, not a silently ignored setting. Every size and count has
a physical bound, stated in the field's description (``lasersam check --explain`` prints them).
Units: metres, seconds, radians unless a field name says ``_deg``.

Loading (:func:`load_scenario`) runs in three stages, each reporting one :class:`ScenarioError`
that names the field as written in TOML (``changes[2].waypoints[1]``) and a plain reason:
reading (size, encoding, BOM, TOML syntax), field validation (types and bounds, per section;
messages from :mod:`sim.config_errors`), and whole-scenario checks (memory budgets and semantic
checks such as "a building on the route", in :mod:`sim.config_checks`).
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import sys
from pathlib import Path
from typing import Annotated, Any, Literal, get_args

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    PlainValidator,
    Strict,
    ValidationError,
    model_validator,
)

from lasersam.config import CameraConfig, GeometricConfig, LaserSAMConfig
from planner.config import PlannerConfig
from sim.config_errors import FieldProblem, ScenarioError, show_value

__all__ = ["FieldProblem", "ScenarioError", "Scenario", "load_scenario", "parse_scenario",
           "read_scenario_text", "show_value"]

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

#: Scenario files larger than this are refused before parsing [bytes].
MAX_FILE_BYTES = 1 << 20
#: Every world coordinate lies within +-this [m] (the world extent is at most 2 km).
COORD_MAX_M = 10_000.0
#: A safe run-folder name: the run writes to ``runs/<name>/``.
NAME_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")


def _ordered(v: tuple[float, float]) -> tuple[float, float]:
    if v[0] > v[1]:
        raise ValueError(f"expected [min, max] with min <= max, got {list(v)}")
    return v


Extent = Annotated[float, Field(ge=5, le=2000)]
Footprint = Annotated[float, Field(gt=0, le=2000)]
Storeys = Annotated[float, Field(gt=0, le=200)]
TrunkRadius = Annotated[float, Field(gt=0, le=2)]
TreeHeight = Annotated[float, Field(gt=0, le=60)]
ScatterSize = Annotated[float, Field(gt=0, le=10)]
# TOML has no tuples: these accept a list (Strict(False)), their items stay strict
TrunkRadiusRange = Annotated[tuple[TrunkRadius, TrunkRadius], Strict(False),
                             AfterValidator(_ordered)]
TreeHeightRange = Annotated[tuple[TreeHeight, TreeHeight], Strict(False),
                            AfterValidator(_ordered)]
ScatterSizeRange = Annotated[tuple[ScatterSize, ScatterSize], Strict(False),
                             AfterValidator(_ordered)]

Coord = Annotated[float, Field(ge=-COORD_MAX_M, le=COORD_MAX_M)]
Vec2 = Annotated[tuple[Coord, Coord], Strict(False)]
YawDeg = Annotated[float, Field(ge=-360.0, le=360.0)]
Scale = Annotated[float, Field(gt=0.0, le=10.0)]
#: Bounds of every object dimension (bounding box, after scaling) [m]: a check states them.
SIZE_MIN_M, SIZE_MAX_M = 0.05, 20.0
SizeAxis = Annotated[float, Field(ge=SIZE_MIN_M, le=SIZE_MAX_M)]
Size3 = Annotated[tuple[SizeAxis, SizeAxis, SizeAxis], Strict(False)]
TiltDeg = Annotated[float, Field(ge=-180.0, le=180.0)]
OBJECT_ID_PATTERN = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


def _scale(v: object) -> float | tuple[float, float, float]:
    """A uniform factor, or per-axis [sx, sy, sz]: each a number in (0, 10]."""
    def one(x: object) -> float:
        if isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) \
                and 0 < x <= 10:
            return float(x)
        raise ValueError(f"a scale factor must be a number in (0, 10], got {show_value(x)}")
    if isinstance(v, (list, tuple)):
        if len(v) != 3:
            raise ValueError(f"a per-axis scale is [sx, sy, sz], got {len(v)} values")
        return (one(v[0]), one(v[1]), one(v[2]))
    if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 10:
        raise ValueError(f"must be at most 10, got {show_value(v)}")
    return one(v)


ScaleSpec = Annotated[float | tuple[float, float, float], PlainValidator(_scale)]


def _object_id(v: str) -> str:
    if not OBJECT_ID_PATTERN.match(v):
        raise ValueError(f"must be 1-64 letters, digits, '_' or '-', got {show_value(v)}")
    return v


ObjectId = Annotated[str, AfterValidator(_object_id)]
SHAPE_DOC = {
    "scale": "size factor: a number in (0, 10], or per axis [sx, sy, sz] (object frame: x "
             "forward, y left, z up); round types (cylinders, capsules) need sx = sy",
    "size_m": "bounding box [x, y, z] [m], each 0.05-20 (instead of scale): the type's shape "
              "stretched to it",
    "roll_deg": "[deg], -180-180, about the object's x axis (a tipped-over cone: 90); a "
                "tilted object rests its bounding box on the ground",
    "pitch_deg": "[deg], -180-180, about the object's y axis",
}


def _shape_ok(item: PlacedObject | ChangeConfig) -> None:
    if item.size_m is not None and item.scale != 1.0:
        raise FieldProblem("size_m", "give either 'size_m' or 'scale', not both")


def _f(default: Any, description: str, **bounds: Any) -> Any:
    return Field(default, description=description, **bounds)


class Section(BaseModel):
    """Base of every section: unknown fields, NaN/inf and loose types are errors."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)


# --------------------------------------------------------------------------- world
class TerrainConfig(Section):
    """Ground surface: a plane, or a rolling heightfield sum-of-sines with a seeded phase."""

    kind: Literal["flat", "rolling"] = _f("flat", "plane, or a seeded rolling heightfield")
    amplitude_m: float = _f(0.0, "rolling: peak height |z| [m], 0-20", ge=0, le=20)
    wavelength_m: float = _f(20.0, "rolling: main wavelength [m], 1-1000", ge=1, le=1000)
    resolution_m: float = _f(0.5, "rolling: heightfield cell [m], 0.05-10; "
                                           "cells within the heightfield budget", ge=0.05, le=10)


class ForestConfig(Section):
    """Procedural trees (trunk + crown) scattered by a seeded Poisson process."""

    density_per_100m2: float = _f(0.0, "trees per 100 m^2, 0-50; total scatter within "
                                              "the scatter budget", ge=0, le=50)
    keep_out_m: float = _f(3.5, "no trunk this close to the route centreline [m]", ge=0, le=100)
    trunk_radius_m: TrunkRadiusRange = _f((0.1, 0.3), "[min, max] trunk radius [m], each in (0, 2]")
    height_m: TreeHeightRange = _f((4.0, 12.0), "[min, max] tree height [m], each in (0, 60]")


class ScatterConfig(Section):
    """A count of procedurally placed objects of one kind (rocks, poles)."""

    count: Annotated[int, Field(ge=0, le=5000)] = _f(0, "number of candidates, 0-5000")
    size_m: ScatterSizeRange = _f((0.3, 1.0), "[min, max] radius [m], each in (0, 10]")
    keep_out_m: float = _f(3.0, "none this close to the route centreline [m]", ge=0, le=100)


class WallConfig(Section):
    """A straight wall segment from ``start`` to ``end`` (world xy)."""

    start: Vec2 = Field(description="world xy [m]")
    end: Vec2 = Field(description="world xy [m], not equal to start")
    height_m: float = _f(2.5, "[m], (0, 50]", gt=0, le=50)
    thickness_m: float = _f(0.3, "[m], (0, 10]", gt=0, le=10)

    @model_validator(mode="after")
    def _length(self) -> WallConfig:
        if math.dist(self.start, self.end) < 1e-6:
            raise FieldProblem("end", "a wall's start and end coincide")
        return self


class BuildingConfig(Section):
    """A box building: centre (world xy), size (x, y, z), yaw."""

    center: Vec2 = Field(description="world xy [m], inside the world")
    size_m: Annotated[tuple[Footprint, Footprint, Storeys], Strict(False)] = Field(
        description="(x, y, z) size [m]: x, y in (0, 2000], z in (0, 200]")
    yaw_deg: YawDeg = _f(0.0, "[deg], -360-360")


ObjectType = Literal["cone", "mannequin", "sign", "box", "pole", "rock", "tree", "barrel"]


class PlacedObject(Section):
    """An explicit object. Place it by world ``position`` or by ``along`` = (s, q) on the route."""

    type: ObjectType = Field(description="object kind")
    position: Vec2 | None = _f(None, "world xy [m] (or give along)")
    along: Vec2 | None = _f(None, "(arc length s [m], lateral offset q [m], left positive)")
    yaw_deg: YawDeg = _f(0.0, "[deg]; world yaw with position, route-relative with along")
    scale: ScaleSpec = _f(1.0, SHAPE_DOC["scale"])
    size_m: Size3 | None = _f(None, SHAPE_DOC["size_m"])
    roll_deg: TiltDeg = _f(0.0, SHAPE_DOC["roll_deg"])
    pitch_deg: TiltDeg = _f(0.0, SHAPE_DOC["pitch_deg"])
    id: ObjectId | None = _f(None, "a name for [[removals]] / [[moves]]: 1-64 of A-Z a-z 0-9 _ -, "
                                   "unique")

    @model_validator(mode="after")
    def _one_placement(self) -> PlacedObject:
        if (self.position is None) == (self.along is None):
            raise ValueError("give exactly one of 'position' or 'along'")
        _shape_ok(self)
        return self


class WorldConfig(Section):
    """The unchanged (teach) world."""

    extent_m: Annotated[tuple[Extent, Extent], Strict(False)] = _f(
        (100.0, 100.0), "x, y size [m], centred on 0, each 5-2000")
    time_of_day: Literal["day", "night"] = _f("day", "lighting of the teach (and repeat)")
    terrain: TerrainConfig = TerrainConfig()
    forest: ForestConfig = ForestConfig()
    rocks: ScatterConfig = ScatterConfig()
    poles: ScatterConfig = ScatterConfig(size_m=(0.1, 0.15))
    walls: list[WallConfig] = _f([], "at most 1000", max_length=1000)
    buildings: list[BuildingConfig] = _f([], "at most 1000; never on the route", max_length=1000)
    objects: list[PlacedObject] = _f([], "at most 2000; never on the route", max_length=2000)


class WeatherConfig(Section):
    """Precipitation clutter in the repeat: spurious near-range returns (sim.sensors.weather).

    Snow: ``returns_per_scan`` flakes per scan, ranges uniform up to ``max_range_m``, the
    reflectivity of ``clutter``. Rain: droplets, ranges concentrated near the sensor (a truncated
    exponential), intensity ``(droplet / flake diameter)^2`` of a flake's. Give the amount as a
    fixed ``returns_per_scan`` or as ``returns_per_s`` (a Poisson count per scan with mean
    ``returns_per_s / lidar.rate_hz``), not both.
    """

    kind: Literal["clear", "snow", "rain"] = _f("clear", "precipitation: snow (flakes) or rain "
                                                         "(droplets: weaker, nearer returns)")
    returns_per_scan: Annotated[int, Field(ge=0, le=100_000)] = _f(
        0, "clutter points per scan, 0-100000 (or give returns_per_s)")
    returns_per_s: float | None = _f(
        None, "clutter returns per second, 0-1000000: each scan draws a Poisson count of mean "
              "returns_per_s / lidar.rate_hz (unset: returns_per_scan)", ge=0, le=1_000_000)
    max_range_m: float = _f(6.0, "clutter range [m], (0, 50]", gt=0, le=50)

    @model_validator(mode="after")
    def _one_amount(self) -> WeatherConfig:
        if self.returns_per_s is not None and self.returns_per_scan:
            raise FieldProblem("returns_per_s", "give either returns_per_scan or returns_per_s, "
                                                "not both")
        return self


# --------------------------------------------------------------------------- route
class RouteConfig(Section):
    """Taught route: waypoints in world xy, smoothed and resampled at ``spacing_m``."""

    waypoints: list[Vec2] = Field(min_length=2, max_length=1000,
                                  description="2-1000 world xy [m], inside the world")
    spacing_m: float = _f(0.25, "resampling step [m], 0.05-5; samples within the "
                                         "route budget", ge=0.05, le=5)
    smoothing_radius_m: float = _f(3.0, "corner rounding radius [m], 0-100", ge=0, le=100)

    @model_validator(mode="after")
    def _distinct(self) -> RouteConfig:
        for i, (a, b) in enumerate(zip(self.waypoints[:-1], self.waypoints[1:], strict=True)):
            if math.dist(a, b) < 1e-6:
                raise FieldProblem(f"waypoints[{i + 1}]", f"repeats the waypoint before it "
                                                          f"{list(a)}")
        return self


# --------------------------------------------------------------------------- vehicle
class VehicleConfig(Section):
    """Warthog-like skid-steer vehicle. The wheels (0.28 m wide) sit at +-track/2."""

    length_m: float = _f(1.52, "[m], 0.3-10", ge=0.3, le=10)
    width_m: float = _f(1.38, "[m], 0.4-10; at least track_width_m + 0.28 m wheel", ge=0.4, le=10)
    height_m: float = _f(0.83, "[m], 0.5-5 (the chassis starts 0.25 m above ground)", ge=0.5, le=5)
    mass_kg: float = _f(280.0, "[kg], 50-20000 (the four wheels weigh 40 kg)", ge=50, le=20_000)
    wheel_radius_m: float = _f(0.3, "[m], 0.05-2", ge=0.05, le=2)
    track_width_m: float = _f(1.1, "wheel centre to centre [m], (0, 10]; more than the 0.28 m "
                                   "wheel + 0.05 m", gt=0, le=10)
    wheelbase_m: float = _f(1.0, "[m], 0.1-10; at least 2 wheel radii", ge=0.1, le=10)
    wheel_torque_limit_nm: float = _f(
        250.0, "[N m], (0, 10000]; the default (250) is what the [planner] yaw_rate_ratio and "
               "max_omega_radps defaults were measured with", gt=0, le=10_000)
    lidar_mount_z_m: float = _f(0.843, "[m], (0, 10]; above the chassis top", gt=0, le=10)
    struts: bool = _f(True, "LiDAR mast struts that block part of the view, as on the robot")


# --------------------------------------------------------------------------- lidar
class LidarConfig(Section):
    """OS1-128-like spinning LiDAR. Elevations are spread uniformly between min and max."""

    beams: Annotated[int, Field(ge=1, le=512)] = _f(128, "rows, 1-512")
    columns: Annotated[int, Field(ge=8, le=4096)] = _f(1024, "columns per turn, 8-4096; "
                                                             "beams x columns within budget")
    rate_hz: float = _f(10.0, "scan rate [Hz], (0, 50]", gt=0, le=50)
    elevation_min_deg: float = _f(-22.5, "[deg], -90-90, below elevation_max_deg", ge=-90, le=90)
    elevation_max_deg: float = _f(22.5, "[deg], -90-90", ge=-90, le=90)
    min_range_m: float = _f(0.8, "[m], 0-10, below max_range_m", ge=0, le=10)
    max_range_m: float = _f(120.0, "[m], (0, 1000]", gt=0, le=1000)
    range_noise_std_m: float = _f(0.02, "[m], 0-1", ge=0, le=1)
    dropout_intensity: float = _f(2.0, "returns weaker than this drop out "
                                               "(probabilistically)", ge=0, le=1e6)
    intensity_scale: float = _f(1000.0, "reflectivity to intensity factor", gt=0, le=1e6)
    intensity_max: float = _f(4095.0, "intensity saturation", gt=0, le=1e6)
    backend: Literal["embree", "mujoco"] = _f("embree", "ray engine")

    @model_validator(mode="after")
    def _fov(self) -> LidarConfig:
        if not self.elevation_min_deg < self.elevation_max_deg:
            raise FieldProblem("elevation_min_deg", "must be below elevation_max_deg")
        if self.min_range_m >= self.max_range_m:
            raise FieldProblem("min_range_m", "must be below max_range_m")
        return self


# --------------------------------------------------------------------------- changes
ChangeType = Literal["cone", "mannequin", "sign", "pedestrian", "box", "barrel"]
WALK_FIELDS = ("waypoints", "speed_mps", "start_time_s", "loop", "route_waypoints",
               "trigger_distance_m", "trigger_s_m", "dwell_s", "leg_speeds_mps",
               "waypoint_dwell_s")


class ChangeConfig(Section):
    """An object present only in the repeat. Pedestrians walk ``waypoints`` at ``speed_mps``.

    A pedestrian's walk is either ``waypoints`` (offsets from its position) or
    ``route_waypoints`` ((s, q) route points; the first is where it stands, no position or
    along). It starts at ``start_time_s``, or when its trigger first holds (the robot's true
    pose, checked by the world at the tracker rate), then stands ``dwell_s`` before walking.
    """

    type: ChangeType = Field(description="object kind")
    position: Vec2 | None = _f(None, "world xy [m] (or give along)")
    along: Vec2 | None = _f(None, "(s, q) on the route [m]")
    yaw_deg: YawDeg = _f(0.0, "[deg]; world yaw with position, route-relative with along")
    scale: ScaleSpec = _f(1.0, SHAPE_DOC["scale"])
    size_m: Size3 | None = _f(None, SHAPE_DOC["size_m"] + "; a change lower than the vehicle's "
                                    "ground clearance (chassis bottom, 0.25 m) minus 0.05 m is "
                                    "drivable: no change to avoid, no contacts")
    roll_deg: TiltDeg = _f(0.0, SHAPE_DOC["roll_deg"] + "; not on pedestrians")
    pitch_deg: TiltDeg = _f(0.0, SHAPE_DOC["pitch_deg"] + "; not on pedestrians")
    jitter_m: float = _f(0.0, "each episode (run, sweep, gym reset) moves the placement "
                              "uniformly within this disc [m], 0-10, drawn from the episode "
                              "seed (--no-jitter: as written)", ge=0, le=10)
    waypoints: list[Vec2] = _f([], "pedestrians only: 1-1000 xy offsets from the start [m]; "
                                   "the walk stays inside the world", max_length=1000)
    route_waypoints: list[Vec2] = _f(
        [], "pedestrians only, instead of position/along + waypoints: 2-1000 (s [m] along "
            "the taught route, q [m] lateral, left positive); the first is the start",
        max_length=1000)
    speed_mps: float = _f(1.2, "pedestrians only: walking speed [m/s], (0, 10]", ge=0, le=10)
    leg_speeds_mps: list[Annotated[float, Field(gt=0, le=10)]] = _f(
        [], "pedestrians only: one speed per leg [m/s], each (0, 10] (instead of speed_mps; "
            "loop = \"stop\")", max_length=1000)
    start_time_s: float = _f(0.0, "pedestrians only: start of the walk [s]", ge=0, le=36_000)
    trigger_distance_m: float | None = _f(
        None, "pedestrians only: start when the robot is within this of the start [m], "
              "(0, 1000] (instead of start_time_s)", gt=0, le=1000)
    trigger_s_m: float | None = _f(
        None, "pedestrians only: start when the robot's arc length passes this [m], within "
              "the route", ge=0, le=COORD_MAX_M)
    dwell_s: float = _f(0.0, "pedestrians only: stand this long after the start or trigger "
                             "before walking [s], 0-3600", ge=0, le=3600)
    waypoint_dwell_s: list[Annotated[float, Field(ge=0, le=3600)]] = _f(
        [], "pedestrians only: a pause at each waypoint after the start [s], one per waypoint, "
            "each 0-3600 (loop = \"stop\")", max_length=1000)
    loop: Literal["stop", "pingpong", "loop"] = _f("stop", "pedestrians only: at the end")

    @property
    def start_along(self) -> tuple[float, float] | None:
        """The (s, q) placement: ``along``, or a route-relative walk's first point."""
        return self.route_waypoints[0] if self.route_waypoints else self.along

    @property
    def legs(self) -> int:
        """Number of walk segments."""
        return max(len(self.route_waypoints) - 1, 0) if self.route_waypoints else \
            len(self.waypoints)

    @model_validator(mode="after")
    def _placement(self) -> ChangeConfig:
        if self.route_waypoints and self.type == "pedestrian":
            if self.position is not None or self.along is not None:
                raise FieldProblem("route_waypoints", "a route-relative walk starts at its first "
                                                      "point: remove 'position' / 'along'")
            if self.waypoints:
                raise FieldProblem("waypoints", "give 'waypoints' or 'route_waypoints', not both")
            if len(self.route_waypoints) < 2:
                raise FieldProblem("route_waypoints", "needs a start and at least one more point")
        elif (self.position is None) == (self.along is None):
            raise ValueError("give exactly one of 'position' or 'along'")
        _shape_ok(self)
        if self.type != "pedestrian":
            for name in WALK_FIELDS:  # a default value is harmless (and in resolved dumps)
                if getattr(self, name) != ChangeConfig.model_fields[name].default:
                    raise FieldProblem(name, f"only a pedestrian walks; a {self.type} would "
                                             f"ignore it (remove it or use type = "
                                             f"\"pedestrian\")")
            return self
        if not self.waypoints and not self.route_waypoints:
            raise FieldProblem("waypoints", "a pedestrian needs 'waypoints' to walk")
        if self.speed_mps <= 0:
            raise FieldProblem("speed_mps", "a pedestrian needs a speed > 0")
        for name in ("roll_deg", "pitch_deg"):
            if getattr(self, name) != 0:
                raise FieldProblem(name, "a pedestrian walks upright")
        if self.trigger_distance_m is not None and self.trigger_s_m is not None:
            raise FieldProblem("trigger_s_m", "give one trigger: trigger_distance_m or "
                                              "trigger_s_m")
        if self.start_time_s > 0 and (self.trigger_distance_m is not None
                                      or self.trigger_s_m is not None):
            raise FieldProblem("start_time_s", "a triggered walk starts at its trigger (use "
                                               "dwell_s for a wait after it)")
        for name in ("leg_speeds_mps", "waypoint_dwell_s"):
            values = getattr(self, name)
            if values and len(values) != self.legs:
                raise FieldProblem(name, f"{len(values)} values for {self.legs} "
                                         f"leg{'s' * (self.legs != 1)} (one per waypoint after "
                                         f"the start)")
            if values and self.loop != "stop":
                raise FieldProblem(name, f"only with loop = \"stop\" (got \"{self.loop}\")")
        return self


class RemovalConfig(Section):
    """A teach object (``[[world.objects]]`` with this ``id``) absent in the repeat."""

    id: ObjectId = Field(description="the id of a [[world.objects]] entry")


class MoveConfig(Section):
    """A teach object moved in the repeat: a removal of it plus the same object at a new pose."""

    id: ObjectId = Field(description="the id of a [[world.objects]] entry")
    position: Vec2 | None = _f(None, "new world xy [m] (or give along)")
    along: Vec2 | None = _f(None, "new (s, q) on the route [m]")
    yaw_deg: YawDeg = _f(0.0, "[deg]; world yaw with position, route-relative with along")

    @model_validator(mode="after")
    def _one_placement(self) -> MoveConfig:
        if (self.position is None) == (self.along is None):
            raise ValueError("give exactly one of 'position' or 'along'")
        return self


# --------------------------------------------------------------------------- teach / repeat
class TeachConfig(Section):
    """Teach pass: keyframe spacing and submap construction (VT&R style)."""

    keyframe_spacing_m: float = _f(1.0, "[m], 0.1-100; keyframes within budget", ge=0.1, le=100)
    submap_neighbours: Annotated[int, Field(ge=0, le=50)] = _f(3, "scans on each side merged "
                                                                  "per vertex, 0-50")
    submap_voxel_m: float = _f(0.1, "[m], 0.01-5", ge=0.01, le=5)
    speed_mps: float = _f(1.0, "[m/s], (0, 10]", gt=0, le=10)
    timeout_s: float = _f(600.0, "[s], (0, 36000]", gt=0, le=36_000)


class LocalizationConfig(Section):
    """Repeat localization: ICP against the nearest teach submap, or ground truth (+ noise)."""

    mode: Literal["icp", "truth", "truth_noisy"] = _f("icp", "pose source")
    noise_xy_m: float = _f(0.0, "truth_noisy: position noise std [m], 0-5", ge=0, le=5)
    noise_yaw_deg: float = _f(0.0, "truth_noisy: yaw noise std [deg], 0-180", ge=0, le=180)
    voxel_m: float = _f(0.3, "ICP voxel [m], 0.01-5", ge=0.01, le=5)
    max_correspondence_m: float = _f(1.0, "ICP [m], (0, 50]", gt=0, le=50)


def _latency(v: object) -> float | str:
    if v == "measured" and isinstance(v, str):
        return v
    if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) \
            and 0 <= v <= 10:
        return float(v)
    raise ValueError(f'must be a number >= 0 (at most 10 s) or "measured", got {show_value(v)}')


def _avoided(v: object) -> int | str:
    if v == "all" and isinstance(v, str):
        return v
    if isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 10_000:
        return v
    raise ValueError(f'must be a whole number >= 0 or "all", got {show_value(v)}')


class RepeatConfig(Section):
    """Repeat pass: speed, timeouts, rates (simulated time).

    The repeat drives at the teach speed unless told otherwise: ``target_speed_mps`` unset
    resolves to ``planner.target_speed_mps`` when that is given, else to ``teach.speed_mps``;
    both then hold the resolved value (the tracker reads the planner's).
    """

    target_speed_mps: float | None = _f(
        None, "repeat cruise speed [m/s], (0, 10], at most planner.max_speed_mps (unset: "
              "planner.target_speed_mps if given, else teach.speed_mps)", gt=0, le=10)
    timeout_s: float = _f(300.0, "[s], (0, 36000]", gt=0, le=36_000)
    physics_hz: float = _f(500.0, "[Hz], 50-5000", ge=50, le=5000)
    perception_hz: float = _f(5.0, "[Hz], (0, 50]", gt=0, le=50)
    planner_hz: float = _f(4.0, "[Hz], (0, 50]", gt=0, le=50)
    tracker_hz: float = _f(20.0, "[Hz], (0, 200]", gt=0, le=200)
    perception_latency_s: Annotated[float | Literal["measured"], PlainValidator(_latency)] = _f(
        0.0, 'a fixed latency [s], 0-10, or "measured" (detector wall time)')
    goal_tolerance_m: float = _f(1.0, "[m], (0, 50]", gt=0, le=50)
    time_of_day: Literal["day", "night"] | None = _f(
        None, "repeat-only lighting (unset: as world.time_of_day)")


EndReason = Literal["goal", "collision", "timeout", "left_corridor", "blocked"]
#: The end reasons a criterion may require (``interrupted`` and ``non_finite`` never pass).
END_REASONS: tuple[str, ...] = get_args(EndReason)


class ChangeCriteria(Section):
    """What one change (``[[changes]]`` entry ``index``) must show."""

    index: Annotated[int, Field(ge=0, le=499)] = Field(
        description="0-based index into [[changes]], below the number of changes")
    must_avoid: bool = _f(False, "the robot passes this change with no contact with it")
    min_clearance_m: float | None = _f(
        None, "[m], -10-100: the vehicle footprint never comes closer to this change (unset: "
              "not checked)", ge=-10, le=100)


class CriteriaConfig(Section):
    """What this scenario must show to pass its regression test (sim.loop.metrics.check_criteria).

    A criterion left at its default (0, unset, false) is not checked. "Evasion": an interval
    with the vehicle's true ``|q| > 0.5 m`` (:mod:`sim.loop.metrics`).
    """

    success: bool = _f(True, "goal reached with zero collisions")
    reached_goal: bool | None = _f(None, "unset: follows success")
    max_collisions: Annotated[int, Field(ge=0, le=10_000)] = _f(0, "0-10000")
    min_changes_avoided: Annotated[int | Literal["all"], PlainValidator(_avoided)] = _f(
        "all", 'a count, at most the number of changes, or "all"')
    min_perception_iou: float = _f(0.0, "0-1", ge=0, le=1)
    min_perception_recall: float = _f(0.0, "0-1", ge=0, le=1)
    min_perception_precision: float = _f(0.0, "point-wise precision over the camera view, 0-1",
                                         ge=0, le=1)
    min_corridor_iou: float = _f(0.0, "IoU restricted to the corridor (perception.corridor), 0-1",
                                 ge=0, le=1)
    min_corridor_precision: float = _f(0.0, "precision restricted to the corridor, 0-1",
                                       ge=0, le=1)
    max_false_evasions: Annotated[int, Field(ge=0, le=10_000)] = _f(
        1000, "evasions with no change within 6 m of the robot at any time during them, 0-10000")
    no_evasion_beyond_m: float | None = _f(
        None, "[m], (0, 1000]: no evasion during which no change came within this distance of "
              "the robot centre (unset: not checked)", gt=0, le=1000)
    must_not_evade: bool = _f(False, "no evasion at all (e.g. an object just outside the "
                                     "corridor must be driven past)")
    max_evasions: Annotated[int, Field(ge=0, le=10_000)] | None = _f(
        None, "0-10000 evasions (unset: not checked)")
    min_clearance_m: float | None = _f(
        None, "[m], -10-100: smallest footprint-to-change clearance over the episode (unset: "
              "not checked; needs a change)", ge=-10, le=100)
    max_lateral_deviation_m: float = _f(1000.0, "[m], (0, 1000]", gt=0, le=1000)
    min_stops: Annotated[int, Field(ge=0, le=10_000)] = _f(0, "0-10000")
    max_stops: Annotated[int, Field(ge=0, le=10_000)] | None = _f(
        None, "0-10000, at least min_stops (unset: not checked)")
    max_time_s: float | None = _f(None, "[s], (0, 36000]: the episode ends within this sim time "
                                        "(unset: not checked)", gt=0, le=36_000)
    end_reason: EndReason | None = _f(None, "required end reason (unset: any)")
    changes: list[ChangeCriteria] = _f([], "per-change requirements ([[criteria.changes]]), "
                                           "at most 500, one per index", max_length=500)


# --------------------------------------------------------------------------- perception, planner
# Owned by lasersam/ and planner/; the scenario file reads them strictly and with bounds.
class CameraSection(CameraConfig):
    """Virtual pinhole camera: image size [px] and fields of view [deg]."""

    model_config = ConfigDict(strict=True)
    width: Annotated[int, Field(ge=8, le=4096)] = _f(256, "[px], 8-4096; pixels within budget")
    height: Annotated[int, Field(ge=8, le=4096)] = _f(128, "[px], 8-4096")


class GeometricSection(GeometricConfig):
    """Thresholds of the ``geometric`` segmenter."""

    model_config = ConfigDict(strict=True)


def _inherit(model: type[BaseModel], name: str, description: str, **bounds: Any) -> Any:
    """The field's default from the owning model, with scenario-file bounds."""
    return Field(model.model_fields[name].default, description=description, **bounds)


class PerceptionSection(LaserSAMConfig):
    """Change detection (:class:`lasersam.config.LaserSAMConfig`), read strictly."""

    model_config = ConfigDict(strict=True)
    camera: CameraSection = CameraSection()
    geometric: GeometricSection = GeometricSection()
    prompt_window_px: int = _inherit(LaserSAMConfig, "prompt_window_px", "[px], 1-255",
                                     ge=1, le=255)
    min_cluster_points: int = _inherit(LaserSAMConfig, "min_cluster_points", "1-100000",
                                       ge=1, le=100_000)
    cluster_radius_m: float = _inherit(LaserSAMConfig, "cluster_radius_m", "[m], 0.02-10",
                                       ge=0.02, le=10)
    diff_threshold_m: float = _inherit(LaserSAMConfig, "diff_threshold_m", "[m], (0, 10]",
                                       gt=0, le=10)
    max_diff_depth_m: float = _inherit(LaserSAMConfig, "max_diff_depth_m", "[m], (0, 1000]",
                                       gt=0, le=1000)


class PlannerSection(PlannerConfig):
    """Planner and tracker (:class:`planner.config.PlannerConfig`), read strictly."""

    model_config = ConfigDict(strict=True)
    q_max_m: float = _inherit(PlannerConfig, "q_max_m", "corridor half-width [m], (0, 20]",
                              gt=0, le=20)
    window_m: float = _inherit(PlannerConfig, "window_m", "[m], (0, 100]", gt=0, le=100)
    grid_resolution_m: float = _inherit(PlannerConfig, "grid_resolution_m", "[m], 0.02-0.5",
                                        ge=0.02, le=0.5)
    footprint_length_m: float = _inherit(PlannerConfig, "footprint_length_m",
                                         "[m], (0, 20], at least vehicle.length_m (unset: "
                                         "vehicle.length_m)", gt=0, le=20)
    footprint_width_m: float = _inherit(PlannerConfig, "footprint_width_m",
                                        "[m], (0, 20], at least vehicle.width_m (unset: "
                                        "vehicle.width_m)", gt=0, le=20)
    seed: int = _inherit(PlannerConfig, "seed", "OMPL seed, 0-4294967295", ge=0, le=2**32 - 1)
    refine_iterations: int = _inherit(PlannerConfig, "refine_iterations", "0-100000",
                                      ge=0, le=100_000)
    samples_per_batch: int = _inherit(PlannerConfig, "samples_per_batch", "1-100000",
                                      ge=1, le=100_000)
    max_iterations: int = _inherit(PlannerConfig, "max_iterations", "1-1000000",
                                   ge=1, le=1_000_000)
    time_budget_ms: float = _inherit(PlannerConfig, "time_budget_ms", "[ms], (0, 60000]",
                                     gt=0, le=60_000)
    memory_frames: int = _inherit(PlannerConfig, "memory_frames", "1-100", ge=1, le=100)
    min_support: int = _inherit(PlannerConfig, "min_support", "0-100000", ge=0, le=100_000)
    target_speed_mps: float = _inherit(PlannerConfig, "target_speed_mps",
                                       "[m/s], (0, 10], at most max_speed_mps (unset: "
                                       "repeat.target_speed_mps)", gt=0, le=10)
    max_speed_mps: float = _inherit(PlannerConfig, "max_speed_mps", "[m/s], (0, 10]",
                                    gt=0, le=10)
    # Tuned once for the default vehicle (250 N m wheels): the skid-steer yaw response measured
    # in MuJoCo (2 s steady state, 0.5-1 m/s) is realised / commanded 0.6-0.7 below 0.6 rad/s,
    # ~0.4 at 0.9-1.5 rad/s, ~0.6 at 2-2.5 rad/s. The tracker divides by yaw_rate_ratio; its
    # command limit 1.9 rad/s gives ~0.85 rad/s realised (vtr3). planner.config keeps the
    # vehicle-independent library defaults (1.0, 0.85 rad/s, adaptation on).
    max_omega_radps: float = _f(1.9, "commanded (wheel-level) yaw rate limit [rad/s], (0, 10]; "
                                     "default tuned for the default vehicle", gt=0, le=10)
    yaw_rate_ratio: float = _f(0.45, "realised / commanded yaw rate the tracker assumes, "
                                     "0.05-1.5; default measured for the default vehicle",
                               ge=0.05, le=1.5)
    adapt_slip: bool = _f(False, "adapt yaw_rate_ratio online from odometry (default off: the "
                                 "measured ratio is used)")
    max_accel_mps2: float = _inherit(PlannerConfig, "max_accel_mps2", "[m/s^2], (0, 20]",
                                     gt=0, le=20)

    @model_validator(mode="after")
    def _speeds(self) -> PlannerSection:  # given values only; derived ones: config_checks
        if self.target_speed_mps > self.max_speed_mps:
            raise FieldProblem("target_speed_mps", f"{self.target_speed_mps} m/s is above "
                                                   f"max_speed_mps {self.max_speed_mps} m/s")
        return self


# --------------------------------------------------------------------------- root
def _filled(model: Any, values: dict[str, Any]) -> Any:
    """A copy of ``model`` with derived ``values``, its ``model_fields_set`` unchanged.

    ``model_fields_set`` keeps naming only what the file gave: the checks tell a given value
    from a derived one by it.
    """
    out = model.model_copy(update=values)
    out.__pydantic_fields_set__.difference_update(set(values) - model.model_fields_set)
    return out


def _safe_name(v: str) -> str:
    if not NAME_PATTERN.match(v) or ".." in v:
        raise ValueError(f"must be a safe folder name: 1-64 letters, digits, '.', '_' or '-', "
                         f"starting with a letter or digit, no '..' (got {show_value(v)})")
    return v


class Scenario(Section):
    """Root of a scenario file."""

    name: Annotated[str, AfterValidator(_safe_name)] = Field(
        description="run folder name: 1-64 of A-Z a-z 0-9 . _ - (first not . _ -), no '..'")
    description: str = _f("", "free text, at most 2000 characters", max_length=2000)
    seed: Annotated[int, Field(ge=0, le=2**32 - 1)] = _f(0, "0-4294967295")
    world: WorldConfig = WorldConfig()
    weather: WeatherConfig = WeatherConfig()
    route: RouteConfig
    vehicle: VehicleConfig = VehicleConfig()
    lidar: LidarConfig = LidarConfig()
    teach: TeachConfig = TeachConfig()
    changes: list[ChangeConfig] = _f([], "at most 500", max_length=500)
    removals: list[RemovalConfig] = _f([], "teach objects absent in the repeat, at most 500",
                                       max_length=500)
    moves: list[MoveConfig] = _f([], "teach objects moved in the repeat (each one removal + "
                                     "one change), at most 500", max_length=500)
    perception: PerceptionSection = PerceptionSection()
    localization: LocalizationConfig = LocalizationConfig()
    planner: PlannerSection = PlannerSection()
    repeat: RepeatConfig = RepeatConfig()
    criteria: CriteriaConfig = CriteriaConfig()

    def moved_changes(self) -> list[tuple[str, ChangeConfig]]:
        """Each move as (field path, the change it inserts): the object at its new pose.

        Built without validation (a moved rock or pole is no :data:`ChangeType`); an unknown
        id is skipped (reported by the semantic checks).
        """
        by_id = {o.id: o for o in self.world.objects if o.id is not None}
        out = []
        for i, m in enumerate(self.moves):
            o = by_id.get(m.id)
            if o is not None:
                out.append((f"moves[{i}]", ChangeConfig.model_construct(
                    type=o.type, position=m.position, along=m.along, yaw_deg=m.yaw_deg,
                    scale=o.scale, size_m=o.size_m, roll_deg=o.roll_deg, pitch_deg=o.pitch_deg,
                    jitter_m=0.0, waypoints=[], route_waypoints=[], speed_mps=1.2,
                    leg_speeds_mps=[], start_time_s=0.0, trigger_distance_m=None,
                    trigger_s_m=None, dwell_s=0.0, waypoint_dwell_s=[], loop="stop")))
        return out

    def removed_ids(self) -> set[str]:
        """Ids of the teach objects absent in the repeat (removals and moves)."""
        return {r.id for r in self.removals} | {m.id for m in self.moves}

    @model_validator(mode="after")
    def _derived(self) -> Scenario:
        """Fill settings that default to others: the footprint, the repeat speed."""
        pl, rep = self.planner, self.repeat
        given = pl.model_fields_set
        update: dict[str, float] = {}
        if "footprint_length_m" not in given:
            update["footprint_length_m"] = self.vehicle.length_m
        if "footprint_width_m" not in given:
            update["footprint_width_m"] = self.vehicle.width_m
        planner_speed = pl.target_speed_mps if "target_speed_mps" in given else None
        if rep.target_speed_mps is not None and planner_speed is not None \
                and rep.target_speed_mps != planner_speed:
            raise FieldProblem("repeat.target_speed_mps", (
                f"{rep.target_speed_mps:g} m/s contradicts planner.target_speed_mps "
                f"{planner_speed:g} m/s (give one of them)"))
        speed = next(v for v in (rep.target_speed_mps, planner_speed, self.teach.speed_mps)
                     if v is not None)
        update["target_speed_mps"] = speed
        self.planner = _filled(pl, update)
        if rep.target_speed_mps is None:
            self.repeat = _filled(rep, {"target_speed_mps": speed})
        return self

    def teach_hash(self) -> str:
        """Hash of everything the teach pass depends on (cache key)."""
        keys = ("seed", "world", "route", "vehicle", "lidar", "teach")
        blob = json.dumps(self.model_dump(mode="json", include=set(keys)), sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]


# --------------------------------------------------------------------------- loading
def parse_scenario(data: dict, path: str | Path = "<scenario>", *, checks: bool = True
                   ) -> Scenario:
    """Validate a scenario dict; raise :class:`ScenarioError` naming the first bad field.

    With ``checks`` (default) the whole-scenario checks of :mod:`sim.config_checks` (memory
    budgets, placements, semantics) run too.
    """
    from sim.config_errors import describe_validation_error

    try:
        sc = Scenario.model_validate(data)
    except ValidationError as exc:
        field, reason = describe_validation_error(exc)
        raise ScenarioError(path, field, reason) from None
    except RecursionError:
        raise ScenarioError(path, "", "values are nested too deeply") from None
    if checks:
        from sim.config_checks import first_problem

        problem = first_problem(sc)
        if problem is not None:
            raise ScenarioError(path, *problem)
    return sc


def read_scenario_text(path: str | Path) -> str:
    """The file's text: at most :data:`MAX_FILE_BYTES`, UTF-8, a byte-order mark dropped."""
    path = Path(path)
    try:
        if not path.is_file():
            raise ScenarioError(path, "", "cannot read file (no such file)" if not path.exists()
                                else "cannot read file (not a regular file)")
        with path.open("rb") as fh:
            raw = fh.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ScenarioError(path, "", f"cannot read file ({exc.strerror or exc})") from None
    if len(raw) > MAX_FILE_BYTES:
        raise ScenarioError(path, "", f"file is larger than {MAX_FILE_BYTES // 1024} KiB; "
                                      f"is it a scenario file?")
    raw = raw.removeprefix(b"\xef\xbb\xbf")
    nul = raw.find(b"\x00")
    if nul >= 0:
        raise ScenarioError(path, "", f"not a text file (a NUL byte at offset {nul})")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(path, "", f"not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset "
                                      f"{exc.start})") from None


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file; raise :class:`ScenarioError` on any problem.

    Every command that reads a scenario (run, check, teach, eval, sweep, the gym env) comes
    here first, so a bad file fails in one line before any world is built.
    """
    text = read_scenario_text(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(path, "", f"not valid TOML: {exc}") from None
    except ValueError:  # tomllib's int() of a literal beyond Python's digit limit
        raise ScenarioError(path, "", "not valid TOML: a number has too many digits") from None
    except RecursionError:
        raise ScenarioError(path, "", "not valid TOML: values are nested too deeply") from None
    return parse_scenario(data, path)
