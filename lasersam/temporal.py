"""Temporal LaserSAM: tracks across frames and prompts where the tracked objects will be.

The paper's first future-work item. :class:`TemporalLaserSAM` is :class:`~lasersam.LaserSAM`
with a :class:`~lasersam.tracking.Tracker` of its changed instances in the world frame (the
``T_world_map`` each ``detect`` gets; the map frame when None). Each frame:

1. the confirmed tracks' centroids (of tracks with ``prompt_min_hits`` hits, and not found by
   their own prompt alone ``max_bridge`` frames in a row), predicted to the frame's time (at
   their mean height), go to the live sensor frame and become prompts beside the difference
   prompts
   (:func:`lasersam.prompts.track_prompts`): an object whose 3D difference is too small to
   prompt in this frame (far, partly hidden, seen by few beams) is still asked about;
2. a track prompt's instance that repeats a difference prompt's is dropped
   (:func:`drop_track_duplicates`), and so is one that fits no track that asked (far from
   every prediction, or of another size: :func:`consistent_with_tracks`); the frame's
   changed instances, in the world frame, update the tracker: a track whose instance's size
   keeps jumping is dropped as spurious, one whose object left the view is kept (predicted
   on, still prompting when it comes back) until its time to live;
3. the detection reports the confirmed tracks (``Detection.tracks``, the contract's optional
   track output); ``timings["track"]`` is this module's own work (predicting the tracks'
   prompts, dropping duplicates, the tracker's update) [ms], added to ``total`` (the track
   prompts' segmentation is in LaserSAM's ``segment``).

The frame's time is ``t`` when ``detect`` is given one, else the frame count times
``period_s`` (frames at a fixed rate).
"""

from __future__ import annotations

import functools
import time
from collections.abc import Hashable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lasersam.change import LaserSAM
from lasersam.detection import Detection, TrackedInstance
from lasersam.tracking import Track, Tracker, TrackerConfig
from lasersam.types import PointCloud, invert_pose, transform_points
from lasersam.views import VirtualView


class TemporalLaserSAM(LaserSAM):
    """LaserSAM with tracks and track prompts (see the module).

    Args:
        config: LaserSAM's (as :class:`~lasersam.LaserSAM`).
        period_s: time between frames when ``detect`` gets no ``t`` [s].
        tracker: the tracker's settings (default :class:`~lasersam.tracking.TrackerConfig`).
        segmenter: as :class:`~lasersam.LaserSAM`.
        prompt_min_hits: a confirmed track prompts once it has this many hits.
        max_bridge: a track found by its own prompt alone this many frames in a row prompts
            no more until a difference prompt finds it again (a false alarm does not keep
            itself alive).
    """

    def __init__(self, config: Any = None, period_s: float = 1.0 / 3.0,
                 tracker: TrackerConfig | None = None, segmenter: Any = None,
                 prompt_min_hits: int = 3, max_bridge: int = 3) -> None:
        super().__init__(config, segmenter=segmenter)
        if not (np.isfinite(period_s) and period_s > 0):
            raise ValueError(f"period_s must be a finite positive number, got {period_s}")
        self.period_s = float(period_s)
        self.tracker = Tracker(tracker)
        self.prompt_min_hits, self.max_bridge = int(prompt_min_hits), int(max_bridge)
        self._bridged: dict[int, int] = {}  # track id -> frames in a row found by its prompt only
        self._frames = 0

    def reset(self) -> None:
        """Forget the tracks (a new sequence)."""
        self.tracker.clear()
        self._bridged.clear()
        self._frames = 0

    def detect(
        self,
        map_cloud: PointCloud,
        live_cloud: PointCloud,
        T_cam_map: NDArray,
        T_cam_live: NDArray,
        map_key: Hashable | None = None,
        no_return_dirs: NDArray | None = None,
        T_world_map: NDArray | None = None,
        pose_sigma: tuple[float, float] | None = None,
        track_points: NDArray | None = None,
        t: float | None = None,
        pose_cov: NDArray | None = None,
    ) -> Detection:
        """:meth:`LaserSAM.detect` with the tracks' prompts; ``t``: the frame's time [s]."""
        t0 = time.perf_counter()
        t = self._frames * self.period_s if t is None else float(t)
        self._frames += 1
        T_wm = np.eye(4) if T_world_map is None else np.asarray(T_world_map, np.float64)
        T_world_live = T_wm @ invert_pose(np.asarray(T_cam_map, np.float64)) @ \
            np.asarray(T_cam_live, np.float64)
        asked = [k for k in self.tracker.confirmed()
                 if k.hits >= self.prompt_min_hits and self._bridged.get(k.id, 0) < self.max_bridge]
        pred = np.array([np.r_[k.predict(t), k.z] for k in asked]).reshape(-1, 3)
        prompts_at = transform_points(invert_pose(T_world_live), pred)
        if track_points is not None:
            prompts_at = np.vstack([prompts_at, np.asarray(track_points, np.float64)])
        t1 = time.perf_counter()
        det = super().detect(map_cloud, live_cloud, T_cam_map, T_cam_live, map_key=map_key,
                             no_return_dirs=no_return_dirs, T_world_map=T_world_map,
                             pose_sigma=pose_sigma, track_points=prompts_at,
                             pose_cov=pose_cov)
        t2 = time.perf_counter()
        from_track = drop_track_duplicates(det)
        xyz = np.asarray(live_cloud.xyz, np.float64) if len(det.changed) else np.zeros((0, 3))
        world = [transform_points(T_world_live, xyz[inst.points]) for inst in det.instances]
        cfg = self.tracker.config
        keep = consistent_with_tracks(world, from_track, pred[:, :2],
                                      np.array([k.extent for k in asked]), cfg.gate_m,
                                      cfg.max_size_ratio)
        if not all(keep):
            from_track = drop_instances(det, keep, from_track)
            world = [w for w, ok in zip(world, keep, strict=True) if ok]
        nonempty = [i for i, w in enumerate(world) if len(w)]
        view = det.live_view
        seen = None if view is None else functools.partial(
            place_seen_empty, view, np.asarray(T_cam_live, np.float64) @ invert_pose(T_world_live))
        self.tracker.update([world[i] for i in nonempty], t, seen)
        of_track = {tid: nonempty[i] for tid, i in self.tracker.assignment.items()}
        alive = {k.id for k in self.tracker.tracks}
        self._bridged = {tid: (self._bridged.get(tid, 0) + 1 if from_track[i] else 0)
                         for tid, i in of_track.items()} | \
            {tid: n for tid, n in self._bridged.items() if tid in alive and tid not in of_track}
        det.tracks = [TrackedInstance(k.id, of_track.get(k.id, -1), k.centroid, k.velocity,
                                      k.extent, k.age, k.hits, k.misses, k.moved,
                                      k.heading.copy())
                      for k in self.tracker.confirmed()]
        track_ms = ((t1 - t0) + (time.perf_counter() - t2)) * 1e3
        det.timings = {**det.timings, "track": track_ms,
                       "total": det.timings.get("total", 0.0) + track_ms}
        return det


