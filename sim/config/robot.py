"""The robot's sections: teach, localization, repeat, perception, planner.

Perception and planner are owned by lasersam/ and planner/; the scenario file reads them
strictly and with bounds.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PlainValidator,
    model_validator,
)

from lasersam.config import CameraConfig, GeometricConfig, LaserSAMConfig, SelfCheckConfig
from lasersam.sensor import BeamPattern
from planner.config import PlannerConfig
from sim.config.errors import FieldProblem, show_value
from sim.config.types import (
    Section,
    _f,
)


# --------------------------------------------------------------------------- teach / repeat
class TeachConfig(Section):
    """Teach pass: keyframe spacing and submap construction (VT&R style)."""

    keyframe_spacing_m: float = _f(1.0, "[m], 0.1-100; keyframes within budget", ge=0.1, le=100)
    submap_neighbours: Annotated[int, Field(ge=0, le=50)] = _f(3, "scans on each side merged "
                                                                  "per vertex, 0-50")
    submap_voxel_m: float = _f(0.1, "[m], 0.01-5", ge=0.01, le=5)
    record_quantum_m: float = _f(0.0, "[m], 0-0.05; the teach record stores keyframe points "
                                      "on this grid (0: exact float32, the default: the shipped "
                                      "suite's results; 0.02: ~1/4 of the size, results shift "
                                      "slightly)", ge=0, le=0.05)
    speed_mps: float = _f(1.0, "[m/s], (0, 10]", gt=0, le=10)
    timeout_s: float = _f(600.0, "[s], (0, 36000]", gt=0, le=36_000)


class LocalizationConfig(Section):
    """Repeat localization: ICP against the nearest teach submap, or ground truth (+ noise)."""

    mode: Literal["icp", "truth", "truth_noisy", "kiss_icp", "genz_icp"] = _f(
        "icp", "pose source (kiss_icp, genz_icp: a peer's registration, the peers extra)")
    noise_xy_m: float = _f(0.0, "truth_noisy: position noise std [m], 0-5", ge=0, le=5)
    noise_yaw_deg: float = _f(0.0, "truth_noisy: yaw noise std [deg], 0-180", ge=0, le=180)
    voxel_m: float = _f(0.3, "ICP voxel [m], 0.01-5", ge=0.01, le=5)
    max_correspondence_m: float = _f(1.0, "ICP [m], (0, 50]", gt=0, le=50)
    degeneracy: Literal["remap", "detect"] = _f(
        "remap", "icp: along directions the scan cannot constrain keep the odometry prior "
                 "(remap) or only report them (detect)")
    degenerate_below: float = _f(2.0, "icp: information per inlier below which a direction is "
                                      "blind [1/m^2], (0, 1000]", gt=0, le=1000)


def _latency(v: object) -> float | str:
    if v == "measured" and isinstance(v, str):
        return v
    if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) \
            and 0 <= v <= 10:
        return float(v)
    raise ValueError(f'must be a number >= 0 (at most 10 s) or "measured", got {show_value(v)}')


def _worker(v: object) -> bool | str:
    if isinstance(v, bool) or (isinstance(v, str) and v == "auto"):
        return v
    raise ValueError(f'must be true, false or "auto", got {show_value(v)}')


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
        0.0, 'a fixed latency [s], 0-10, or "measured" (detector wall time); a frame\'s '
             'obstacles and health reach the robot at its time plus this')
    perception_worker: Annotated[bool | Literal["auto"], PlainValidator(_worker)] = _f(
        "auto", "run the detector on a worker thread while the loop steps on; a frame is "
                "used at its time plus the latency, waiting for the worker there if need be "
                "(fixed latency: the same run bit for bit; \"measured\": the detector's wall "
                "time beside the loop's own work, so a different run); \"auto\": on for a "
                "segmenter other than geometric")
    goal_tolerance_m: float = _f(1.0, "[m], (0, 50]", gt=0, le=50)
    time_of_day: Literal["day", "night"] | None = _f(
        None, "repeat-only lighting (unset: as world.time_of_day)")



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


class SelfCheckSection(SelfCheckConfig):
    """LaserSAM's own map-to-live alignment before rendering (lasersam.align)."""

    model_config = ConfigDict(strict=True)


class SensorSection(BeamPattern):
    """The LiDAR's beam pattern the detector's tolerances scale with (lasersam.sensor)."""

    model_config = ConfigDict(strict=True)


def _inherit(model: type[BaseModel], name: str, description: str, **bounds: Any) -> Any:
    """The field's default from the owning model, with scenario-file bounds."""
    return Field(model.model_fields[name].default, description=description, **bounds)


class PerceptionSection(LaserSAMConfig):
    """Change detection (:class:`lasersam.config.LaserSAMConfig`), read strictly."""

    model_config = ConfigDict(strict=True)
    camera: CameraSection = CameraSection()
    geometric: GeometricSection = GeometricSection()
    self_check: SelfCheckSection = SelfCheckSection()
    sensor: SensorSection | None = _f(
        None, "the LiDAR's beam pattern (elevations_deg, columns, range_noise_m) the detector "
              "scales its sampling tolerances with (lasersam.sensor); unset: the scenario's "
              "[lidar], as taught and repeated (the default)")
    temporal: bool = _f(
        True, "drive with the temporal LaserSAM (lasersam.temporal: tracks across frames, "
              "prompts where the tracked objects will be; the planner's moving obstacles are "
              "its tracks; the default); false: single-frame LaserSAM, its obstacle points "
              "tracked by the loop. Only for method lasersam with 3d prompts; eval's rows are "
              "set by their keys")
    pose_uncertainty: Literal["none", "localization"] = _f(
        "none", "what LaserSAM is told of its pose's uncertainty each frame: none (nothing, the "
                "default) or localization (the localization's covariance: GICP's at the solution, "
                "the odometry's growing one along blind directions; told as pose_cov in the "
                "sensor's frame, its tolerances widen along the uncertain directions). icp "
                "localization only (other modes tell nothing); also eval --vary pose_error=icp")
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
    lookahead_m: float = _inherit(PlannerConfig, "lookahead_m", "field pass length [m], "
                                  "(0, 200]; at least window_m is used", gt=0, le=200)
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
    def _speeds(self) -> PlannerSection:  # given values only; derived ones: config.checks
        if self.target_speed_mps > self.max_speed_mps:
            raise FieldProblem("target_speed_mps", f"{self.target_speed_mps} m/s is above "
                                                   f"max_speed_mps {self.max_speed_mps} m/s")
        return self
