"""The root :class:`Scenario`: every section, the values derived from others, the teach hash."""

from __future__ import annotations

import hashlib
import json
import re
from typing import Annotated, Any

from pydantic import (
    AfterValidator,
    Field,
    model_validator,
)

from lasersam.sensor import BeamPattern
from sim.config.changes import ChangeConfig, MoveConfig, RemovalConfig
from sim.config.criteria import CriteriaConfig
from sim.config.declutter import DeclutterConfig
from sim.config.errors import FieldProblem, show_value
from sim.config.robot import (
    LocalizationConfig,
    PerceptionSection,
    PlannerSection,
    RepeatConfig,
    SensorSection,
    TeachConfig,
)
from sim.config.sensors import LidarConfig, WeatherConfig
from sim.config.types import (
    Section,
    _f,
)
from sim.config.vehicle import VehicleConfig
from sim.config.world import RouteConfig, WorldConfig

#: A safe run-folder name: the run writes to ``runs/<name>/``.
NAME_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")
#: (section, field) -> default of fields added after sweep and eval records began; left out of
#: :meth:`Scenario.digest_dump` while at their default
DIGEST_NEW_DEFAULTS: dict[tuple[str, str], Any] = {("perception", "pose_uncertainty"): "none"}


def _filled(model: Any, values: dict[str, Any]) -> Any:
    """A copy of ``model`` with derived ``values``, its ``model_fields_set`` unchanged.

    ``model_fields_set`` keeps naming only what the file gave: the checks tell a given value
    from a derived one by it.
    """
    out = model.model_copy(update=values)
    out.__pydantic_fields_set__.difference_update(set(values) - model.model_fields_set)
    return out


def derived_sensor(perception: PerceptionSection, lidar: LidarConfig) -> PerceptionSection:
    """``perception`` with its ``sensor`` (the detector's beam pattern) from ``lidar``.

    Unless the file gave ``[perception.sensor]``: then ``perception`` itself. The derived
    value is not marked as given, so a scenario whose ``[lidar]`` changes (a sweep's sensor
    axis) derives it again.
    """
    if "sensor" in perception.model_fields_set:
        return perception
    el = lidar.elevations_deg
    if el is None:
        pattern = BeamPattern.uniform(lidar.beams, lidar.elevation_min_deg,
                                      lidar.elevation_max_deg, lidar.columns,
                                      lidar.range_noise_std_m)
    else:
        pattern = BeamPattern(elevations_deg=list(el), columns=lidar.columns,
                              range_noise_m=lidar.range_noise_std_m)
    return _filled(perception, {"sensor": SensorSection.model_validate(pattern.model_dump())})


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
    declutter: DeclutterConfig = DeclutterConfig()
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
        self.perception = derived_sensor(self.perception, self.lidar)
        return self

    def digest_dump(self) -> dict[str, Any]:
        """``model_dump(mode="json")`` less new fields that keep their defaults.

        The fields of :data:`DIGEST_NEW_DEFAULTS` (added since the records began) are left out
        while at their defaults: a record's digest (sweep, eval) changes only where such a
        field is set, so records of default runs stay valid.
        """
        data = self.model_dump(mode="json")
        for (section, key), default in DIGEST_NEW_DEFAULTS.items():
            if data.get(section, {}).get(key, default) == default:
                data[section].pop(key, None)
        return data

    def teach_hash(self) -> str:
        """Hash of everything the teach pass depends on (cache key)."""
        keys = ("seed", "world", "route", "vehicle", "lidar", "teach")
        data = self.model_dump(mode="json", include=set(keys))
        # the preset is resolved into the other lidar fields; an unset elevation list (uniform
        # spread) is left out, so the keys of scenarios without these fields do not change
        data["lidar"].pop("preset", None)
        if data["lidar"].get("elevations_deg") is None:
            data["lidar"].pop("elevations_deg", None)
        if data["world"]["terrain"]["kind"] != "flat":  # the vehicle starts on the slope's
            data["start"] = "terrain-normal"  # plane (sim.world.build.start_pose); was level
        blob = json.dumps(data, sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]
