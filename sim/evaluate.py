"""Open-loop evaluation of the change detectors on repeat frames: the paper's Table I.

For each scenario: the teach record (from the teach cache) gives the taught vertex poses and
submaps; the repeat world (with its changes, pedestrians, weather and lighting) is built once.
Frames are poses spread evenly along the teach path. At each frame the vehicle is put at the
pose kinematically (free-joint ``qpos`` + ``mj_forward``: an open-loop evaluation, no physics
and no localization error: truth poses), pedestrians are moved to where they are at that time
(the repeat driven at the target speed), and a live LiDAR scan is cast in the repeat world. Every
method then runs on the same frame: map cloud = the nearest teach vertex's submap (vertex
frame), live cloud = the scan (sensor frame), camera at the live sensor pose looking forward.

Scores are point-wise against the scan's ground-truth ``changed`` flags, over the live points
inside the virtual camera's view ("full") and over those also inside the corridor (within the
corridor half-width ``planner.q_max_m`` of the taught route and at most the planning window
``planner.window_m`` of arc length ahead of the vehicle, as the loop scores). TP/FP/FN are pooled
over all frames before the ratios; a frame without any changed point still counts (its false
positives). As in the loop, isolated near-range returns (precipitation) are dropped before
detection (``clutter_filter``; they count as unchanged).
Run time is the wall time of ``LaserSAM.detect`` per frame (mean and standard deviation).

Frames: the candidates are the poses of a repeat driven along the teach path at the target
speed, one per LiDAR period (every 0.1 m at 1 m/s), each interpolated between its two
neighbouring teach vertices (translation lerp, rotation slerp), so frames lie between vertices
as repeat poses do. Candidates where the vehicle would overlap a change are dropped (driving the
teach path open-loop goes through the changes that the closed loop avoids), and
``frames_per_scenario`` frames are taken evenly among the rest (0: all of them).
"""

from __future__ import annotations

import time
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from lasersam.config import LaserSAMConfig
from lasersam.crop import project_onto_polyline
from lasersam.metrics import corridor_mask, pointwise_metrics
from lasersam.types import PinholeCamera, PointCloud, T_cam_vehicle, invert_pose
from sim.config import Scenario, ScenarioError, load_scenario

DEFAULT_FRAMES_PER_SCENARIO = 20
CLEARANCE_M = 0.3  # frames closer than this to a change (footprint to footprint) are skipped
PEDESTRIAN_RADIUS_M = 0.35


class EvaluationError(ValueError):
    """Bad evaluation input (no frames, an unknown segmenter, a teach record without vertices)."""


# --------------------------------------------------------------------------- methods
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


# --------------------------------------------------------------------------- frames
def select_evenly(m: int, n: int) -> np.ndarray:
    """Indices of ``n`` items spread evenly over ``m``: ``floor(m (i + 1/2) / n)``, i < n.

    The midpoints of n equal bins; all ``m`` indices when ``n >= m``.
    """
    if n < 1:
        raise EvaluationError(f"need at least one frame, got {n}")
    if n >= m:
        return np.arange(m)
    return np.floor(m * (np.arange(n) + 0.5) / n).astype(np.int64)


