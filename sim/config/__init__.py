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
messages from :mod:`sim.config.errors`), and whole-scenario checks (memory budgets and semantic
checks such as "a building on the route", in :mod:`sim.config.checks`).

The package re-exports every section model and the names code imports (``from sim.config
import Scenario, load_scenario``); modules: :mod:`~sim.config.types` (strict field types,
:class:`~sim.config.types.Section`), :mod:`~sim.config.world`, :mod:`~sim.config.vehicle`,
:mod:`~sim.config.sensors`, :mod:`~sim.config.changes`, :mod:`~sim.config.robot`,
:mod:`~sim.config.criteria`, :mod:`~sim.config.scenario` (the root),
:mod:`~sim.config.loading`, :mod:`~sim.config.errors`, :mod:`~sim.config.checks`.
"""

from sim.config.changes import WALK_FIELDS, ChangeConfig, ChangeType, MoveConfig, RemovalConfig
from sim.config.criteria import END_REASONS, ChangeCriteria, CriteriaConfig, EndReason
from sim.config.errors import FieldProblem, ScenarioError, show_value
from sim.config.loading import MAX_FILE_BYTES, load_scenario, parse_scenario, read_scenario_text
from sim.config.robot import (
    CameraSection,
    GeometricSection,
    LocalizationConfig,
    PerceptionSection,
    PlannerSection,
    RepeatConfig,
    TeachConfig,
)
from sim.config.scenario import NAME_PATTERN, Scenario
from sim.config.sensors import LidarConfig, WeatherConfig
from sim.config.types import COORD_MAX_M, SHAPE_DOC, SIZE_MAX_M, SIZE_MIN_M, Section
from sim.config.vehicle import VehicleConfig
from sim.config.world import (
    BuildingConfig,
    ForestConfig,
    ObjectType,
    PlacedObject,
    RouteConfig,
    ScatterConfig,
    TerrainConfig,
    WallConfig,
    WorldConfig,
)

__all__ = [
    "COORD_MAX_M", "END_REASONS", "MAX_FILE_BYTES", "NAME_PATTERN", "SHAPE_DOC", "SIZE_MAX_M",
    "SIZE_MIN_M", "WALK_FIELDS", "BuildingConfig", "CameraSection", "ChangeConfig",
    "ChangeCriteria", "ChangeType", "CriteriaConfig", "EndReason", "FieldProblem", "ForestConfig",
    "GeometricSection", "LidarConfig", "LocalizationConfig", "MoveConfig", "ObjectType",
    "PerceptionSection", "PlacedObject", "PlannerSection", "RemovalConfig", "RepeatConfig",
    "RouteConfig", "ScatterConfig", "Scenario", "ScenarioError", "Section", "TeachConfig",
    "TerrainConfig", "VehicleConfig", "WallConfig", "WeatherConfig", "WorldConfig",
    "load_scenario", "parse_scenario", "read_scenario_text", "show_value",
]
