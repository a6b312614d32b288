"""Planner and tracker configuration (the simulator embeds it as ``[planner]``)."""

from __future__ import annotations

from typing import Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PositiveFloat,
    PositiveInt,
    field_validator,
    model_validator,
)

from planner.safety import stopping_distance


class PlannerConfig(BaseModel):
    """Corridor planner + obstacle memory + tracker settings. Every field has a default."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, use_attribute_docstrings=True)

    # planner
    algorithm: Literal["bitstar", "rrtstar", "informed_rrtstar"] = "bitstar"
    q_max_m: PositiveFloat = 2.5
    window_m: PositiveFloat = 14.0
    lookahead_m: PositiveFloat = 30.0
    """Length [m] of the field pass (planner.field): the side of every obstacle cluster this far
    ahead is chosen together (a row of cones is seen as one thing); at least ``window_m`` is
    used. The window plan is held to that class."""
    alpha: float = Field(0.3, ge=0.0)
    footprint_length_m: PositiveFloat = 1.52
    footprint_width_m: PositiveFloat = 1.38
    margin_m: float = Field(0.2, ge=0.0)
    grid_resolution_m: float = Field(0.1, gt=0.0, le=0.5)
    stop_buffer_m: float = Field(0.5, ge=0.0)
    rejoin_m: PositiveFloat = 4.0
    outside_tol_m: float = Field(0.5, ge=0.0)
    seed: int = 0
    homotopy_hysteresis: float = Field(0.15, ge=0.0, le=2.0)
    """Detour commitment: the side chosen around an obstacle is kept unless the other side's
    window cost is lower by more than this fraction (0.15: 15% cheaper), or the chosen side
    is blocked. 0 = always take the cheapest side."""
    refine_iterations: int = Field(50, ge=0)
    samples_per_batch: PositiveInt = 50
    max_iterations: PositiveInt = 3000
    deterministic: bool = True
    time_budget_ms: PositiveFloat = 50.0
    # obstacle memory (vtr3 costmap queue)
    memory_frames: PositiveInt = 6
    support_radius_m: PositiveFloat = 0.5
    min_support: int = Field(5, ge=0)
    memory_max_age_s: PositiveFloat = 3.0
    blind_radius_m: float = Field(3.0, ge=0.0)
    blind_max_age_s: float = Field(10.0, ge=0.0)
    blind_height_m: float = Field(1.2, gt=0.0, le=20.0)
    """A memory point with a point of its frame within ``support_radius_m`` higher than this
    above the vehicle's ground [m] is not kept in the blind spot: the LiDAR (1.9 m up on the
    default vehicle; its lowest beam passes 1.1 m up at 2 m) still sees such an object beside
    the vehicle, so the queue keeps it while it is there, and a walking pedestrian's trail does
    not hold the robot up."""
    # tracker
    target_speed_mps: PositiveFloat = 1.0
    max_speed_mps: PositiveFloat = 1.5
    max_omega_radps: PositiveFloat = 1.9
    """Limit on the *commanded* yaw rate [rad/s]. The MuJoCo Warthog (250 N m wheels) realises
    ~0.45 of it: 1.9 commanded gives vtr3's ~0.85 rad/s."""
    k_lateral: float = Field(1.0, ge=0.0)
    k_heading: float = Field(1.8, ge=0.0)
    max_accel_mps2: PositiveFloat = 0.5
    yaw_rate_ratio: float = Field(0.45, ge=0.05, le=1.5)
    """Realised / commanded yaw rate the tracker starts from (skid-steer scrub; MuJoCo Warthog
    ~0.45); with ``adapt_slip`` it is re-estimated online while turning."""
    adapt_slip: bool = True
    near_obstacle_speed_mps: PositiveFloat = 0.5
    """Tracker speed [m/s] where the path passes an obstacle at the planner's inflation
    (footprint half-diagonal + margin) or closer; rising linearly to the target speed over
    ``near_obstacle_gap_m`` more clearance (braked to in time, like a curve)."""
    near_obstacle_gap_m: PositiveFloat = 0.8
    """Clearance [m] beyond the planner's inflation from which the full target speed holds."""
    # safety monitor (planner/safety.py): between the tracker and the wheels
    safety_enabled: bool = True
    """Check each wheel command against the obstacle memory; slow down or stop before contact."""
    safety_decel_mps2: float = Field(1.0, le=10.0)
    """Braking deceleration the monitor assumes [m/s^2], in (0, 10]. The MuJoCo Warthog (250 N m
    wheels) brakes at ~8-9 m/s^2 on a (0, 0) command from 1-1.5 m/s (measured); a lower figure
    stops earlier."""
    safety_latency_s: float = Field(0.15, ge=0.0, le=1.0)
    """Command-to-wheel latency plus one control period [s], in [0, 1]."""
    safety_margin_m: float = Field(0.25, ge=0.0, le=0.5)
    """Clearance [m] the footprint rectangle keeps to every obstacle point, in [0, 0.5]: the
    wheels overhang the 1.52 m chassis by 4 cm, a cone's base is ~0.1 m wider than where its
    points lie, plus pose error. (The planner keeps >= 0.47 m: inflation 1.23 m from the
    centre.)"""
    safety_min_speed_mps: float = Field(0.05, ge=0.0, le=0.5)
    """Below this safe speed [m/s] the monitor stops instead of creeping, in [0, 0.5]."""
    safety_release_speed_mps: float = Field(1.0, ge=0.0, le=10.0)
    """After a safety stop, a moving command passes only once its arc is clear for the stopping
    distance at this speed [m/s] (capped at ``max_speed_mps``), in [0, 10]: the robot waits for
    a crossing pedestrian to clear the way instead of creeping after it. 0 = release at once."""

    safety_backoff_s: float = Field(3.0, ge=0.0, le=60.0)
    """Deadlock recovery [s], in [0, 60]: when the monitor has held the robot this long while the
    plan is a detour ("avoid", not "blocked") and no crossing traffic is near, the robot backs
    straight off ``safety_backoff_m`` at 0.2 m/s (the reverse command passes the monitor too),
    then replans: e.g. stopped nose-in to a cone on the wrong side, where neither driving on nor
    turning on the spot keeps the margin. 0 = never back off."""
    safety_backoff_m: float = Field(0.5, gt=0.0, le=5.0)
    """How far [m] the deadlock recovery backs off, in (0, 5]."""

    # yielding to crossing traffic (planner/yielding.py)
    yield_enabled: bool = True
    """Track moving obstacles; slow down so that one crossing the path passes clear of the
    robot, instead of driving around it (false evasions) or braking late (safety stops)."""
    yield_horizon_s: float = Field(5.0, gt=0.0, le=20.0)
    """How far ahead [s] the robot's and the traffic's motion is predicted, in (0, 20]."""
    yield_clearance_m: float = Field(0.4, ge=0.0, le=3.0)
    """Kept between the robot's disc (the footprint's half-diagonal) and a crossing track's
    [m], in [0, 3]."""
    yield_crossing_deg: float = Field(30.0, ge=0.0, le=90.0)
    """A moving track whose velocity makes at least this angle [deg] with the path crosses it
    (yield); one closer to the path's direction is along-path traffic (drive around it)."""
    yield_standing_clearance_m: float = Field(1.0, ge=0.0, le=5.0)
    """A walker who stands (a track that has moved, still now) is kept out of a disc this much
    wider than it [m], in [0, 5] (planner.yielding.standing_hazard)."""
    yield_standing_reach_m: float = Field(3.0, ge=0.0, le=20.0)
    """... and out of the strip in front of it along the way it was heading, this long [m], in
    [0, 20]: the robot passes behind it or waits until it has walked on."""

    @field_validator("safety_decel_mps2")
    @classmethod
    def _positive_decel(cls, v: float) -> float:
        if v <= 0.0:
            raise ValueError(
                f"safety_decel_mps2 must be a positive braking deceleration [m/s^2], got {v}"
            )
        return v

    @model_validator(mode="after")
    def _stopping_fits_window(self) -> PlannerConfig:

        d = stopping_distance(self.max_speed_mps, self.safety_decel_mps2, self.safety_latency_s)
        if d + self.safety_margin_m >= self.window_m:
            raise ValueError(
                f"the safety stopping distance at max_speed_mps={self.max_speed_mps} "
                f"({d:.2f} m = v*safety_latency_s + v^2/(2*safety_decel_mps2), plus the "
                f"{self.safety_margin_m} m margin) must be shorter than window_m={self.window_m}"
            )
        return self
