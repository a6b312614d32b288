"""Planner and tracker configuration (one typed section; the simulator embeds it as ``[planner]``)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict


class PlannerConfig(BaseModel):
    """Corridor planner + tracker settings. Owned by the planner package; extended there."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    algorithm: Literal["bitstar", "rrtstar", "informed_rrtstar"] = "bitstar"
    q_max_m: float = 2.5
    target_speed_mps: float = 1.0
