"""Temporal LaserSAM: tracks across frames and prompts where the tracked objects will be.

The paper's first future-work item. :class:`TemporalLaserSAM` is :class:`~lasersam.LaserSAM`
with a :class:`~lasersam.tracking.Tracker` of its changed instances in the world frame (the
``T_world_map`` each ``detect`` gets; the map frame when None). Each frame:

1. the confirmed tracks' centroids, predicted to the frame's time (at their mean height), go
   to the live sensor frame and become prompts beside the difference prompts
   (:func:`lasersam.prompts.track_prompts`): an object whose 3D difference is too small to
   prompt in this frame (far, partly hidden, seen by few beams) is still asked about;
2. the frame's changed instances, in the world frame, update the tracker: a track whose
   instance's size keeps jumping is dropped as spurious, one whose object left the view is
   kept (predicted on, still prompting when it comes back) until its time to live;
3. the detection reports the confirmed tracks (``Detection.tracks``, the contract's optional
   track output).

The frame's time is ``t`` when ``detect`` is given one, else the frame count times
``period_s`` (frames at a fixed rate).
"""

from __future__ import annotations

from collections.abc import Hashable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lasersam.change import LaserSAM
from lasersam.detection import Detection, TrackedInstance
from lasersam.tracking import Tracker, TrackerConfig
from lasersam.types import PointCloud, invert_pose, transform_points


class TemporalLaserSAM(LaserSAM):
    """LaserSAM with tracks and track prompts (see the module).

    Args:
        config: LaserSAM's (as :class:`~lasersam.LaserSAM`).
        period_s: time between frames when ``detect`` gets no ``t`` [s].
        tracker: the tracker's settings (default :class:`~lasersam.tracking.TrackerConfig`).
        segmenter: as :class:`~lasersam.LaserSAM`.
    """

    def __init__(self, config: Any = None, period_s: float = 1.0 / 3.0,
                 tracker: TrackerConfig | None = None, segmenter: Any = None) -> None:
        super().__init__(config, segmenter=segmenter)
        if not (np.isfinite(period_s) and period_s > 0):
            raise ValueError(f"period_s must be a finite positive number, got {period_s}")
        self.period_s = float(period_s)
        self.tracker = Tracker(tracker)
        self._frames = 0

    def reset(self) -> None:
        """Forget the tracks (a new sequence)."""
        self.tracker.clear()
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
    ) -> Detection:
        """:meth:`LaserSAM.detect` with the tracks' prompts; ``t``: the frame's time [s]."""
        t = self._frames * self.period_s if t is None else float(t)
        self._frames += 1
        T_wm = np.eye(4) if T_world_map is None else np.asarray(T_world_map, np.float64)
        T_world_live = T_wm @ invert_pose(np.asarray(T_cam_map, np.float64)) @ \
            np.asarray(T_cam_live, np.float64)
        pred = [np.r_[k.predict(t), k.z] for k in self.tracker.confirmed()]
        prompts_at = transform_points(invert_pose(T_world_live), np.array(pred).reshape(-1, 3))
        if track_points is not None:
            prompts_at = np.vstack([prompts_at, np.asarray(track_points, np.float64)])
        det = super().detect(map_cloud, live_cloud, T_cam_map, T_cam_live, map_key,
                             no_return_dirs, T_world_map, pose_sigma, prompts_at)
        xyz = np.asarray(live_cloud.xyz, np.float64) if len(det.changed) else np.zeros((0, 3))
        world = [transform_points(T_world_live, xyz[inst.points]) for inst in det.instances]
        nonempty = [i for i, w in enumerate(world) if len(w)]
        self.tracker.update([world[i] for i in nonempty], t)
        of_track = {tid: nonempty[i] for tid, i in self.tracker.assignment.items()}
        det.tracks = [TrackedInstance(k.id, of_track.get(k.id, -1), k.centroid, k.velocity,
                                      k.extent, k.age, k.hits, k.misses)
                      for k in self.tracker.confirmed()]
        return det


def temporal_lasersam(context: Any) -> TemporalLaserSAM:
    """Factory (:mod:`lasersam.detectors`, spec ``lasersam.temporal:temporal_lasersam``).

    The context's ``[perception]`` with LaserSAM's 3D prompts; option ``period_s`` (default
    1/3 s: the loop's 3 Hz perception), the frame period when ``detect`` gets no ``t``.
    """
    cfg = context.perception.model_copy(update={"method": "lasersam", "prompts": "3d"})
    period = float(dict(context.options).get("period_s", 1.0 / 3.0))
    return TemporalLaserSAM(cfg, period_s=period)
