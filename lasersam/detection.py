"""The detection result shared by LaserSAM and the baselines, and back-projection."""

from __future__ import annotations

import weakref
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from lasersam.align import Alignment
from lasersam.views import VirtualView

STAGES = ("self_check", "render", "prompts", "segment", "compare", "total")


@dataclass(frozen=True, eq=False)
class ChangeInstance:
    """One changed object.

    Attributes:
        points: (M,) int64 indices of its live points.
        mask: (H, W) bool image mask (live view) or None.
        prompt: (2,) int64 (x, y) prompt pixel, or None (baselines).
        iou: live/map mask IoU at the prompt (NaN for baselines).
        area_fraction: live mask area / image area.
        off_map_fraction: fraction of ``points`` farther than the threshold from the map
            (NaN when not computed).
    """

    points: NDArray[np.int64]
    mask: NDArray[np.bool_] | None = None
    prompt: NDArray[np.int64] | None = None
    iou: float = float("nan")
    area_fraction: float = float("nan")
    off_map_fraction: float = float("nan")


@dataclass(frozen=True, eq=False)
class TrackedInstance:
    """One track a temporal detector reports (an optional output of the contract).

    Attributes:
        id: the track's id, unique over the sequence (>= 1).
        instance: index into the frame's ``instances`` of its instance, -1 when it was not
            seen in this frame (kept until its time to live).
        centroid, velocity: (2,) world frame (``T_world_map``'s) [m], [m/s].
        extent: its newest instance's bounding-box diagonal [m].
        age: seconds since its first hit; hits, misses: frames seen / missed since the last hit.
        moved: it has moved (:mod:`lasersam.tracking`): a walker, who may walk on when it
            stands; a detector that cannot tell leaves it False.
        heading: (2,) unit vector of its last velocity at walking speed, kept while it stands
            (zeros: none).
    """

    id: int
    instance: int
    centroid: NDArray[np.float64]
    velocity: NDArray[np.float64]
    extent: float = 0.0
    age: float = 0.0
    hits: int = 1
    misses: int = 0
    moved: bool = False
    heading: NDArray[np.float64] = field(default_factory=lambda: np.zeros(2))


@dataclass(eq=False)
class Detection:
    """Output of one ``detect`` call.

    Attributes:
        method: ``lasersam``, ``pixel_baseline`` or ``3d_baseline``.
        changed: (N_live,) bool, live point detected as changed.
        in_view: (N_live,) bool, live point projects into the virtual camera.
        instances: changed objects.
        live_view, map_view: the rendered views (``live_image`` / ``map_image`` are their RGB).
        prompts: (k, 2) int64 (x, y) prompts.
        live_masks, map_masks: (k, H, W) bool masks at the prompts.
        ious: (k,) float mask IoUs; mask_changed: (k,) bool decision per prompt.
        timings: per-stage wall time [ms]: render, prompts, segment, compare, total.
        reason: why the result is empty (empty cloud, nothing in view), else None.
        removed: (N_map,) bool, map point of an object that is gone (live rays passed
            through it; :mod:`lasersam.visibility`), or None when not computed.
        removed_instances: removed objects; their ``points`` index the map cloud.
        off_map: (N_live,) bool, live point off the map by the detector's 3D evidence (3D
            difference beyond ``diff_threshold_m``, or a short return of the visibility test,
            less revealed returns), or None when not computed (pixel baseline).
        tracks: a temporal detector's confirmed tracks after this frame
            (:class:`TrackedInstance`), or None (a single-frame detector).
        track_prompts: how many of the last ``prompts`` came from tracks (LaserSAM's
            ``track_points``).
        alignment: LaserSAM's self-check of the map-to-live pose
            (:class:`lasersam.align.Alignment`), or None when it did not run.
    """

    method: str
    changed: NDArray[np.bool_]
    in_view: NDArray[np.bool_]
    instances: list[ChangeInstance] = field(default_factory=list)
    live_view: VirtualView | None = None
    map_view: VirtualView | None = None
    prompts: NDArray[np.int64] = field(default_factory=lambda: np.zeros((0, 2), np.int64))
    live_masks: NDArray[np.bool_] | None = None
    map_masks: NDArray[np.bool_] | None = None
    ious: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    mask_changed: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(0, bool))
    timings: dict[str, float] = field(default_factory=lambda: dict.fromkeys(STAGES, 0.0))
    reason: str | None = None
    removed: NDArray[np.bool_] | None = None
    removed_instances: list[ChangeInstance] = field(default_factory=list)
    off_map: NDArray[np.bool_] | None = None
    tracks: list[TrackedInstance] | None = None
    track_prompts: int = 0
    alignment: Alignment | None = None

    @property
    def live_image(self) -> NDArray[np.uint8] | None:
        """(H, W, 3) uint8 RGB live image (None if not rendered)."""
        return None if self.live_view is None else self.live_view.rgb

    @property
    def map_image(self) -> NDArray[np.uint8] | None:
        """(H, W, 3) uint8 RGB map image (None if not rendered)."""
        return None if self.map_view is None else self.map_view.rgb

    @property
    def changed_indices(self) -> NDArray[np.int64]:
        """(M,) int64 indices of changed live points."""
        return np.flatnonzero(self.changed)


def empty_detection(method: str, n_live: int, reason: str, **kw: object) -> Detection:
    """A defined empty result: nothing changed, with the reason."""
    return Detection(method, np.zeros(n_live, bool), np.zeros(n_live, bool), reason=reason,
                     **kw)  # type: ignore[arg-type]


def backproject_mask(
    mask: NDArray[np.bool_], view: VirtualView, depth_tolerance_m: float
) -> NDArray[np.int64]:
    """Live points of an image mask: (M,) int64 indices, ascending.

    A point counts when its pixel is in ``mask`` and holds a real measurement (interpolated
    pixels never count) and its camera z is within ``depth_tolerance_m`` [m] of that pixel's
    nearest point, so points of the same surface sharing the pixel count but the background
    hidden behind it does not. The points passing the depth test do not depend on the mask:
    they are found once per view and tolerance (cached), and each mask only selects among them.
    """
    near, near_pix = _surface_points(view, depth_tolerance_m)
    return near[(mask & view.valid).reshape(-1)[near_pix]]


_SURFACE: weakref.WeakKeyDictionary[VirtualView, tuple[float, NDArray, NDArray]] = \
    weakref.WeakKeyDictionary()


def _surface_points(view: VirtualView, depth_tolerance_m: float
                    ) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """(in-view points within the tolerance of their pixel's nearest point, their pixels)."""
    hit = _SURFACE.get(view)
    if hit is not None and hit[0] == depth_tolerance_m:
        return hit[1], hit[2]
    pix = view.point_pixel
    sel = np.flatnonzero(pix >= 0)
    z_near = view.xyz_cam[..., 2].reshape(-1)[pix[sel]]
    near = sel[view.point_depth[sel] <= z_near + depth_tolerance_m]
    out = (near, pix[near])
    _SURFACE[view] = (depth_tolerance_m, *out)
    return out
