"""The rows of Table I: which detector, prompts and segmenter each one runs."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from lasersam.config import LaserSAMConfig


class EvaluationError(ValueError):
    """Bad evaluation input (no frames, an unknown segmenter, a teach record without vertices)."""


@dataclass(frozen=True)
class MethodSpec:
    """One row of Table I: which detector and prompts, and (optionally) which segmenter.

    ``segmenter`` None keeps the scenario's perception segmenter (``geometric`` by default).
    ``overrides``: further ``[perception]`` settings of this row as (dotted key, value) pairs,
    e.g. ``(("visibility.enabled", False),)``; they win over the scenario's.
    ``detector``: a method spec (:mod:`lasersam.detectors.registry`, e.g. ``dufomap`` or
    ``pkg.mod:factory``) built by its factory instead of ``LaserSAM`` (:func:`detector_method`);
    its factory gets the scenario's ``[perception]`` as it is.
    """

    key: str
    label: str
    method: str
    prompts: str
    segmenter: str | None = None
    overrides: tuple[tuple[str, Any], ...] = ()
    detector: str | None = None

    def config(self, base: LaserSAMConfig, checkpoint: str | None = None) -> LaserSAMConfig:
        """``base`` (the scenario's ``[perception]``) with this row's method/prompts/segmenter."""
        if self.detector is not None:  # a factory's row: the scenario's section as it is
            return base
        data = base.model_dump()
        data.update(method=self.method, prompts=self.prompts)
        if self.segmenter is not None:
            data["segmenter"] = self.segmenter
            if checkpoint is not None:
                data["checkpoint"] = checkpoint
        for dotted, value in self.overrides:
            *parents, leaf = dotted.split(".")
            node = data
            for part in parents:
                node = node[part]
            node[leaf] = value
        return LaserSAMConfig.model_validate(data)


# The paper's LaserSAM: no visibility evidence, no removed objects, large masks rejected, no
# cut of masks back to their evidence, changed points from the masks only.
PAPER_LASERSAM: tuple[tuple[str, Any], ...] = (
    ("visibility.enabled", False),
    ("visibility.removed", False),
    ("large_masks", "reject"),
    ("keep_3d_evidence", False),
    ("pose_margin_sigmas", 0.0),  # nor tolerances that widen with the pose uncertainty
    ("self_check.enabled", False),  # nor its own registration of the pose (lasersam.align)
    ("surface_radius_m", 0.0),  # nor the surface test between sparse rings
)


TABLE_METHODS: tuple[MethodSpec, ...] = (
    MethodSpec("pixel_baseline", "Pixel Difference Baseline", "pixel_baseline", "pixel"),
    MethodSpec("lasersam_pixel", "LaserSAM with Pixel Difference Prompts + visibility evidence",
               "lasersam", "pixel"),
    MethodSpec("3d_baseline", "3D Difference Baseline", "3d_baseline", "3d"),
    MethodSpec("lasersam_3d_paper", "LaserSAM with 3D Difference Prompts (paper: no visibility)",
               "lasersam", "3d", overrides=PAPER_LASERSAM),
    MethodSpec("lasersam_3d", "LaserSAM with 3D Difference Prompts + visibility evidence",
               "lasersam", "3d"),
)


SEGMENTER_LABELS = {"mobile_sam": "MobileSAM", "mobile_sam_eager": "MobileSAM eager",
                    "geometric": "geometric"}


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


# The ablation "what do the masks add over the 3D and free-space evidence" (LaserSAM, 3D
# prompts): how a changed mask is cut back to its evidence, with and without the visibility
# (free-space) evidence. "cut_all" with visibility is the default row (lasersam_3d).
ABLATION_CUTS: dict[str, tuple[str, tuple[tuple[str, Any], ...]]] = {
    "cut_all": ("every changed mask cut to its evidence",
                (("large_masks", "cut"), ("cut_masks", "all"))),
    "cut_large": ("only large masks cut", (("large_masks", "cut"), ("cut_masks", "large"))),
    "no_cut": ("masks not cut (large ones rejected, as the paper)", (("large_masks", "reject"),)),
}
ABLATION_VISIBILITY: dict[str, tuple[str, tuple[tuple[str, Any], ...]]] = {
    "vis": ("visibility on", ()),
    "no_vis": ("visibility off", (("visibility.enabled", False), ("visibility.removed", False),
                                  ("keep_3d_evidence", False))),
}


def ablation_methods(segmenters: Sequence[str]) -> list[MethodSpec]:
    """The ablation rows (:data:`ABLATION_CUTS` x :data:`ABLATION_VISIBILITY`) per segmenter.

    Keys are ``ablation_<segmenter>_<cut>_<visibility>``, e.g. ``ablation_mobile_sam_no_cut_vis``.
    """
    rows = []
    for seg in dict.fromkeys(segmenters):  # each segmenter once, in the order given
        name = SEGMENTER_LABELS.get(seg, seg)
        for cut, (cut_label, cut_over) in ABLATION_CUTS.items():
            for vis, (vis_label, vis_over) in ABLATION_VISIBILITY.items():
                rows.append(MethodSpec(
                    f"ablation_{seg}_{cut}_{vis}",
                    f"Ablation, LaserSAM-3D ({name}): {cut_label}, {vis_label}",
                    "lasersam", "3d", seg, cut_over + vis_over,
                ))
        rows.append(MethodSpec(  # the default, but on the pose it is handed
            f"ablation_{seg}_no_self_check",
            f"Ablation, LaserSAM-3D ({name}): no self-check (the pose as handed)",
            "lasersam", "3d", seg, (("self_check.enabled", False),)))
    return rows


# the temporal LaserSAM-3D (lasersam.temporal: tracks and track prompts), by its factory
TEMPORAL_METHOD = MethodSpec("lasersam_3d_temporal",
                             "LaserSAM-3D temporal (tracks + track prompts)", "lasersam", "3d",
                             detector="lasersam.temporal:temporal_lasersam")


def detector_method(spec: str) -> MethodSpec:
    """The row of a detector named by a method spec (``--method``): key and label from it."""
    from lasersam.detectors import method_key, parse_spec

    ms = parse_spec(spec)  # DetectorSpecError (one line) on a malformed spec
    label = f"{DETECTOR_LABELS.get(ms.target, ms.target)} ({'--method ' + ms.text})"
    return MethodSpec(method_key(ms), label, ms.text, "-", detector=ms.text)


DETECTOR_LABELS = {"dufomap": "DUFOMap (Duberg et al., RA-L 2024)"}
