"""One scenario's Table I frames: the repeat world, its LiDAR, and every method on each frame.

At each frame the vehicle is put at the pose kinematically (free-joint ``qpos`` + ``mj_forward``:
an open-loop evaluation, no physics and no localization error: truth poses), pedestrians are
moved to where they are at that time (the repeat driven at the target speed), and a live LiDAR
scan is cast in the repeat world. Every method then runs on the same frame: map cloud = the
nearest teach vertex's submap (vertex frame), live cloud = the scan (sensor frame), camera at
the live sensor pose looking forward; with ``[perception] camera_at = "vertex"`` the camera sits
at the vertex's taught sensor pose instead (:func:`lasersam.types.vertex_camera_poses`; every
row gets it), and the scores stay over the live-pose camera's view, so that both settings are
scored on the same points (a live point the vertex camera does not see counts as unchanged;
removed objects are scored over the map points in the vertex camera's view). As in the loop,
the scenario's weather pre-filter (``[declutter]``, :func:`sim.robot.declutter.make_declutter`:
``dlior`` by default) drops the returns it calls clutter (precipitation) before detection
(``clutter_filter``; they count as unchanged).

Removed objects (teach objects gone in the repeat): the detectors that report them
(``visibility.removed``) are scored over the map cloud's points against
:meth:`ScenarioEvaluator.removed_truth` (the teach record's per-point instances), over the map
points in the camera view, in scenarios that remove teach objects (else the row says "n/a").

Failures are the method's alone: a detector whose factory or ``warm_up`` fails, or whose
``detect`` raises, breaks the detector contract or overruns ``detector_timeout_s``
(:mod:`lasersam.detectors.contract`) is recorded in :attr:`ScenarioEvaluator.failures` (a
:class:`lasersam.detectors.DetectorError` naming the method, the scenario and the frame) and not
called again; every other method goes on.

Scores are point-wise against the scan's ground-truth ``changed`` flags
(:func:`lasersam.metrics.pointwise_metrics`), over the live points inside the virtual camera's
view ("full") and over those also inside the corridor (:class:`lasersam.metrics.Corridor` of
the taught route, half-width ``planner.q_max_m``, horizon ``planner.window_m``, the robot at the
frame's arc length).
"""

from __future__ import annotations

import time
import zlib
from collections.abc import Sequence
from typing import Any, Protocol

import mujoco
import numpy as np

from lasersam import (
    LaserSAM,
    PinholeCamera,
    Segmenter,
    render_virtual_view,
    vertex_camera_poses,
)
from lasersam.detectors import (
    ChangeDetector,
    DetectorError,
    build_checked,
    call_detect,
    warm_up,
    warm_up_checked,
)
from lasersam.metrics import Corridor, pointwise_metrics
from lasersam.temporal import TemporalLaserSAM
from lasersam.types import PointCloud, T_cam_vehicle, invert_pose
from sim.config import Scenario
from sim.experiments.table1.frames import EvalFrame
from sim.experiments.table1.methods import MethodSpec
from sim.experiments.table1.tally import MethodTally
from sim.robot.declutter import make_declutter
from sim.robot.detectors import make_method_detector
from sim.sensors.lidar import Lidar
from sim.teach.record import TeachRecord
from sim.world.build import build_world, set_mocap_poses

CLEARANCE_M = 0.3  # frames closer than this to a change (footprint to footprint) are skipped
PEDESTRIAN_RADIUS_M = 0.35


class FramePerturbation(Protocol):
    """What a sweep changes in what the detectors see (:mod:`sim.experiments.sensitivity`).

    Every method of a frame gets the same perturbed inputs; truth and scoring stay unperturbed.
    """

    def map_cloud(self, vertex: int, cloud: PointCloud) -> PointCloud:
        """The map cloud of teach vertex ``vertex`` as the detectors get it."""

    def live_cloud(self, frame: EvalFrame, live: PointCloud) -> PointCloud:
        """The live cloud (sensor frame) of ``frame`` as the detectors get it."""

    def sensor_pose(self, frame: EvalFrame, T_world_sensor: np.ndarray,
                    live: PointCloud) -> np.ndarray:
        """(4,4) the live sensor pose the detectors' map-to-camera transform is built from."""

    def told(self) -> dict[str, object]:
        """What LaserSAM is told of the pose's uncertainty: ``detect``'s keyword arguments.

        ``pose_sigma`` or ``pose_cov``, or nothing (``{}``).
        """


