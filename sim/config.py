"""Scenario files: typed, validated configuration sections loaded from one TOML file.

One pydantic model per section (world, route, vehicle, lidar, teach, changes, perception,
localization, planner, repeat, criteria) under a root :class:`Scenario`. Every model forbids
unknown fields, so a typo is an error that names the field, not a silently ignored setting.
Units: metres, seconds, radians unless a field name says ``_deg``.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import sys
from pathlib import Path
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from lasersam.config import LaserSAMConfig
from planner.config import PlannerConfig

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

Vec2 = tuple[float, float]
PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegFloat = Annotated[float, Field(ge=0, allow_inf_nan=False)]
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]


class Section(BaseModel):
    """Base of every section: unknown fields and NaN/inf are errors."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=False)


class ScenarioError(ValueError):
    """A scenario file is unreadable or invalid. ``str()`` is one line: file, field, reason."""

    def __init__(self, path: str | Path, field: str, reason: str) -> None:
        self.path, self.field, self.reason = str(path), field, reason
        super().__init__(f"{self.path}: {field}: {reason}" if field else f"{self.path}: {reason}")


# --------------------------------------------------------------------------- world
class TerrainConfig(Section):
    """Ground surface: a plane, or a rolling heightfield sum-of-sines with a seeded phase."""

    kind: Literal["flat", "rolling"] = "flat"
    amplitude_m: NonNegFloat = 0.0
    wavelength_m: PositiveFloat = 20.0
    resolution_m: PositiveFloat = 0.5


class ForestConfig(Section):
    """Procedural trees (trunk + crown) scattered by a seeded Poisson process."""

    density_per_100m2: NonNegFloat = 0.0
    keep_out_m: NonNegFloat = 3.5  # no trunk this close to the route centreline
    trunk_radius_m: tuple[PositiveFloat, PositiveFloat] = (0.1, 0.3)
    height_m: tuple[PositiveFloat, PositiveFloat] = (4.0, 12.0)


class ScatterConfig(Section):
    """A count of procedurally placed objects of one kind (rocks, poles)."""

    count: Annotated[int, Field(ge=0)] = 0
    size_m: tuple[PositiveFloat, PositiveFloat] = (0.3, 1.0)
    keep_out_m: NonNegFloat = 3.0


class WallConfig(Section):
    """A straight wall segment from ``start`` to ``end`` (world xy)."""

    start: Vec2
    end: Vec2
    height_m: PositiveFloat = 2.5
    thickness_m: PositiveFloat = 0.3


class BuildingConfig(Section):
    """A box building: centre (world xy), size (x, y, z), yaw."""

    center: Vec2
    size_m: tuple[PositiveFloat, PositiveFloat, PositiveFloat]
    yaw_deg: FiniteFloat = 0.0


ObjectType = Literal["cone", "mannequin", "sign", "box", "pole", "rock", "tree", "barrel"]


class PlacedObject(Section):
    """An explicit object. Place it by world ``position`` or by ``along`` = (s, q) on the route."""

    type: ObjectType
    position: Vec2 | None = None
    along: Vec2 | None = None  # (arc length s [m], lateral offset q [m], left positive)
    yaw_deg: FiniteFloat = 0.0
    scale: PositiveFloat = 1.0

    @model_validator(mode="after")
    def _one_placement(self) -> PlacedObject:
        if (self.position is None) == (self.along is None):
            raise ValueError("give exactly one of 'position' or 'along'")
        return self


class WorldConfig(Section):
    """The unchanged (teach) world."""

    extent_m: tuple[PositiveFloat, PositiveFloat] = (100.0, 100.0)  # x, y size, centred on 0
    time_of_day: Literal["day", "night"] = "day"
    terrain: TerrainConfig = TerrainConfig()
    forest: ForestConfig = ForestConfig()
    rocks: ScatterConfig = ScatterConfig()
    poles: ScatterConfig = ScatterConfig(size_m=(0.1, 0.15))
    walls: list[WallConfig] = []
    buildings: list[BuildingConfig] = []
    objects: list[PlacedObject] = []


class WeatherConfig(Section):
    """Precipitation clutter in the repeat: spurious near-range returns."""

    kind: Literal["clear", "snow", "rain"] = "clear"
    returns_per_scan: Annotated[int, Field(ge=0)] = 0
    max_range_m: PositiveFloat = 6.0