def drop_track_duplicates(det: Detection, share: float = 0.5) -> list[bool]:
    """Drop (in place) the instances of track prompts that repeat a difference prompt's.

    Returns, per instance kept, whether a track prompt found it.

    A track prompt's instance sharing at least ``share`` of its points with an instance of a
    difference prompt is the same object asked about twice: it goes, and its points that no
    other instance holds are no longer changed (a track prompt's mask, never cut back to the
    3D evidence, may leak into the ground). A track prompt's instance that repeats nothing is
    an object the difference prompts missed in this frame: it stays.
    """
    n_diff = len(det.prompts) - det.track_prompts
    if det.track_prompts == 0 or not det.instances:
        return [False] * len(det.instances)
    from_track = {tuple(p) for p in det.prompts[n_diff:].tolist()}
    is_track = [inst.prompt is not None and tuple(np.asarray(inst.prompt).tolist()) in from_track
                for inst in det.instances]
    diff_pts = [inst.points for inst, t in zip(det.instances, is_track, strict=True) if not t]
    ref = np.unique(np.concatenate(diff_pts)) if diff_pts else np.zeros(0, np.int64)
    keep = [not (t and len(inst.points) and np.isin(inst.points, ref).mean() >= share)
            for inst, t in zip(det.instances, is_track, strict=True)]
    return is_track if all(keep) else drop_instances(det, keep, is_track)