def poses_along(vertex_poses: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Poses (n,4,4) at arc lengths ``s`` (n,) [m] along a chain of vertex poses (K,4,4).

    Arc length is measured on the vertices' xy positions; each pose interpolates its two
    neighbouring vertices (translation lerp, rotation slerp). ``s`` outside [0, L] is clipped.
    """
    from scipy.spatial.transform import Rotation, Slerp

    V = np.asarray(vertex_poses, np.float64)
    if V.ndim != 3 or V.shape[1:] != (4, 4) or len(V) < 2:
        raise EvaluationError(f"need >= 2 vertex poses (K,4,4), got shape {V.shape}")
    seg = np.linalg.norm(np.diff(V[:, :2, 3], axis=0), axis=1)
    s_v = np.concatenate([[0.0], np.cumsum(seg)])
    keep = np.concatenate([[True], seg > 1e-9])  # drop repeated vertices (zero-length steps)
    V, s_v = V[keep], s_v[keep]
    if len(V) < 2:
        raise EvaluationError("the teach vertices do not move: no path to evaluate along")
    q = np.clip(np.asarray(s, np.float64).reshape(-1), 0.0, s_v[-1])
    out = np.zeros((len(q), 4, 4))
    out[:, 3, 3] = 1.0
    for d in range(3):
        out[:, d, 3] = np.interp(q, s_v, V[:, d, 3])
    out[:, :3, :3] = Slerp(s_v, Rotation.from_matrix(V[:, :3, :3]))(q).as_matrix()
    return out


@dataclass(frozen=True)
class EvalFrame:
    """One open-loop frame of the repeat.

    ``T_world_vehicle`` (4,4) float64 is the vehicle pose at arc length ``s`` [m] of the teach
    path, ``time`` [s] the sim time when the repeat reaches it, ``vertex`` the nearest teach
    vertex (its submap is the map of this frame).
    """

    index: int
    s: float
    time: float
    T_world_vehicle: np.ndarray
    vertex: int


ClearFn = Callable[[np.ndarray, float], bool]


def make_frames(
    teach: Any,
    scenario: Scenario,
    frames_per_scenario: int,
    is_clear: ClearFn | None = None,
) -> list[EvalFrame]:
    """Frames along the teach path of ``teach`` (a :class:`~sim.teach_record.TeachRecord`).

    Candidates are the poses of a repeat driven along the teach path at the target speed, one
    per LiDAR period (``s = step (j + 1/2)``, ``step = speed / rate``). Candidates for which
    ``is_clear(T_world_vehicle, t)`` is False (the open-loop pass would drive through a change
    that the closed loop avoids) are dropped; ``frames_per_scenario`` frames are then taken
    evenly among the rest (all of them if 0).
    """
    V = teach.vertex_poses
    if len(V) < 2:
        raise EvaluationError(f"teach record of {scenario.name} has {len(V)} vertices (need 2)")
    length = float(np.linalg.norm(np.diff(V[:, :2, 3], axis=0), axis=1).sum())
    speed = float(scenario.planner.target_speed_mps)
    step = speed / float(scenario.lidar.rate_hz)
    s = np.arange(0.5 * step, length, step)
    poses = poses_along(V, s)
    times = s / speed
    ok = np.array(
        [is_clear is None or is_clear(P, float(t)) for P, t in zip(poses, times, strict=True)]
    )
    cand = np.flatnonzero(ok)
    if not len(cand):
        raise EvaluationError(f"{scenario.name}: no frame along the teach path is clear")
    if frames_per_scenario:
        cand = cand[select_evenly(len(cand), frames_per_scenario)]
    return [
        EvalFrame(n, float(s[j]), float(times[j]), poses[j], teach.nearest_vertex(poses[j][:2, 3]))
        for n, j in enumerate(cand)
    ]


def simplify_polyline(xy: np.ndarray, tolerance_m: float) -> np.ndarray:
    """Ramer-Douglas-Peucker: a sub-polyline of ``xy`` (M,2) within ``tolerance_m`` of it.

    The end points are kept; every removed vertex lies within ``tolerance_m`` [m] of the kept
    segment that spans it.
    """
    pts = np.asarray(xy, np.float64)
    if len(pts) <= 2:
        return pts.copy()
    keep = np.zeros(len(pts), bool)
    keep[[0, -1]] = True
    stack = [(0, len(pts) - 1)]
    while stack:
        a, b = stack.pop()
        if b - a < 2:
            continue
        ab = pts[b] - pts[a]
        rel = pts[a + 1 : b] - pts[a]
        L = float(np.hypot(*ab))
        if L > 1e-12:
            d = np.abs(ab[0] * rel[:, 1] - ab[1] * rel[:, 0]) / L
        else:
            d = np.hypot(rel[:, 0], rel[:, 1])
        i = int(np.argmax(d))
        if d[i] > tolerance_m:
            m = a + 1 + i
            keep[m] = True
            stack += [(a, m), (m, b)]
    return pts[keep]


# --------------------------------------------------------------------------- accumulation
def _ratio(num: int, den: int) -> float | None:
    return num / den if den else None


def _scores(tp: int, fp: int, fn: int) -> dict[str, Any]:
    """IoU, precision, recall from pooled counts; None where a denominator is 0."""
    return {
        "iou": _ratio(tp, tp + fp + fn),
        "precision": _ratio(tp, tp + fp),
        "recall": _ratio(tp, tp + fn),
        "tp": tp,
        "fp": fp,
        "fn": fn,
    }


@dataclass
class MethodTally:
    """Pooled TP/FP/FN (full view and corridor) and per-frame run times [ms] of one method."""

    counts: dict[str, list[int]] = field(
        default_factory=lambda: {"full": [0, 0, 0], "corridor": [0, 0, 0]}
    )
    runtimes_ms: list[float] = field(default_factory=list)

    def add(self, view: str, m: dict[str, Any]) -> None:
        """Add one frame's counts (``pointwise_metrics`` output) to ``view``."""
        c = self.counts[view]
        c[0] += int(m["tp"])
        c[1] += int(m["fp"])
        c[2] += int(m["fn"])

    def merge(self, other: MethodTally) -> None:
        """Add another tally's counts and run times (pooling over scenarios)."""
        for view in self.counts:
            self.counts[view] = [
                a + b for a, b in zip(self.counts[view], other.counts[view], strict=True)
            ]
        self.runtimes_ms += other.runtimes_ms

    def row(self, spec: MethodSpec, segmenter: str) -> dict[str, Any]:
        """The table row (see :mod:`sim.table` for its fields)."""
        rt = np.asarray(self.runtimes_ms, np.float64)
        return {
            "key": spec.key,
            "label": spec.label,
            "method": spec.method,
            "prompts": spec.prompts,
            "segmenter": segmenter if spec.method == "lasersam" else "-",
            "frames": len(rt),
            "full": _scores(*self.counts["full"]),
            "corridor": _scores(*self.counts["corridor"]),
            "runtime_ms": {
                "mean": float(rt.mean()) if len(rt) else None,
                "std": float(rt.std(ddof=1)) if len(rt) > 1 else None,
                "n": len(rt),
            },
        }


# --------------------------------------------------------------------------- one scenario
def _repeat_scenario(scenario: Scenario) -> Scenario:
    """The scenario of the repeat world: the repeat's own lighting if it sets one."""
    tod = scenario.repeat.time_of_day
    if tod is None or tod == scenario.world.time_of_day:
        return scenario
    world = scenario.world.model_copy(update={"time_of_day": tod})
    return scenario.model_copy(update={"world": world})


class ScenarioEvaluator:
    """The repeat world of one scenario, its LiDAR and one detector per method.

    Args:
        scenario: the scenario.
        teach: its :class:`~sim.teach_record.TeachRecord`.
        methods: the table rows to run.
        seed: LiDAR noise seed (default ``scenario.seed``).
        checkpoint: SAM checkpoint for rows with a SAM segmenter.
        segmenters: already built segmenters by name (a SAM model is loaded once per run).
        clutter_filter: drop isolated near-range returns before detection, as the loop does
            (:func:`sim.episode.isolated_returns`).
    """

    def __init__(
        self,
        scenario: Scenario,
        teach: Any,
        methods: Sequence[MethodSpec],
        *,
        seed: int | None = None,
        checkpoint: str | None = None,
        segmenters: dict[str, Any] | None = None,
        clutter_filter: bool = True,
    ) -> None:
        from lasersam import LaserSAM
        from sim import constants as C
        from sim.lidar import Lidar
        from sim.world import build_world

        self.scenario, self.teach, self.methods = scenario, teach, tuple(methods)
        self.clutter_filter = clutter_filter
        self.horizon_m = float(scenario.planner.window_m)
        self.world = build_world(_repeat_scenario(scenario), "repeat")
        self.model, self.data = self.world.model, self.world.data
        jid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, C.VEHICLE_JOINT)
        self._qpos = int(self.model.jnt_qposadr[jid])
        self._qvel = int(self.model.jnt_dofadr[jid])
        rng_seed = scenario.seed if seed is None else seed
        rng = np.random.default_rng([rng_seed, zlib.crc32(scenario.name.encode())])
        self.lidar = Lidar(self.world, scenario.lidar, rng)
        self.configs = {m.key: m.config(scenario.perception, checkpoint) for m in self.methods}
        shared = segmenters or {}
        self.detectors = {
            k: LaserSAM(cfg, segmenter=shared.get(cfg.segmenter)) for k, cfg in self.configs.items()
        }
        cam = scenario.perception.camera
        self.camera = PinholeCamera(cam.width, cam.height, cam.fov_u_deg, cam.fov_v_deg)
        self.T_cam_sensor = T_cam_vehicle()  # camera at the LiDAR, looking along its x axis
        # The route polyline simplified to within 1 cm: scoring against it is the same test,
        # far cheaper on straight stretches (the projection is O(points x segments)).
        self.route_xy = simplify_polyline(np.asarray(teach.route_xy, np.float64), 0.01)
        seg = np.linalg.norm(np.diff(self.route_xy, axis=0), axis=1)
        self._route_s = np.concatenate([[0.0], np.cumsum(seg)])
        self.tallies = {m.key: MethodTally() for m in self.methods}
        self._map: tuple[int, PointCloud] | None = None
        moving_ids = set()
        for mover in self.world.info.movers:
            labels = self.world.info.labels
            moving_ids |= {int(labels.instance[g]) for g in mover.geom_ids}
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
        from sim.world import set_mocap_poses

        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, np.ascontiguousarray(T_world_vehicle[:3, :3]).ravel())
        self.data.qpos[self._qpos : self._qpos + 3] = T_world_vehicle[:3, 3]
        self.data.qpos[self._qpos + 3 : self._qpos + 7] = quat
        self.data.qvel[self._qvel : self._qvel + 6] = 0.0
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
            self._map = (k, PointCloud(xyz.astype(np.float64), inten))
        return self._map[1]

    def run_frame(self, frame: EvalFrame) -> dict[str, dict[str, Any]]:
        """Scan at ``frame`` and score every method; returns per-method frame metrics."""
        T_ws = self.place_vehicle(frame.T_world_vehicle, frame.time)
        scan = self.lidar.scan(T_ws, T_ws, frame.time)
        n = len(scan)
        truth = np.asarray(scan.changed, bool)
        # The loop's pre-filter: isolated near-range returns (snow, rain) never reach a detector
        # (they count as "unchanged"; their truth is unchanged, so they only spare false alarms).
        keep = np.arange(n)
        if self.clutter_filter:
            from sim.episode import isolated_returns

            clutter = isolated_returns(scan.ring, scan.column, scan.range, scan.beams, scan.columns)
            keep = np.flatnonzero(~clutter)
        live = PointCloud(scan.xyz[keep].astype(np.float64), scan.intensity[keep])
        T_cam_live = self.T_cam_sensor
        T_world_vertex = self.teach.vertex_poses[frame.vertex]
        T_cam_map = self.T_cam_sensor @ invert_pose(T_ws) @ T_world_vertex
        dets = {}
        for spec in self.methods:
            map_cloud = self._map_cloud(frame.vertex)
            t0 = time.perf_counter()
            dets[spec.key] = self.detectors[spec.key].detect(map_cloud, live, T_cam_map, T_cam_live)
            self.tallies[spec.key].runtimes_ms.append(1000.0 * (time.perf_counter() - t0))
        # Live points in the virtual camera's view: the same for every method (same live cloud,
        # same camera); taken from the library's own projection.
        in_view = np.zeros(n, bool)
        in_view[keep] = dets[self.methods[0].key].in_view
        corridor = self._corridor(scan.xyz, in_view, T_ws, frame.T_world_vehicle[:2, 3])
        out: dict[str, dict[str, Any]] = {}
        for spec in self.methods:
            pred = np.zeros(n, bool)
            pred[keep] = dets[spec.key].changed
            full_m = pointwise_metrics(pred, truth, in_view)
            corr_m = pointwise_metrics(pred, truth, corridor)
            tally = self.tallies[spec.key]
            tally.add("full", full_m)
            tally.add("corridor", corr_m)
            out[spec.key] = {"full": full_m, "corridor": corr_m, "ms": tally.runtimes_ms[-1]}
        return out

    def _corridor(
        self, xyz_sensor: np.ndarray, in_view: np.ndarray, T_ws: np.ndarray, robot_xy: np.ndarray
    ) -> np.ndarray:
        """(N,) bool: in-view points inside the corridor (``lasersam.metrics.corridor_mask``).

        Candidates are first found with a KD-tree on the route window sampled every 0.1 m
        (exact test only for points within half-width + 0.1 m of a sample), because the exact
        point-to-polyline projection is O(points x segments).
        """
        from scipy.spatial import cKDTree

        out = np.zeros(len(xyz_sensor), bool)
        near = np.flatnonzero(in_view)
        if not len(near):
            return out
        half = self.scenario.planner.q_max_m
        path = self._route_window(robot_xy)
        seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
        s_p = np.concatenate([[0.0], np.cumsum(seg)])
        s_dense = np.arange(0.0, s_p[-1] + 0.1, 0.1)
        dense = np.stack(
            [np.interp(s_dense, s_p, path[:, 0]), np.interp(s_dense, s_p, path[:, 1])], 1
        )
        xy = xyz_sensor[near].astype(np.float64) @ T_ws[:3, :3].T[:, :2] + T_ws[:2, 3]
        d, _ = cKDTree(dense).query(xy, distance_upper_bound=half + 0.1)
        cand = np.isfinite(d)
        if cand.any():
            out[near[cand]] = corridor_mask(xy[cand], path, half, self.horizon_m, robot_xy=robot_xy)
        return out

    def _route_window(self, robot_xy: np.ndarray) -> np.ndarray:
        """The taught route from 1 m behind the robot to 1 m past the horizon, (M,2) world.

        Points are only scored against the route near the robot (cheaper than the whole route,
        and a route that passes near itself is not scored against its other pass).
        """
        s_robot = float(project_onto_polyline(robot_xy[None], self.route_xy)[0][0])
        s = self._route_s
        lo = max(int(np.searchsorted(s, s_robot - 1.0, side="right")) - 1, 0)
        hi = min(int(np.searchsorted(s, s_robot + self.horizon_m + 1.0, side="left")) + 1, len(s))
        return self.route_xy[lo:hi] if hi - lo >= 2 else self.route_xy[-2:]


