"""Baselines of the paper's Table I, with LaserSAM's call shape and output.

* pixel difference: pixels where || rgb_live - rgb_map || > ``pixel_threshold`` (0-441 RGB
  distance, default 60) that hold a real live measurement are changed; 8-connected pixel
  groups are the instances; their live points are back-projected like LaserSAM's masks.
* 3D difference: a live point in the camera view is changed when its nearest map point is
  farther than ``diff_threshold_m`` (default 0.3 m, above the sim's pose/range noise and
  below the smallest inserted object); radius-graph components (``cluster_radius_m``) are the
  instances.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from lasersam.detection import ChangeInstance, backproject_mask
from lasersam.prompts import Diff3D, pixel_difference
from lasersam.views import VirtualView


def pixel_baseline(
    live: VirtualView, map_view: VirtualView, threshold: float, depth_tolerance_m: float
) -> tuple[NDArray[np.bool_], list[ChangeInstance]]:
    """-> ((N_live,) bool changed, instances) from the image difference."""
    changed_px = (pixel_difference(live, map_view) > threshold) & live.valid
    n = len(live.point_pixel)
    changed = np.zeros(n, bool)
    inst: list[ChangeInstance] = []
    if not changed_px.any():
        return changed, inst
    n_lab, lab = cv2.connectedComponents(changed_px.astype(np.uint8), connectivity=8)
    area = float(lab.size)
    for k in range(1, n_lab):
        m = lab == k
        pts = backproject_mask(m, live, depth_tolerance_m)
        changed[pts] = True
        inst.append(ChangeInstance(pts, m, area_fraction=float(m.sum()) / area))
    return changed, inst


def diff3d_baseline(diff: Diff3D, n_live: int) -> tuple[NDArray[np.bool_], list[ChangeInstance]]:
    """-> ((N_live,) bool changed, instances) from a 3D difference."""
    changed = diff.off_map(n_live)
    inst = [ChangeInstance(c, off_map_fraction=1.0) for c in diff.components]
    return changed, inst
