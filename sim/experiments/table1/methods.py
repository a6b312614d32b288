"""The rows of Table I: which detector, prompts and segmenter each one runs."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from lasersam.config import LaserSAMConfig


class EvaluationError(ValueError):
    """Bad evaluation input (no frames, an unknown segmenter, a teach record without vertices)."""


@dataclass(frozen=True)
class MethodSpec:
    """One row of Table I: which detector and prompts, and (optionally) which segmenter.

    ``segmenter`` None keeps the scenario's perception segmenter (``geometric`` by default).
    """

    key: str
    label: str
    method: str
    prompts: str
    segmenter: str | None = None

    def config(self, base: LaserSAMConfig, checkpoint: str | None = None) -> LaserSAMConfig:
        """``base`` (the scenario's ``[perception]``) with this row's method/prompts/segmenter."""
        update: dict[str, Any] = {"method": self.method, "prompts": self.prompts}
        if self.segmenter is not None:
            update["segmenter"] = self.segmenter
            if checkpoint is not None:
                update["checkpoint"] = checkpoint
        return LaserSAMConfig.model_validate({**base.model_dump(), **update})


TABLE_METHODS: tuple[MethodSpec, ...] = (
    MethodSpec("pixel_baseline", "Pixel Difference Baseline", "pixel_baseline", "pixel"),
    MethodSpec("lasersam_pixel", "LaserSAM with Pixel Difference Prompts", "lasersam", "pixel"),
    MethodSpec("3d_baseline", "3D Difference Baseline", "3d_baseline", "3d"),
    MethodSpec("lasersam_3d", "LaserSAM with 3D Difference Prompts", "lasersam", "3d"),
)


SEGMENTER_LABELS = {"mobile_sam": "MobileSAM", "mobile_sam_eager": "MobileSAM eager"}


def sam_methods(segmenter: str) -> tuple[MethodSpec, MethodSpec]:
    """The two extra rows with a SAM segmenter (pixel and 3D prompts)."""
    name = SEGMENTER_LABELS.get(segmenter) or segmenter.replace("_", "-").upper().replace(
        "SAM-", "SAM ")
    return (
        MethodSpec(
            "lasersam_sam_pixel",
            f"LaserSAM ({name}), pixel prompts",
            "lasersam",
            "pixel",
            segmenter,
        ),
        MethodSpec(
            "lasersam_sam_3d", f"LaserSAM ({name}), 3D prompts", "lasersam", "3d", segmenter
        ),
    )