# --------------------------------------------------------------------------- the table
def _teach_one(scenario_json: str, cache_dir: str | None) -> None:
    from sim.teach_cache import load_or_teach

    load_or_teach(Scenario.model_validate_json(scenario_json), cache_dir=cache_dir)


def teach_in_parallel(
    scenarios: Sequence[Scenario], workers: int, cache_dir: str | Path | None = None
) -> int:
    """Teach the scenarios missing from the teach cache on ``workers`` spawned processes.

    Returns how many were taught. The cache's lock and atomic rename make concurrent teaches
    of different scenarios safe (and of the same one: the second waits for the first).
    """
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context

    from sim.teach_cache import cached_teach_dir

    todo = {s.teach_hash(): s for s in scenarios if not cached_teach_dir(s, cache_dir).is_dir()}
    if not todo:
        return 0
    cache = None if cache_dir is None else str(cache_dir)
    ctx = get_context("spawn")  # MuJoCo state is never forked
    with ProcessPoolExecutor(max_workers=min(workers, len(todo)), mp_context=ctx) as pool:
        for fut in [pool.submit(_teach_one, s.model_dump_json(), cache) for s in todo.values()]:
            fut.result()
    return len(todo)


def _resolve(path: str | Path) -> Path:
    from sim.scenarios_index import find_scenario

    return find_scenario(path)


