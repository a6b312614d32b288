"""Planner and tracker configuration (the simulator embeds it as ``[planner]``)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, PositiveFloat, PositiveInt


class PlannerConfig(BaseModel):
    """Corridor planner + obstacle memory + tracker settings. Every field has a default."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    # planner
    algorithm: Literal["bitstar", "rrtstar", "informed_rrtstar"] = "bitstar"
    q_max_m: PositiveFloat = 2.5
    window_m: PositiveFloat = 14.0
    alpha: float = Field(0.3, ge=0.0)
    footprint_length_m: PositiveFloat = 1.52
    footprint_width_m: PositiveFloat = 1.38
    margin_m: float = Field(0.2, ge=0.0)
    grid_resolution_m: float = Field(0.1, gt=0.0, le=0.5)
    stop_buffer_m: float = Field(0.5, ge=0.0)
    rejoin_m: PositiveFloat = 4.0
    outside_tol_m: float = Field(0.5, ge=0.0)
    seed: int = 0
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
    # tracker
    target_speed_mps: PositiveFloat = 1.0
    max_speed_mps: PositiveFloat = 1.5
    max_omega_radps: PositiveFloat = 0.85
    k_lateral: float = Field(1.0, ge=0.0)
    k_heading: float = Field(1.8, ge=0.0)
    max_accel_mps2: PositiveFloat = 0.5
    yaw_rate_ratio: float = Field(1.0, ge=0.05, le=1.5)
    adapt_slip: bool = True