def place_seen_empty(view: VirtualView, T_cam_world: NDArray, track: Track,
                     margin_m: float = 0.3, ground_m: float = 0.2, min_rays: int = 5,
                     share: float = 0.8, below_m: float = 2.0) -> bool:
    """Whether the live view sees the place where ``track`` was first seen empty.

    The place is the column over the first instance's footprint (its first centroid and
    radius, world frame), from ``below_m`` under its lowest point (a first instance seen from
    afar may be a head alone) to its highest, projected into ``view`` (``T_cam_world``: world
    to camera). Of the view's measured pixels there, the rays that reached the place (range
    beyond its near side less ``margin_m``) tell: one that went on beyond its far side (plus
    ``margin_m``), or hit the ground inside it (within ``ground_m`` of the lowest return inside
    it), saw it empty; one that hit something else inside it saw it occupied. At least
    ``min_rays`` must have reached it and at least ``share`` of them seen it empty. A place out
    of view, behind the camera, or reached by too few rays is not seen empty (unknown is not
    empty).
    """
    (cx, cy), r = track.first_xy, max(track.first_radius_m, 0.1)
    zlo, zhi = track.first_z
    box = np.array([[cx + dx, cy + dy, z] for dx in (-r, r) for dy in (-r, r)
                    for z in (zlo - below_m, max(zhi, zlo + 0.1))])
    cam = transform_points(T_cam_world, box)
    if (cam[:, 2] <= 0.1).any():
        return False
    u, v = view.camera.project(cam)
    h, w = view.valid.shape
    u0, u1 = max(int(np.floor(u.min())), 0), min(int(np.ceil(u.max())), w)
    v0, v1 = max(int(np.floor(v.min())), 0), min(int(np.ceil(v.max())), h)
    if u0 >= u1 or v0 >= v1:
        return False
    valid = view.valid[v0:v1, u0:u1]
    rng = view.range_m[v0:v1, u0:u1][valid].astype(np.float64)
    d = float(np.linalg.norm(transform_points(T_cam_world,
                                              np.array([[cx, cy, 0.5 * (zlo + zhi)]]))))
    reached = rng > d - r - margin_m
    if int(reached.sum()) < min_rays:
        return False
    beyond = rng[reached] > d + r + margin_m
    z = transform_points(invert_pose(T_cam_world),
                         view.xyz_cam[v0:v1, u0:u1][valid][reached].astype(np.float64))[:, 2]
    ground = ~beyond & (z <= (z[~beyond].min() if (~beyond).any() else 0.0) + ground_m)
    return bool((beyond | ground).mean() >= share)


MIN_TRACK_EXTENT_M = 0.3  # the smallest extent a track prompt's mask is compared with [m]


def consistent_with_tracks(world: list[NDArray], from_track: list[bool], pred_xy: NDArray,
                           extents: NDArray, gate_m: float, max_size_ratio: float) -> list[bool]:
    """Per instance, whether it stays: a track prompt's instance must fit a track that asked.

    ``world``: each instance's (P, 3) world points; ``from_track``: found by a track prompt
    alone; ``pred_xy`` (K, 2), ``extents`` (K,): the asking tracks' predicted centroids and
    extents [m]. A track prompt's instance stays when some asking track's prediction lies
    within ``gate_m`` of its centroid and its extent is at most ``max_size_ratio`` times the
    track's (at least :data:`MIN_TRACK_EXTENT_M`): a prompt that the pose error or the
    object's motion put beside the object segments what is there (the ground, a wall), a
    mask of another size, not the object (the paper: masks inconsistent over time are
    spurious). Difference prompts' instances always stay.
    """
    out = []
    for w, tracked in zip(world, from_track, strict=True):
        if not tracked or not len(w):
            out.append(True)
            continue
        c = w[:, :2].mean(axis=0)
        ext = float(np.hypot(*np.ptp(w[:, :2], axis=0)))
        near = np.hypot(*(pred_xy - c).T) <= gate_m
        fits = ext <= max_size_ratio * np.maximum(extents, MIN_TRACK_EXTENT_M)
        out.append(bool(np.any(near & fits)))
    return out


def drop_instances(det: Detection, keep: list[bool], flags: list[bool]) -> list[bool]:
    """Drop (in place) the instances not kept; their points no other holds are unchanged.

    Returns ``flags`` of the instances kept.
    """
    gone = [inst for inst, ok in zip(det.instances, keep, strict=True) if not ok]
    det.instances = [inst for inst, ok in zip(det.instances, keep, strict=True) if ok]
    for inst in gone:
        det.changed[inst.points] = False
    for inst in det.instances:
        det.changed[inst.points] = True
    return [f for f, ok in zip(flags, keep, strict=True) if ok]


def temporal_lasersam(context: Any) -> TemporalLaserSAM:
    """Factory (:mod:`lasersam.detectors`, spec ``lasersam.temporal:temporal_lasersam``).

    The context's ``[perception]`` with LaserSAM's 3D prompts; option ``period_s`` (default
    1/3 s: the loop's 3 Hz perception), the frame period when ``detect`` gets no ``t``.
    """
    cfg = context.perception.model_copy(update={"method": "lasersam", "prompts": "3d"})
    period = float(dict(context.options).get("period_s", 1.0 / 3.0))
    return TemporalLaserSAM(cfg, period_s=period)
