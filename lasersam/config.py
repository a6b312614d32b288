"""LaserSAM configuration (one typed section; the simulator embeds it as ``[perception]``)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict


class LaserSAMConfig(BaseModel):
    """Change-detection settings. Owned by the perception library; extended there."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    method: Literal["lasersam", "pixel_baseline", "3d_baseline"] = "lasersam"
    segmenter: str = "geometric"
    prompts: Literal["3d", "pixel"] = "3d"
    checkpoint: str | None = None
