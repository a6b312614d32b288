"""Change detection on the robot: LaserSAM against the teach map, the obstacle gate, latency.

One perception frame (:meth:`ChangeDetection.detect`): the map cloud is the submap of the
localizer's current teach vertex (in the vertex frame, one object per vertex so that the
detector's nearest-neighbour index of it is built once), seen through the camera chain
``T_cam_map = T_cam_sensor @ inv(T_world_sensor_est) @ T_world_vertex``; the live cloud is the
deskewed part of the scan inside the camera's frustum (:func:`sim.robot.preprocess.camera_points`),
and the detector's answers are scattered back to the whole scan. With ``[perception] camera_at =
"vertex"`` the camera is the same mount on the vertex's taught sensor
(:func:`lasersam.types.vertex_camera_poses`): the map view is then the same for every frame at
a vertex (MobileSAM's content cache encodes it once) and the live scan is seen from there.

Obstacle gate (:meth:`ChangeDetection.obstacle_points`): a changed point that lies on the
taught map (within the detector's 3D threshold, e.g. ground a mask leaked into) is not an
obstacle, unless the detector's own evidence calls it off the map (``Detection.off_map``: a
short return of the visibility test, in front of the map's surface along its ray; a 0.3 m
cone's points all lie within the 3D threshold of the map's ground); the rest go to the world
frame through the estimated pose, less what the vehicle drives over (changed points no higher
above the taught ground than it clears, :mod:`sim.robot.drive_over`). Free space
(:meth:`ChangeDetection.free_space`): the cells of the frame's scan that show only taught
ground (:mod:`sim.robot.free_space`), for the obstacle memory to forget what it remembered
there. The loop holds the results back for the perception latency (:mod:`sim.loop.pending`)
before the obstacle memory sees them.

Nothing here reads ground truth: the scoring observer (:mod:`sim.loop.truth`) does.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from lasersam import Detection, LaserSAM, LaserSAMConfig, PointCloud, vertex_camera_poses
from lasersam.detectors import ChangeDetector, call_detect
from lasersam.temporal import TemporalLaserSAM
from lasersam.tracking import Tracker, instances_from_points
from sim.robot.covariance import sensor_covariance
from sim.robot.declutter import Declutter
from sim.robot.drive_over import driven_over, height_above_ground
from sim.robot.free_space import FREE_CELL_M, GroundGrid, free_cells
from sim.robot.preprocess import camera_points
from sim.teach.record import TeachRecord

if TYPE_CHECKING:  # the robot reads scans; it need not import the LiDAR simulator (mujoco)
    from sim.sensors.lidar import Scan

RELEASE_TOL_S = 1e-9  # a result due at t is released at t despite float rounding


class PerceptionSetupError(ValueError):
    """The ``[perception]`` section does not give a working detector."""


def make_detector(perception: LaserSAMConfig) -> LaserSAM:
    """Build the LaserSAM detector (and its segmenter) from the ``[perception]`` section.

    The temporal one (:class:`~lasersam.temporal.TemporalLaserSAM`) when the section says
    ``temporal`` (the loop's default) for LaserSAM with 3D prompts; single-frame otherwise.

    Raises :class:`PerceptionSetupError` with the library's one-line message when the
    segmenter is unknown or its checkpoint is missing, so that a run fails before teaching.
    """
    try:
        temporal = bool(getattr(perception, "temporal", False)) and \
            perception.method == "lasersam" and perception.prompts == "3d"
        detector = TemporalLaserSAM(perception) if temporal else LaserSAM(perception)
        _ = detector.segmenter  # built lazily by the library: build it now
        return detector
    except (ValueError, ImportError, OSError) as exc:
        raise PerceptionSetupError(f"perception: {exc}") from None


def camera_from_map(
    T_cam_sensor: np.ndarray, T_world_sensor: np.ndarray, T_world_vertex: np.ndarray
) -> np.ndarray:
    """(4, 4) ``T_cam_map``: the camera chain from a teach vertex's frame to the live camera."""
    return T_cam_sensor @ np.linalg.inv(T_world_sensor) @ T_world_vertex


class MapClouds:
    """The detector's map cloud of a teach vertex (vertex frame), kept for the current vertex.

    The same object is returned while the vertex does not change: the detector caches its
    nearest-neighbour index on the object's identity.
    """

    def __init__(self, teach: TeachRecord) -> None:
        self.teach = teach
        self._cloud: tuple[int, PointCloud] | None = None
        self._ground: tuple[int, GroundGrid] | None = None

    def __call__(self, k: int) -> PointCloud:
        """Map cloud of vertex ``k``: float64 points [m] and float32 intensities."""
        if self._cloud is None or self._cloud[0] != k:
            xyz, intensity = self.teach.submap(k)
            self._cloud = (k, PointCloud(np.asarray(xyz, np.float64),
                                         np.asarray(intensity, np.float32)))
        return self._cloud[1]

    def ground(self, k: int) -> GroundGrid:
        """Taught ground of vertex ``k``'s submap (vertex frame), kept for the current vertex."""
        if self._ground is None or self._ground[0] != k:
            self._ground = (k, GroundGrid(self(k).xyz, FREE_CELL_M))
        return self._ground[1]


@dataclass
class ChangeFrame:
    """One perception frame.

    detection: the detector's output, ``changed`` / ``in_view`` scattered to the whole scan
    ((N,) bool each; its views, masks and prompts are those of the subset).
    index: (M,) int64 scan indices handed to the detector; xyz: (M, 3) float32 their deskewed
    points, end-of-scan sensor frame [m]. T_world_sensor: (4, 4) estimated sensor pose at the
    scan end; T_cam_map: the camera chain (map -> camera) the detector got; map_cloud: the teach
    vertex's map cloud; vertex: that vertex's index; clutter_fraction: the weather pre-filter's
    share of the scan's near returns (:meth:`sim.robot.declutter.Declutter.health`, the
    frame's perception health); T_cam_live: the live sensor -> camera the detector got (None:
    the camera's mount on the live sensor, ``ChangeDetection.T_cam_sensor``).
    """

    detection: Detection
    index: np.ndarray
    xyz: np.ndarray
    T_world_sensor: np.ndarray
    T_cam_map: np.ndarray
    map_cloud: PointCloud
    vertex: int | None = None
    clutter_fraction: float = 0.0
    T_cam_live: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class TrackView:
    """A detector's track as the planner's moving-obstacle logic reads it.

    Made from a :class:`lasersam.detection.TrackedInstance` for
    :meth:`planner.yielding.MovingObstacles.update`. id, velocity (2,) [m/s], moved,
    heading (2,): the detector's; points: (P, 2) its instance's obstacle points in this
    frame, world [m] (none: not seen in this frame); last_t: the frame's time [s] when seen
    in it, else -inf; radius_m: the points' largest distance from their centroid [m].
    """

    id: int
    points: np.ndarray
    velocity: np.ndarray
    last_t: float
    radius_m: float
    moved: bool
    heading: np.ndarray

    @classmethod
    def of(cls, track: Any, points: np.ndarray, t: float) -> TrackView:
        """The view of ``track`` with its instance's obstacle ``points`` at frame time ``t``."""
        seen = len(points) > 0
        radius = float(np.sqrt(((points - points.mean(axis=0)) ** 2).sum(axis=1).max())) \
            if seen else 0.0
        heading = np.asarray(getattr(track, "heading", np.zeros(2)), np.float64).reshape(2)
        return cls(int(track.id), points,
                   np.asarray(track.velocity, np.float64).reshape(2).copy(),
                   float(t) if seen else -math.inf, radius,
                   bool(getattr(track, "moved", False)), heading.copy())


class ChangeDetection:
    """The change detector on the live scan at its own rate.

    Args:
        detector: the detector (:func:`make_detector`, or any
            :class:`lasersam.detectors.ChangeDetector`, :mod:`sim.robot.detectors`).
        teach: the teach record (vertex poses, submaps, LiDAR mount).
        nearest_vertex: ``(x, y) -> k``, the teach vertex the localizer is at.
        T_cam_sensor: (4, 4) virtual camera pose in the sensor frame.
        period: scan duration [s] (for deskewing).
        rate_hz: perception rate [Hz]; the first frame runs at ``start_t`` [s].
        drive_over_m: changed points at most this high above the taught ground are driven
            over, not obstacles [m] (:mod:`sim.robot.drive_over`); None: every one is kept.
        perception: the ``[perception]`` section whose camera selects the live points (default:
            the detector's own ``config``, LaserSAM's).
        declutter: the weather pre-filter (:class:`sim.robot.declutter.Declutter`); None:
            :func:`~sim.robot.preprocess.isolated_returns`.
        method: the detector's name in errors (its ``--method`` spec; ``lasersam``).
        timeout_s: stop waiting for a frame's ``detect`` after this long [s]
            (:func:`lasersam.detectors.call_detect`); None: wait.

    Every frame's detection is checked against the detector contract
    (:mod:`lasersam.detectors.contract`): a detector that raises, breaks the contract or
    overruns ``timeout_s`` raises :class:`lasersam.detectors.DetectorError`.

    A detector other than LaserSAM gets no obstacle gate: its changed points (with its
    ``off_map``, if any, ignored) are the obstacles, as it decided.
    """

    def __init__(
        self,
        detector: ChangeDetector,
        teach: TeachRecord,
        nearest_vertex: Callable[[tuple[float, float]], int],
        T_cam_sensor: np.ndarray,
        period: float,
        rate_hz: float,
        start_t: float,
        drive_over_m: float | None = None,
        perception: LaserSAMConfig | None = None,
        declutter: Declutter | None = None,
        method: str = "lasersam",
        timeout_s: float | None = None,
    ) -> None:
        self.declutter = declutter
        self.method = method
        self.timeout_s = timeout_s
        self.detector = detector
        self.perception: LaserSAMConfig = (perception if perception is not None
                                           else detector.config)  # type: ignore[attr-defined]
        self.teach = teach
        self.nearest_vertex = nearest_vertex
        self.T_cam_sensor = np.asarray(T_cam_sensor, np.float64)
        self.period = float(period)
        self.rate_hz = float(rate_hz)
        self.next_t = float(start_t)
        self.map_clouds = MapClouds(teach)
        self.drive_over_m = drive_over_m
        self.tracker = Tracker()  # the changed instances across frames (lasersam.tracking)

    def track(self, points_xy: np.ndarray, t_capture: float,
              detector_tracks: Sequence[object] | None = None,
              instance: np.ndarray | None = None) -> list[Any]:
        """A released frame's tracks, for the planner's moving obstacles (one tracker).

        ``points_xy``: the frame's obstacle points (K, 2) world [m], seen at the scan's time
        ``t_capture`` [s] (frames in capture order). A detector that reports tracks
        (``Detection.tracks``, e.g. :class:`~lasersam.temporal.TemporalLaserSAM`: give them as
        ``detector_tracks``, with ``instance`` (K,) the index of each point's instance, -1
        for none) is taken at its word: each of its tracks becomes a :class:`TrackView` of its
        instance's obstacle points (seen in this frame when it has any). For a detector without
        tracks the frame's instances (:func:`lasersam.tracking.instances_from_points`) are
        associated with :attr:`tracker`'s tracks.
        """
        if detector_tracks is None:
            return self.tracker.update(instances_from_points(points_xy), t_capture)
        pts = np.asarray(points_xy, np.float64).reshape(-1, 2)
        lab = (np.full(len(pts), -1, np.int64) if instance is None
               else np.asarray(instance, np.int64).reshape(-1))
        return [TrackView.of(k, pts[lab == int(k.instance)] if int(k.instance) >= 0
                             else pts[:0], t_capture) for k in detector_tracks]

    def due(self, t: float) -> bool:
        """True when a frame is due at sim time ``t`` [s]; schedules the next one."""
        if t + RELEASE_TOL_S < self.next_t:
            return False
        self.next_t += 1.0 / self.rate_hz
        return True

    def detect(self, scan: Scan, T_world_vehicle: np.ndarray, T_end_start: np.ndarray,
               frame: int | None = None,
               pose_cov: np.ndarray | None = None) -> ChangeFrame:
        """One frame on ``scan`` seen from the estimated pose at its end.

        Args:
            scan: the live scan (sensor frame, points at their own times).
            T_world_vehicle: (4, 4) estimated vehicle pose at the scan end.
            T_end_start: (4, 4) the scan's motion (see :func:`~sim.robot.preprocess.deskew_to_end`).
            frame: the frame's number in errors (``frames.jsonl``'s ``frame``).
            pose_cov: (3, 3) covariance of the estimate's world (x, y, yaw), told to a LaserSAM
                detector in its sensor's frame (``detect(pose_cov=...)``,
                :func:`~sim.robot.covariance.sensor_covariance`: its tolerances widen along the
                uncertain directions); None: nothing told (the default: ``[perception]
                pose_uncertainty = "none"``).
        """
        k = self.nearest_vertex((T_world_vehicle[0, 3], T_world_vehicle[1, 3]))
        map_cloud = self.map_clouds(k)
        T_world_sensor = T_world_vehicle @ self.teach.T_vehicle_sensor
        T_cam_map = camera_from_map(self.T_cam_sensor, T_world_sensor, self.teach.vertex_poses[k])
        cfg = self.perception
        T_cam_live, T_view_sensor = self.T_cam_sensor, None
        if cfg.camera_at == "vertex":
            T_cam_map, T_cam_live = vertex_camera_poses(T_cam_map, self.T_cam_sensor,
                                                        self.teach.T_vehicle_sensor)
            T_view_sensor = np.linalg.inv(self.T_cam_sensor) @ T_cam_live
        clutter, health = None, 0.0
        if self.declutter is not None:
            clutter = self.declutter(scan)
            health = self.declutter.health(scan, clutter)
        index, xyz = camera_points(scan, self.period, T_end_start, cfg.camera, cfg.min_depth_m,
                                   clutter, T_view_sensor)
        det = call_detect(
            self.detector,
            self.method,
            map_cloud,
            PointCloud(xyz.astype(np.float64), scan.intensity[index]),
            T_cam_map,
            T_cam_live,
            frame=frame,
            timeout_s=self.timeout_s,
            T_world_map=self.teach.vertex_poses[k],
            # the camera at the vertex: one map view per vertex, named so (LaserSAM's
            # self-check then moves the live view, never the map's)
            **({"map_key": ("vertex", k)} if cfg.camera_at == "vertex" else {}),
            # a temporal detector (lasersam.temporal) is told the scan's time
            **({"t": float(scan.time.max())} if isinstance(self.detector, TemporalLaserSAM)
               and len(scan.time) else {}),
            **({"pose_cov": sensor_covariance(pose_cov, T_world_vehicle,
                                              self.teach.T_vehicle_sensor)}
               if pose_cov is not None and isinstance(self.detector, LaserSAM) else {}),
        )
        det.changed = _scatter(det.changed, index, len(scan))
        det.in_view = _scatter(det.in_view, index, len(scan))
        return ChangeFrame(det, index, xyz, T_world_sensor, T_cam_map, map_cloud, k, health,
                           T_cam_live)

    def camera_of(self, frame: ChangeFrame) -> np.ndarray:
        """(4, 4) the frame's live sensor -> camera, as the detector got it."""
        return self.T_cam_sensor if frame.T_cam_live is None else frame.T_cam_live

    def map_from_sensor(self, frame: ChangeFrame) -> np.ndarray:
        """(4, 4) the frame's live sensor (end of scan) -> its map (vertex) frame."""
        return np.linalg.inv(frame.T_cam_map) @ self.camera_of(frame)

    def obstacle_points(self, frame: ChangeFrame) -> np.ndarray:
        """(K, 2) float64 changed points off the map, world frame via the estimated pose [m].

        The obstacle gate: changed points within the detector's 3D threshold of the map cloud
        (ground a mask leaked into) are not obstacles, unless the detector's evidence says
        they are off the map (``Detection.off_map``, over the points handed to it).
        """
        return self.obstacles(frame)[0]

    def obstacles(self, frame: ChangeFrame) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`obstacle_points` (K, 2) and each one's height above the vehicle's ground (K,).

        Heights in metres; the vehicle frame's origin is on the ground under it.
        """
        xy, heights, _ = self.obstacle_instances(frame)
        return xy, heights

    def obstacle_instances(self, frame: ChangeFrame
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`obstacles`, and each point's instance (K,) int64.

        The instance is the point's index in the detection's ``instances``, -1 for none (a
        changed point outside every instance).
        """
        det = frame.detection
        idx = np.flatnonzero(det.changed[frame.index])
        if len(idx) and isinstance(self.detector, LaserSAM):  # the gate is LaserSAM's
            keep = off_map(frame.xyz[idx], frame.T_cam_map, self.camera_of(frame),
                           self.detector, frame.map_cloud)
            if det.off_map is not None and len(det.off_map) == len(frame.index):
                keep |= det.off_map[idx]
            idx = idx[keep]
        label = np.full(len(frame.index), -1, np.int64)
        for i, inst in enumerate(det.instances):
            label[np.asarray(inst.points, np.int64)] = i
        T = frame.T_world_sensor
        ground_z = (T @ np.linalg.inv(self.teach.T_vehicle_sensor))[2, 3]
        heights = frame.xyz[idx] @ T[2, :3] + (T[2, 3] - ground_z)
        xy = frame.xyz[idx, :2] @ T[:2, :2].T + T[:2, 3]
        if self.drive_over_m is not None and len(idx) and frame.vertex is not None:
            T_map_sensor = self.map_from_sensor(frame)
            xyz_map = frame.xyz[idx] @ T_map_sensor[:3, :3].T + T_map_sensor[:3, 3]
            # no taught ground in a cell (NaN): kept, the vehicle's own ground is no measure
            # of a point ahead on a slope
            above = height_above_ground(xyz_map, self.map_clouds.ground(frame.vertex))
            keep = ~driven_over(xy, above, self.drive_over_m)
            xy, heights, idx = xy[keep], heights[keep], idx[keep]
        return xy, heights, label[idx]

    def free_space(self, frame: ChangeFrame) -> np.ndarray:
        """(F, 2) float64 world-frame centres of the cells the frame's scan observed free.

        The ``FREE_CELL_M`` cells with only taught ground in them (:mod:`sim.robot.free_space`),
        through the estimated pose.
        """
        if frame.vertex is None:
            return np.zeros((0, 2))
        T_map_sensor = self.map_from_sensor(frame)
        xyz_map = frame.xyz @ T_map_sensor[:3, :3].T + T_map_sensor[:3, 3]
        centres = free_cells(xyz_map, self.map_clouds.ground(frame.vertex), T_map_sensor[:2, 3])
        T = self.teach.vertex_poses[frame.vertex]
        return centres[:, :2] @ T[:2, :2].T + centres[:, 2:3] * T[:2, 2] + T[:2, 3]


def off_map(
    xyz_sensor: np.ndarray,
    T_cam_map: np.ndarray,
    T_cam_sensor: np.ndarray,
    detector: LaserSAM,
    map_cloud: PointCloud,
) -> np.ndarray:
    """(K,) bool: sensor-frame points farther from the map than the detector's 3D threshold.

    ``T_cam_map``, ``T_cam_sensor``: the camera chain the detector got (map -> camera, live
    sensor -> camera).
    """
    T_map_sensor = np.linalg.inv(T_cam_map) @ T_cam_sensor
    xyz_map = xyz_sensor @ T_map_sensor[:3, :3].T + T_map_sensor[:3, 3]
    index = detector.map_index(map_cloud)
    return index.distance(xyz_map) > index.threshold_m


def _scatter(values: np.ndarray, index: np.ndarray, n: int) -> np.ndarray:
    """(n,) bool array with ``values`` at ``index`` and False elsewhere."""
    out = np.zeros(n, bool)
    out[index] = values
    return out