class ScenarioEvaluator:
    """The repeat world of one scenario, its LiDAR and one detector per method.

    Args:
        scenario: the scenario.
        teach: its teach record.
        methods: the table rows to run.
        seed: LiDAR noise seed (default ``scenario.seed``).
        checkpoint: SAM checkpoint for rows with a SAM segmenter.
        segmenters: already built segmenters by name (a SAM model is loaded once per run).
        clutter_filter: drop the returns the scenario's ``[declutter]`` pre-filter calls
            clutter before detection, as the loop does (:mod:`sim.robot.declutter`).
        perturbation: what a sensitivity sweep changes in the detectors' inputs (map cloud,
            live cloud, live pose); the same for every method of a frame. None: unchanged.
    """

    def __init__(
        self,
        scenario: Scenario,
        teach: TeachRecord,
        methods: Sequence[MethodSpec],
        *,
        seed: int | None = None,
        checkpoint: str | None = None,
        segmenters: dict[str, Segmenter] | None = None,
        clutter_filter: bool = True,
        perturbation: FramePerturbation | None = None,
        detector_timeout_s: float | None = None,
        skip: Sequence[str] = (),
    ) -> None:
        self.scenario, self.teach, self.methods = scenario, teach, tuple(methods)
        self.detector_timeout_s = detector_timeout_s
        self.failures: dict[str, DetectorError] = {}
        self._skip = set(skip)
        self.perturbation = perturbation
        self.clutter_filter = clutter_filter
        self.declutter = make_declutter(scenario)  # the loop's pre-filter ([declutter])
        self.world = build_world(scenario, "repeat")  # the LiDAR applies repeat.time_of_day
        self.model, self.data = self.world.model, self.world.data
        rng_seed = scenario.seed if seed is None else seed
        rng = np.random.default_rng([rng_seed, zlib.crc32(scenario.name.encode())])
        self.lidar = Lidar(self.world, scenario.lidar, rng)
        self.configs = {m.key: m.config(scenario.perception, checkpoint) for m in self.methods}
        shared = segmenters or {}
        self.detectors: dict[str, ChangeDetector] = {}
        for m in self.methods:  # rows with a method spec are built by its factory
            cfg = self.configs[m.key]
            if m.key in self._skip:
                continue
            if m.detector is None:
                self.detectors[m.key] = LaserSAM(cfg, segmenter=shared.get(cfg.segmenter))
                warm_up(self.detectors[m.key])  # per-teach set-up, not timed as a frame
                continue
            try:  # an outside detector's failure is its row's
                det = build_checked(lambda m=m: make_method_detector(
                    m.detector, scenario.perception, rng_seed, teach), m.detector, scenario.name)
                warm_up_checked(det, m.detector, scenario.name)
            except DetectorError as exc:
                self.failures[m.key] = exc
            else:
                self.detectors[m.key] = det
        self.T_cam_sensor = T_cam_vehicle()  # camera at the LiDAR, looking along its x axis
        self.camera_at = scenario.perception.camera_at
        c = scenario.perception.camera
        self._camera = PinholeCamera(c.width, c.height, c.fov_u_deg, c.fov_v_deg)
        self.corridor = Corridor(
            teach.route_xy, scenario.planner.q_max_m, scenario.planner.window_m
        )
        self.tallies = {m.key: MethodTally() for m in self.methods}
        self._map: tuple[int, PointCloud] | None = None
        labels = self.world.info.labels
        moving_ids = {int(labels.instance[g]) for m in self.world.info.movers for g in m.geom_ids}
        self._changes = [
            i for i in self.world.info.instances if i.changed and i.id not in moving_ids
        ]
        vc = scenario.vehicle
        self._vehicle_radius = 0.5 * float(np.hypot(vc.length_m, vc.width_m))

    def is_clear(self, T_world_vehicle: np.ndarray, t: float) -> bool:
        """False when the vehicle at this pose would overlap a change (static or walking).

        Overlap: the vehicle's centre closer than its half-diagonal + :data:`CLEARANCE_M` to a
        change's footprint circle (pedestrians at their position at time ``t`` [s]).
        """
        xy = T_world_vehicle[:2, 3]
        reach = self._vehicle_radius + CLEARANCE_M
        for inst in self._changes:
            if np.hypot(*(xy - np.asarray(inst.xy))) < inst.radius_m + reach:
                return False
        for mover in self.world.info.movers:
            p = mover.pose_at(np.array([t]))[0][:2, 3]
            if np.hypot(*(xy - p)) < PEDESTRIAN_RADIUS_M + reach:
                return False
        return True

    def place_vehicle(self, T_world_vehicle: np.ndarray, t: float) -> np.ndarray:
        """Put the vehicle at rest at the pose (kinematically), movers at time ``t`` [s].

        Returns T_world_sensor (4,4) of the LiDAR at that pose.
        """
        self.world.vehicle.set_pose(T_world_vehicle)
        self.data.time = t
        set_mocap_poses(self.world, t)
        mujoco.mj_forward(self.model, self.data)
        return self.lidar.T_world_sensor_now()

    def _map_cloud(self, k: int) -> PointCloud:
        """The submap of vertex ``k`` as a map cloud (vertex frame), kept while k repeats.

        Each detector caches its own map index on the cloud's identity, so keeping the object
        lets consecutive frames at the same vertex reuse it, as in the closed loop.
        """
        if self._map is None or self._map[0] != k:
            xyz, inten = self.teach.submap(k)
            cloud = PointCloud(xyz.astype(np.float64), inten)
            if self.perturbation is not None:
                cloud = self.perturbation.map_cloud(k, cloud)
            self._map = (k, cloud)
        return self._map[1]

    def removed_truth(self, frame: EvalFrame, map_cloud: PointCloud) -> np.ndarray | None:
        """(N_map,) bool: map points of teach objects removed in the repeat, or None.

        From the teach record's per-point instances of the frame's submap (the map cloud,
        point for point) and the repeat world's removed instances; None when the scenario
        removes nothing.
        """
        removed = [i.id for i in self.world.info.instances if i.removed]
        if not removed:
            return None
        truth = np.isin(self.teach.submap_instances(frame.vertex), np.array(removed, np.int64))
        if len(truth) != len(map_cloud):
            raise ValueError(f"submap {frame.vertex}: {len(truth)} labels for "
                             f"{len(map_cloud)} map points")
        return truth

    def run_frame(self, frame: EvalFrame) -> dict[str, dict[str, Any]]:
        """Scan at ``frame`` and score every method; returns per-method frame metrics."""
        T_ws = self.place_vehicle(frame.T_world_vehicle, frame.time)
        scan = self.lidar.scan(T_ws, T_ws, frame.time)
        n = len(scan)
        truth = np.asarray(scan.changed, bool)
        # The loop's pre-filter ([declutter]): the returns it calls clutter (snow, rain) never
        # reach a detector (they count as "unchanged"; their truth is unchanged, so dropping
        # a droplet only spares a false alarm, dropping an object's return loses a hit).
        keep = np.arange(n)
        if self.clutter_filter:
            keep = np.flatnonzero(~self.declutter(scan))
        live = PointCloud(scan.xyz[keep].astype(np.float64), scan.intensity[keep])
        T_ws_used = T_ws  # the pose the detectors are told (truth unless a sweep perturbs it)
        if self.perturbation is not None:
            T_ws_used = self.perturbation.sensor_pose(frame, T_ws, live)
            live = self.perturbation.live_cloud(frame, live)
        T_cam_map = (self.T_cam_sensor @ invert_pose(T_ws_used)
                     @ self.teach.vertex_poses[frame.vertex])
        T_cam_live = self.T_cam_sensor
        if self.camera_at == "vertex":
            T_cam_map, T_cam_live = vertex_camera_poses(T_cam_map, self.T_cam_sensor,
                                                        self.teach.T_vehicle_sensor)
        # the rays that returned nothing (the vehicle stands still: no motion distortion)
        no_return = self.lidar.pattern.dirs[scan.no_return_mask()]
        # the localization's own uncertainty, where a sweep knows it (LaserSAM widens with it)
        extra = {} if self.perturbation is None else self.perturbation.told()
        dets = {}
        for spec in self.methods:
            if spec.key not in self.detectors or spec.key in self.failures:
                continue
            map_cloud = self._map_cloud(frame.vertex)
            t0 = time.perf_counter()
            det = self.detectors[spec.key]
            try:
                dets[spec.key] = call_detect(
                    det, spec.detector or spec.key, map_cloud, live, T_cam_map, T_cam_live,
                    frame=frame.index, scenario=self.scenario.name,
                    timeout_s=self.detector_timeout_s, no_return_dirs=no_return,
                    T_world_map=self.teach.vertex_poses[frame.vertex],
                    **(extra if isinstance(det, LaserSAM) else {}),
                    **({"t": frame.time} if isinstance(det, TemporalLaserSAM) else {}),
                )
            except DetectorError as exc:  # the row fails; the others go on
                self.failures[spec.key] = exc
                continue
            self.tallies[spec.key].runtimes_ms.append(1000.0 * (time.perf_counter() - t0))
            aligned = getattr(dets[spec.key], "alignment", None)  # LaserSAM's self-check
            if aligned is not None:
                self.tallies[spec.key].add_self_check(aligned.applied, aligned.correction_m)
        self.last_frame = (scan, keep, dets)  # for a frame_hook (e.g. the Rerun log)
        # Live points in the live-pose camera's view: the same for every method (same live
        # cloud, same camera); taken from the library's own projection.
        in_view = np.zeros(n, bool)
        first = next((m.key for m in self.methods if m.key in dets and m.detector is None), None)
        if self.camera_at == "vertex" or first is None:  # not the live camera's view
            in_view[keep] = render_virtual_view(live, self.T_cam_sensor, self._camera,
                                                self.scenario.perception.min_depth_m).in_view
        else:
            in_view[keep] = dets[first].in_view
        self.last_in_view = in_view  # (n,) bool over the scan (for sequence scoring)
        corridor = self.in_corridor(scan.xyz, in_view, T_ws, frame.s)
        removed_truth = self.removed_truth(frame, self._map_cloud(frame.vertex))
        out: dict[str, dict[str, Any]] = {}
        for spec in self.methods:
            if spec.key not in dets:  # failed (now or before)
                continue
            pred = np.zeros(n, bool)
            pred[keep] = dets[spec.key].changed
            full_m = pointwise_metrics(pred, truth, in_view)
            corr_m = pointwise_metrics(pred, truth, corridor)
            tally = self.tallies[spec.key]
            tally.add("full", full_m)
            tally.add("corridor", corr_m)
            out[spec.key] = {"full": full_m, "corridor": corr_m, "ms": tally.runtimes_ms[-1]}
            builtin_removed = (spec.detector is None and self.configs[spec.key].visibility.removed
                               and self.configs[spec.key].method == "lasersam")
            if removed_truth is not None and (builtin_removed or (
                    spec.detector is not None and dets[spec.key].removed is not None)):
                det = dets[spec.key]
                pred_rm = det.removed if det.removed is not None else np.zeros_like(removed_truth)
                seen = det.map_view.in_view if det.map_view is not None else None
                rm = pointwise_metrics(np.asarray(pred_rm, bool), removed_truth, seen)
                tally.add_removed(rm)
                out[spec.key]["removed"] = rm
        return out

    def in_corridor(
        self, xyz_sensor: np.ndarray, in_view: np.ndarray, T_ws: np.ndarray, robot_s: float
    ) -> np.ndarray:
        """(N,) bool: in-view points (sensor frame, (N,3)) inside the scenario's corridor.

        The robot is at ``robot_s`` [m], the frame's arc length along the teach path (the
        teach drove the route: it matches the projection onto the route to ~2 cm).
        """
        out = np.zeros(len(xyz_sensor), bool)
        near = np.flatnonzero(in_view)
        xy = xyz_sensor[near].astype(np.float64) @ T_ws[:3, :3].T[:, :2] + T_ws[:2, 3]
        out[near] = self.corridor.mask(xy, robot_s=robot_s)
        return out
