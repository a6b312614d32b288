"""Rerun recordings (``.rrd``) of repeat runs and of the open-loop evaluation.

Optional: needs the ``rerun`` extra (``pip install 'lasersam-testbed[rerun]'``); it is imported
by :func:`require_rerun` only. Nothing is shown while running: the recording is written to a
file (``rerun out.rrd`` opens it). Timeline ``sim_time`` (a duration, the simulated time).

Entities (world frame, metres; ``z`` up):

- ``world/teach_map`` (static): the teach submaps placed at their vertices, grey by intensity;
  ``world/footprints`` (static): outlines of the static geoms; ``world/teach_path`` and
  ``world/corridor`` (static): the taught route and the corridor bounds (``q_max``).
- per LiDAR frame: ``world/vehicle`` (box at the true pose), ``world/driven_path``,
  ``world/planned_path``, ``world/obstacles`` (the obstacle memory), ``world/scan/intensity``
  (the live scan coloured by intensity), ``world/scan/truth`` (red = truly changed,
  blue = detected but unchanged, green = both, grey = neither), and on perception frames
  ``views/map`` and ``views/live`` (the virtual views), ``views/live/prompts`` and
  ``views/{map,live}/masks`` (the masks at the prompts, one class per prompt).
"""

from __future__ import annotations

import copy
import importlib
from pathlib import Path
from types import ModuleType

import numpy as np

from lasersam.detection import Detection
from sim.experiments.table1 import EvalFrame, ScenarioEvaluator
from sim.io.scan_record import sensor_to_world
from sim.loop.session import RepeatSession, StepInfo
from sim.sensors.lidar import Scan
from sim.teach.record import TeachRecord
from sim.viz.topdown import offset_polyline, static_footprints

INSTALL_HINT = "--rerun needs the rerun extra: pip install 'lasersam-testbed[rerun]'"
MAX_MAP_POINTS = 200_000  # the static teach map is subsampled to this many points
MAX_SCAN_POINTS = 40_000  # each logged scan is subsampled to this many points
GREY, RED, GREEN, BLUE = (150, 150, 150), (230, 40, 40), (40, 200, 60), (60, 110, 240)


class RerunUnavailable(ImportError):
    """The ``rerun-sdk`` package is not installed."""


def require_rerun() -> ModuleType:
    """Import ``rerun`` or raise :class:`RerunUnavailable` with the install hint."""
    try:
        return importlib.import_module("rerun")
    except ImportError:
        raise RerunUnavailable(INSTALL_HINT) from None