# --------------------------------------------------------------------------- route
class RouteConfig(Section):
    """Taught route: waypoints in world xy, smoothed and resampled at ``spacing_m``."""

    waypoints: list[Vec2]
    spacing_m: PositiveFloat = 0.25
    smoothing_radius_m: NonNegFloat = 3.0  # corner rounding radius

    @field_validator("waypoints")
    @classmethod
    def _at_least_two(cls, v: list[Vec2]) -> list[Vec2]:
        if len(v) < 2:
            raise ValueError(f"a route needs at least 2 waypoints, got {len(v)}")
        for a, b in zip(v[:-1], v[1:], strict=True):
            if math.dist(a, b) < 1e-6:
                raise ValueError(f"repeated consecutive waypoint {list(a)}")
        return v


# --------------------------------------------------------------------------- vehicle
class VehicleConfig(Section):
    """Warthog-like skid-steer vehicle."""

    length_m: PositiveFloat = 1.52
    width_m: PositiveFloat = 1.38
    height_m: PositiveFloat = 0.83
    mass_kg: PositiveFloat = 280.0
    wheel_radius_m: PositiveFloat = 0.3
    track_width_m: PositiveFloat = 1.1
    wheelbase_m: PositiveFloat = 1.0
    wheel_torque_limit_nm: PositiveFloat = 120.0
    lidar_mount_z_m: PositiveFloat = 0.843
    struts: bool = True  # LiDAR mast struts that block part of the view, as on the robot


# --------------------------------------------------------------------------- lidar
class LidarConfig(Section):
    """OS1-128-like spinning LiDAR. Elevations are spread uniformly between min and max."""

    beams: Annotated[int, Field(ge=1, le=512)] = 128
    columns: Annotated[int, Field(ge=8, le=4096)] = 1024
    rate_hz: PositiveFloat = 10.0
    elevation_min_deg: FiniteFloat = -22.5
    elevation_max_deg: FiniteFloat = 22.5
    min_range_m: NonNegFloat = 0.8
    max_range_m: PositiveFloat = 120.0
    range_noise_std_m: NonNegFloat = 0.02
    dropout_intensity: NonNegFloat = 2.0  # returns weaker than this drop out (probabilistically)
    intensity_scale: PositiveFloat = 1000.0
    intensity_max: PositiveFloat = 4095.0
    backend: Literal["embree", "mujoco"] = "embree"

    @model_validator(mode="after")
    def _fov(self) -> LidarConfig:
        if not self.elevation_min_deg < self.elevation_max_deg:
            raise ValueError("elevation_min_deg must be below elevation_max_deg")
        if self.min_range_m >= self.max_range_m:
            raise ValueError("min_range_m must be below max_range_m")
        return self


# --------------------------------------------------------------------------- changes
ChangeType = Literal["cone", "mannequin", "sign", "pedestrian", "box", "barrel"]


class ChangeConfig(Section):
    """An object present only in the repeat. Pedestrians walk ``waypoints`` at ``speed_mps``."""

    type: ChangeType
    position: Vec2 | None = None
    along: Vec2 | None = None  # (s, q) on the route
    yaw_deg: FiniteFloat = 0.0
    scale: PositiveFloat = 1.0
    jitter_m: NonNegFloat = 0.0  # gym resets randomise the placement within this radius
    waypoints: list[Vec2] = []  # pedestrians: relative to the start position
    speed_mps: NonNegFloat = 1.2
    start_time_s: NonNegFloat = 0.0
    loop: Literal["stop", "pingpong", "loop"] = "stop"

    @model_validator(mode="after")
    def _placement(self) -> ChangeConfig:
        if (self.position is None) == (self.along is None):
            raise ValueError("give exactly one of 'position' or 'along'")
        if self.type == "pedestrian" and not self.waypoints:
            raise ValueError("a pedestrian needs 'waypoints' to walk")
        return self


# --------------------------------------------------------------------------- teach / repeat
class TeachConfig(Section):
    """Teach pass: keyframe spacing and submap construction (VT&R style)."""

    keyframe_spacing_m: PositiveFloat = 1.0
    submap_neighbours: Annotated[int, Field(ge=0)] = 3  # scans on each side merged per vertex
    submap_voxel_m: PositiveFloat = 0.1
    speed_mps: PositiveFloat = 1.0
    timeout_s: PositiveFloat = 600.0


class LocalizationConfig(Section):
    """Repeat localization: ICP against the nearest teach submap, or ground truth (+ noise)."""

    mode: Literal["icp", "truth", "truth_noisy"] = "icp"
    noise_xy_m: NonNegFloat = 0.0
    noise_yaw_deg: NonNegFloat = 0.0
    voxel_m: PositiveFloat = 0.3
    max_correspondence_m: PositiveFloat = 1.0


