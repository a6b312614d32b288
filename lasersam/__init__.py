"""LaserSAM: LiDAR change detection through virtual camera views (no mujoco, no ompl).

``from lasersam import LaserSAM, PointCloud``;
``LaserSAM(config).detect(map_cloud, live_cloud, T_cam_map, T_cam_live) -> Detection``.
torch is imported only by the SAM segmenter backends.
"""

from lasersam.align import Alignment, SelfCheck
from lasersam.change import LaserSAM, mask_iou
from lasersam.config import LaserSAMConfig
from lasersam.crop import crop_to_path, project_onto_polyline
from lasersam.detection import ChangeInstance, Detection
from lasersam.metrics import (
    Corridor,
    MetricsAccumulator,
    confusion,
    corridor_mask,
    pointwise_metrics,
    scores,
)
from lasersam.segmenters import SEGMENTERS, Segmenter, SegmenterUnavailable, make_segmenter
from lasersam.sensor import BeamPattern, sensor_tolerances
from lasersam.types import (
    LaserSAMError,
    PinholeCamera,
    PointCloud,
    T_cam_vehicle,
    check_pose,
    invert_pose,
    make_pose,
    transform_points,
    vertex_camera_poses,
)
from lasersam.views import VirtualView, render_virtual_view

__all__ = [
    "SEGMENTERS",
    "Alignment",
    "BeamPattern",
    "SelfCheck",
    "sensor_tolerances",
    "ChangeInstance",
    "Detection",
    "LaserSAM",
    "LaserSAMConfig",
    "LaserSAMError",
    "MetricsAccumulator",
    "PinholeCamera",
    "PointCloud",
    "Segmenter",
    "SegmenterUnavailable",
    "T_cam_vehicle",
    "VirtualView",
    "check_pose",
    "Corridor",
    "confusion",
    "corridor_mask",
    "scores",
    "crop_to_path",
    "invert_pose",
    "make_pose",
    "make_segmenter",
    "mask_iou",
    "pointwise_metrics",
    "project_onto_polyline",
    "render_virtual_view",
    "transform_points",
    "vertex_camera_poses",
]