def evaluate(
    scenario_paths: Sequence[str | Path],
    *,
    frames_per_scenario: int = DEFAULT_FRAMES_PER_SCENARIO,
    segmenter: str | None = None,
    checkpoint: str | None = None,
    seed: int | None = None,
    cache_dir: str | Path | None = None,
    progress: bool = True,
    teach_workers: int = 1,
    clutter_filter: bool = True,
) -> dict[str, Any]:
    """Table I over the repeat frames of each scenario (see the module docstring).

    Args:
        scenario_paths: scenario files (or names of shipped scenarios).
        frames_per_scenario: frames per scenario (0: every LiDAR period of the repeat).
        segmenter: also run the two LaserSAM rows with this segmenter (e.g. ``sam_vit_b``).
        checkpoint: checkpoint file for ``segmenter``.
        seed: LiDAR noise seed for every scenario (default: each scenario's seed).
        cache_dir: teach cache folder (default: the runner's).
        progress: show a progress bar (stderr).
        teach_workers: teach the scenarios that are not cached yet in this many processes
            first (the evaluation itself then runs in this process, so run times are not
            measured beside other work of ours).
        clutter_filter: drop isolated near-range returns before detection, as the loop does.

    Returns:
        The evaluation result dict described in :mod:`sim.table` (pooled rows, per-scenario
        rows, settings, notes). Write it with :func:`sim.table.write_tables`.
    """
    from sim.teach_cache import load_or_teach

    if frames_per_scenario < 0:
        raise EvaluationError(f"--frames-per-scenario must be >= 0, got {frames_per_scenario}")
    if not scenario_paths:
        raise EvaluationError("no scenario files given")
    methods = list(TABLE_METHODS) + (list(sam_methods(segmenter)) if segmenter else [])
    scenarios: list[Scenario] = []
    for path in scenario_paths:
        scenarios.append(load_scenario(_resolve(path)))
    names = [s.name for s in scenarios]
    if len(set(names)) != len(names):
        raise ScenarioError(scenario_paths[0], "name", f"duplicate scenario names in {names}")
    shared: dict[str, Any] = {}
    if segmenter:  # built once, before any teach: an unknown name or bad checkpoint fails now
        from lasersam import LaserSAM

        spec = sam_methods(segmenter)[0]
        shared[segmenter] = LaserSAM(spec.config(scenarios[0].perception, checkpoint)).segmenter
    if teach_workers > 1:
        teach_in_parallel(scenarios, teach_workers, cache_dir)

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(scenarios), unit="frame", desc="eval", dynamic_ncols=True)
    pooled = {m.key: MethodTally() for m in methods}
    per_scenario: dict[str, Any] = {}
    segmenters: dict[str, str] = {}
    total_frames = 0
    t_start = time.perf_counter()
    try:
        for sc in scenarios:
            if bar is not None:
                bar.set_description(f"eval {sc.name}: teach")
            teach, _ = load_or_teach(sc, cache_dir=cache_dir, progress=False)
            ev = ScenarioEvaluator(
                sc,
                teach,
                methods,
                seed=seed,
                checkpoint=checkpoint,
                segmenters=shared,
                clutter_filter=clutter_filter,
            )
            frames = make_frames(teach, sc, frames_per_scenario, ev.is_clear)
            if bar is not None:
                bar.total += len(frames) - 1
                bar.set_description(f"eval {sc.name}")
                bar.refresh()
            for fr in frames:
                ev.run_frame(fr)
                if bar is not None:
                    bar.update(1)
            total_frames += len(frames)
            rows = []
            for m in methods:
                seg = ev.configs[m.key].segmenter
                segmenters.setdefault(m.key, seg)
                rows.append(ev.tallies[m.key].row(m, seg))
                pooled[m.key].merge(ev.tallies[m.key])
            per_scenario[sc.name] = {"frames": len(frames), "rows": rows}
    finally:
        if bar is not None:
            bar.close()
    rows = [pooled[m.key].row(m, segmenters.get(m.key, "-")) for m in methods]
    return {
        "rows": rows,
        "scenarios": per_scenario,
        "frames": total_frames,
        "settings": {
            "frames_per_scenario": frames_per_scenario or "LiDAR rate",
            "frame_poses": "evenly spaced along the teach path, between vertices; truth poses",
            "map": "nearest teach vertex submap",
            "corridor": "|q| <= planner.q_max_m, at most planner.window_m ahead",
            "clutter_filter": clutter_filter,
            "seed": "scenario seed" if seed is None else seed,
            "wall_s": round(time.perf_counter() - t_start, 1),
        },
        "notes": [
            "Figures are pooled over frames: TP/FP/FN summed over all frames and scenarios.",
            "Undefined ratios (zero denominator) are shown as '-'.",
            "Run time: wall time of LaserSAM.detect per frame on this machine's CPU.",
            "The paper's figures (in brackets) come from SAM on real OS1-128 data; ours are "
            "simulated scans with the segmenter named in each row.",
        ],
    }


def frames_note(frames_per_scenario: int) -> str:
    """One line saying how frames were subsampled (for the CLI)."""
    if frames_per_scenario == 0:
        return "frames: every LiDAR period along the teach path"
    return f"frames: {frames_per_scenario} per scenario, evenly spaced along the teach path"


__all__ = [
    "DEFAULT_FRAMES_PER_SCENARIO",
    "EvalFrame",
    "EvaluationError",
    "MethodSpec",
    "MethodTally",
    "ScenarioEvaluator",
    "TABLE_METHODS",
    "evaluate",
    "select_evenly",
    "frames_note",
    "make_frames",
    "poses_along",
    "sam_methods",
    "simplify_polyline",
    "teach_in_parallel",
]