class RepeatConfig(Section):
    """Repeat pass: speeds, timeouts, rates (simulated time)."""

    timeout_s: PositiveFloat = 300.0
    physics_hz: PositiveFloat = 500.0
    perception_hz: PositiveFloat = 5.0
    planner_hz: PositiveFloat = 4.0
    tracker_hz: PositiveFloat = 20.0
    perception_latency_s: float | Literal["measured"] = 0.0
    goal_tolerance_m: PositiveFloat = 1.0
    # Repeat-only lighting (None: as world.time_of_day); the teach keeps world.time_of_day.
    time_of_day: Literal["day", "night"] | None = None


class CriteriaConfig(Section):
    """What this scenario must show to pass its regression test."""

    success: bool = True  # goal reached with zero collisions
    reached_goal: bool | None = None  # None: follows `success`
    max_collisions: Annotated[int, Field(ge=0)] = 0
    min_changes_avoided: Annotated[int, Field(ge=0)] | Literal["all"] = "all"
    min_perception_iou: Annotated[float, Field(ge=0, le=1)] = 0.0
    min_perception_recall: Annotated[float, Field(ge=0, le=1)] = 0.0
    max_false_evasions: Annotated[int, Field(ge=0)] = 1000
    max_lateral_deviation_m: PositiveFloat = 1000.0
    min_stops: Annotated[int, Field(ge=0)] = 0
    end_reason: str | None = None


class Scenario(Section):
    """Root of a scenario file."""

    name: str
    description: str = ""
    seed: Annotated[int, Field(ge=0)] = 0
    world: WorldConfig = WorldConfig()
    weather: WeatherConfig = WeatherConfig()
    route: RouteConfig
    vehicle: VehicleConfig = VehicleConfig()
    lidar: LidarConfig = LidarConfig()
    teach: TeachConfig = TeachConfig()
    changes: list[ChangeConfig] = []
    perception: LaserSAMConfig = LaserSAMConfig()
    localization: LocalizationConfig = LocalizationConfig()
    planner: PlannerConfig = PlannerConfig()
    repeat: RepeatConfig = RepeatConfig()
    criteria: CriteriaConfig = CriteriaConfig()

    @model_validator(mode="after")
    def _inside_world(self) -> Scenario:
        # Messages start with "<field>: " so that parse_scenario reports the field by name.
        hx, hy = self.world.extent_m[0] / 2, self.world.extent_m[1] / 2
        for i, (x, y) in enumerate(self.route.waypoints):
            if abs(x) > hx or abs(y) > hy:
                raise ValueError(f"route.waypoints[{i}]: {[x, y]} is outside the world extent")
        wp = self.route.waypoints
        polyline_m = sum(math.dist(a, b) for a, b in zip(wp[:-1], wp[1:], strict=True))
        placed = [(f"changes[{i}]", c) for i, c in enumerate(self.changes)]
        placed += [(f"world.objects[{i}]", o) for i, o in enumerate(self.world.objects)]
        for where, c in placed:
            if c.position is not None and (abs(c.position[0]) > hx or abs(c.position[1]) > hy):
                raise ValueError(f"{where}.position: {list(c.position)} is outside the world")
            if c.along is not None and not 0.0 <= c.along[0] <= polyline_m:
                raise ValueError(f"{where}.along: s = {c.along[0]} m is outside the route "
                                 f"[0, {polyline_m:.1f}] m")
        return self

    def teach_hash(self) -> str:
        """Hash of everything the teach pass depends on (cache key)."""
        keys = ("seed", "world", "route", "vehicle", "lidar", "teach")
        blob = json.dumps(self.model_dump(mode="json", include=set(keys)), sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _format_loc(loc: tuple[int | str, ...]) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def parse_scenario(data: dict, path: str | Path = "<scenario>") -> Scenario:
    """Validate a scenario dict; raise :class:`ScenarioError` naming the first bad field."""
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = tuple(p for p in err["loc"] if not (isinstance(p, str) and p.startswith("function-")))
        msg = err["msg"].removeprefix("Value error, ")
        named = re.match(r"^([A-Za-z_][\w.\[\]]*): (.*)$", msg)
        if not loc and named:  # a root-level check that names its field in the message
            loc, msg = (named.group(1),), named.group(2)
        extra = f" (and {len(exc.errors()) - 1} more)" if len(exc.errors()) > 1 else ""
        raise ScenarioError(path, _format_loc(loc) or "<root>", msg + extra) from None


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file; raise :class:`ScenarioError` on any problem."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(path, "", f"cannot read file ({exc.strerror})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(path, "", f"not valid TOML: {exc}") from None
    return parse_scenario(data, path)