def intensity_colours(intensity: np.ndarray) -> np.ndarray:
    """(N,3) uint8 colours of intensities: the paper's V channel, ``min(sqrt(i) * 15.5, 255)``."""
    v = np.minimum(np.sqrt(np.maximum(np.asarray(intensity, np.float64), 0.0)) * 15.5, 255.0)
    ramp = v.astype(np.uint8)
    return np.stack([ramp, ramp, np.full_like(ramp, 255) - ramp // 2], axis=1)


def truth_colours(changed: np.ndarray, detected: np.ndarray) -> np.ndarray:
    """(N,3) uint8: green = detected and changed, red = missed change, blue = false alarm."""
    changed, detected = np.asarray(changed, bool), np.asarray(detected, bool)
    out = np.tile(np.array(GREY, np.uint8), (len(changed), 1))
    out[changed & ~detected] = RED
    out[~changed & detected] = BLUE
    out[changed & detected] = GREEN
    return out


def _z(xy: np.ndarray, z: float = 0.05) -> np.ndarray:
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    return np.column_stack([xy, np.full(len(xy), z)])


def teach_map_world(teach: TeachRecord, max_points: int = MAX_MAP_POINTS) -> tuple[np.ndarray,
                                                                                   np.ndarray]:
    """(M,3) world points and (M,) intensities of all teach submaps, evenly subsampled."""
    parts, inten = [], []
    for k in range(teach.num_vertices):
        xyz, i = teach.submap(k)
        T = teach.vertex_poses[k]
        parts.append(np.asarray(xyz, np.float64) @ T[:3, :3].T + T[:3, 3])
        inten.append(np.asarray(i, np.float32))
    pts = np.vstack(parts) if parts else np.zeros((0, 3))
    ints = np.concatenate(inten) if inten else np.zeros(0, np.float32)
    stride = max(1, len(pts) // max_points)
    return pts[::stride], ints[::stride]


class RerunLogger:
    """Writes a Rerun recording of one run; an :class:`~sim.loop.session.EpisodeObserver`.

    Args:
        path: the ``.rrd`` file to write (its folder is created).
        application_id: the recording's application id.
        max_scan_points: each scan is subsampled (evenly) to at most this many points.
    """

    def __init__(self, path: str | Path, application_id: str = "lasersam",
                 max_scan_points: int = MAX_SCAN_POINTS) -> None:
        self.rr = require_rerun()
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.rec = self.rr.RecordingStream(application_id)
        self.rec.save(self.path)
        self.max_scan_points = int(max_scan_points)
        self._driven: list[tuple[float, float]] = []
        self.root = ""  # entity path prefix (the evaluation logs each scenario under its name)

    def _log(self, entity: str, archetype: object, static: bool = False) -> None:
        self.rec.log(self.root + entity, archetype, static=static)

    # ----------------------------------------------------------------- static world
    def log_world(self, teach: TeachRecord, route_xy: np.ndarray, q_max_m: float,
                  footprints: list[np.ndarray] | None = None) -> None:
        """Log the static layer: teach map, route, corridor and geom footprints."""
        rr = self.rr
        pts, inten = teach_map_world(teach)
        grey = np.repeat(intensity_colours(inten)[:, :1], 3, axis=1)
        self._log("world/teach_map", rr.Points3D(pts, colors=grey, radii=0.03), static=True)
        self._log("world/teach_path", rr.LineStrips3D([_z(route_xy)], colors=[(40, 90, 220)]),
                  static=True)
        route_xy = np.asarray(route_xy, np.float64)
        bounds = [_z(offset_polyline(route_xy, q)) for q in (q_max_m, -q_max_m)]
        self._log("world/corridor", rr.LineStrips3D(bounds, colors=[(180, 180, 180)]),
                  static=True)
        if footprints:
            loops = [_z(np.vstack([p, p[:1]]), 0.0) for p in footprints]
            self._log("world/footprints", rr.LineStrips3D(loops, colors=[(120, 80, 40)]),
                      static=True)

    # ----------------------------------------------------------------- per frame
    def log_scan(self, scan: Scan, detected: np.ndarray | None, period_s: float) -> None:
        """Log a scan in the world frame (true sensor pose at each point's time)."""
        rr = self.rr
        n = len(scan)
        idx = np.arange(0, n, max(1, -(-n // self.max_scan_points)))
        frac = (np.asarray(scan.time, np.float64)[idx] - scan.stamp) / max(period_s, 1e-9)
        xyz = sensor_to_world(scan.xyz[idx], frac, scan.T_world_sensor_start,
                              scan.T_world_sensor_end)
        det = np.zeros(n, bool) if detected is None else np.asarray(detected, bool)
        self._log("world/scan/intensity",
                  rr.Points3D(xyz, colors=intensity_colours(scan.intensity[idx]), radii=0.02))
        self._log("world/scan/truth",
                  rr.Points3D(xyz, colors=truth_colours(scan.changed[idx], det[idx]), radii=0.02))

    def log_detection(self, det: Detection) -> None:
        """Log the virtual views, prompts and masks of one detection."""
        rr = self.rr
        if det.live_view is None:
            return
        self._log("views/live", rr.Image(det.live_view.rgb))
        if det.map_image is not None:
            self._log("views/map", rr.Image(det.map_image))
        self._log("views/live/prompts", rr.Points2D(
            det.prompts.astype(np.float32), colors=[RED if c else (255, 255, 255)
                                                   for c in det.mask_changed], radii=3.0))
        for name, masks in (("live", det.live_masks), ("map", det.map_masks)):
            h, w = det.live_view.valid.shape
            label = np.zeros((h, w), np.uint8)
            if masks is not None:
                for i, m in enumerate(masks):
                    label[m & (label == 0)] = i + 1
            self._log(f"views/{name}/masks", rr.SegmentationImage(label))

    def log_vehicle(self, T_world_vehicle: np.ndarray, size_m: tuple[float, float, float]) -> None:
        """Log the vehicle as a box at its pose and extend the driven path."""
        rr = self.rr
        self._driven.append((float(T_world_vehicle[0, 3]), float(T_world_vehicle[1, 3])))
        self._log("world/vehicle", rr.Transform3D(translation=T_world_vehicle[:3, 3],
                                                  mat3x3=T_world_vehicle[:3, :3]))
        self._log("world/vehicle/box", rr.Boxes3D(half_sizes=[np.asarray(size_m) / 2],
                                                  colors=[(250, 160, 20)]))
        self._log("world/driven_path", rr.LineStrips3D([_z(np.asarray(self._driven))],
                                                       colors=[(250, 130, 0)]))

    # ----------------------------------------------------------------- EpisodeObserver
    def on_reset(self, session: RepeatSession) -> None:
        """Log the static world at sim time 0."""
        self.rr.set_time("sim_time", duration=session.time, recording=self.rec)
        world = session.world
        polys, *_ = static_footprints(world.model, world.data, world.info.labels)
        self.log_world(session.teach, session.teach_path_xy, session.scenario.planner.q_max_m,
                       polys)
        self._driven = []

    def on_step(self, session: RepeatSession, info: StepInfo) -> None:
        """Log this step at its sim time."""
        rr = self.rr
        rr.set_time("sim_time", duration=info.time, recording=self.rec)
        v = session.scenario.vehicle
        self.log_vehicle(session.truth.T_world_vehicle, (v.length_m, v.width_m, 0.8))
        frame = session.last_frame if info.perception_ran else None
        det = frame.detection if frame is not None else None
        scan = session.last_scan
        if scan is not None:  # the frame's own scan only (a latency releases an older one's)
            detected = (det.changed if det is not None and session.last_frame_scan is scan
                        else None)
            self.log_scan(scan, detected, (1.0 / session.scenario.lidar.rate_hz))
        if det is not None:
            self.log_detection(det)
        if session.plan is not None:
            self._log("world/planned_path", rr.LineStrips3D(
                [_z(session.plan.path_xy, 0.1)], colors=[(30, 200, 200)]))
        # a copy: querying the memory updates its blind-spot store, which the loop owns
        robot_xy = session.robot.T_est[:2, 3].copy()
        obstacles = copy.deepcopy(session.robot.planning.memory).points(session.time, robot_xy)
        self._log("world/obstacles", rr.Points3D(_z(obstacles, 0.3), colors=[(220, 0, 220)],
                                                 radii=0.08))

    def on_end(self, session: RepeatSession, metrics: dict) -> None:
        """Flush and close the file."""
        self.close()

    def close(self) -> None:
        """Flush the recording to its file."""
        self.rec.flush()
        self.rec.disconnect()


class RerunEvalLogger:
    """A ``frame_hook`` for :func:`sim.experiments.table1.evaluate` that logs each frame.

    Each scenario goes under its own entity root (``<scenario>/world/...``, its teach map and
    route logged once); each frame at its ``sim_time`` (the repeat's time at that pose) and
    ``eval_frame`` (a counter). The scan is coloured against the detections of ``method``
    (default: the last LaserSAM row with 3D prompts, i.e. SAM's when ``--segmenter`` is given).
    """

    def __init__(self, path: str | Path, method: str | None = None) -> None:
        self.log = RerunLogger(path, application_id="lasersam-eval")
        self.method = method
        self._scenarios: set[str] = set()
        self._count = 0

    def __call__(self, ev: ScenarioEvaluator, frame: EvalFrame) -> None:
        """Log one evaluated frame."""
        rr, log = self.log.rr, self.log
        sc = ev.scenario
        log.root = f"{sc.name}/"
        if sc.name not in self._scenarios:
            self._scenarios.add(sc.name)
            rr.set_time("sim_time", duration=0.0, recording=log.rec)
            polys, *_ = static_footprints(ev.model, ev.data, ev.world.info.labels)
            log.log_world(ev.teach, np.asarray(ev.teach.route_xy), sc.planner.q_max_m, polys)
        rr.set_time("sim_time", duration=frame.time, recording=log.rec)
        rr.set_time("eval_frame", sequence=self._count, recording=log.rec)
        self._count += 1
        scan, keep, dets = ev.last_frame
        key = self.method or [m.key for m in ev.methods
                              if m.method == "lasersam" and m.prompts == "3d"][-1]
        det = dets.get(key)
        if det is None:  # the method failed (its row is marked failed): nothing to draw
            return
        detected = np.zeros(len(scan), bool)
        detected[keep] = det.changed
        v = sc.vehicle
        log.log_vehicle(frame.T_world_vehicle, (v.length_m, v.width_m, 0.8))
        log.log_scan(scan, detected, 1.0 / sc.lidar.rate_hz)
        log.log_detection(det)

    def close(self) -> None:
        """Flush the recording to its file."""
        self.log.close()
