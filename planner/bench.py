"""``lasersam bench planner``: replan time and success over seeded random obstacle layouts.

Each layout is a teach path (straight or a 20 m radius arc), the robot on it, and obstacles
(discs of 0.15-0.4 m radius, each as 17 points) of one of three kinds: random scatter (usually
passable), a wall across the corridor (usually blocked), or nothing in the corridor. Ground
truth of passability is the same connectivity test on a 4x finer clearance grid (0.025 m).

Dense fields (``dense_*`` figures: a plan through a whole field of cones, driven replan by
replan): :mod:`planner.bench_dense`.

Times: ``replan_ms_*`` are wall times (``PlanResult.solve_ms``) over all layouts, ``ompl_*``
over the layouts where OMPL ran, ``replan_cpu_ms_*`` process CPU time (robust to other load on
the machine).

Success: passable -> status "free"/"avoid" with a window path inside ``|q| <= q_max`` whose
map-frame clearance to every obstacle point is at least the footprint's circumscribed radius;
blocked -> status "blocked" with the stop point at least that radius from every obstacle.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from planner.bench_dense import run_dense
from planner.collision import ClearanceGrid, Footprint, densify
from planner.corridor_planner import CorridorPlanner
from planner.curvilinear import CurvilinearFrame

DEFAULT_LAYOUTS = 60


def teach_path(kind: str) -> np.ndarray:
    """``(N, 2)`` teach path [m]: ``"straight"`` (40 m) or ``"arc"`` (radius 20 m, 40 m)."""
    if kind == "straight":
        s = np.linspace(0.0, 40.0, 201)
        return np.stack([s, np.zeros_like(s)], axis=1)
    th = np.linspace(0.0, 2.0, 201)
    return np.stack([20.0 * np.sin(th), 20.0 - 20.0 * np.cos(th)], axis=1)


def disc_points(center_xy: np.ndarray, radius: float, n: int = 16) -> np.ndarray:
    """``(n + 1, 2)`` points: a disc's boundary and its centre [m]."""
    a = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    ring = center_xy + radius * np.stack([np.cos(a), np.sin(a)], axis=1)
    return np.vstack([ring, center_xy[None]])


def random_layout(
    rng: np.random.Generator, frame: CurvilinearFrame, p0: float, q_max: float
) -> tuple[str, np.ndarray]:
    """One obstacle layout ahead of ``p0``: (kind, ``(K, 2)`` map-frame points)."""
    u = rng.uniform()
    discs: list[tuple[float, float, float]] = []  # (p, q, radius)
    if u < 0.6:
        kind = "scatter"
        for _ in range(int(rng.integers(1, 4))):
            discs.append(
                (p0 + rng.uniform(4.0, 12.0), rng.uniform(-q_max, q_max), rng.uniform(0.15, 0.4))
            )
    elif u < 0.85:
        kind = "wall"
        p = p0 + rng.uniform(5.0, 11.0)
        n = int(rng.integers(2, 5))
        for q in np.linspace(-q_max, q_max, n) + rng.uniform(-0.3, 0.3, n):
            discs.append((p + rng.uniform(-0.3, 0.3), float(q), rng.uniform(0.15, 0.4)))
    else:
        kind = "outside"
        for _ in range(2):
            side = rng.choice([-1.0, 1.0])
            discs.append((p0 + rng.uniform(4.0, 12.0), side * (q_max + 2.0), 0.3))
    if not discs:
        return kind, np.zeros((0, 2))
    centers = frame.to_xy(np.array([[p, q] for p, q, _ in discs]))
    pts = [disc_points(c, r) for c, (_, _, r) in zip(centers, discs, strict=True)]
    return kind, np.vstack(pts)


def passable_ground_truth(
    frame: CurvilinearFrame,
    p0: float,
    q0: float,
    window_m: float,
    q_max: float,
    obstacles: np.ndarray,
    inflation_m: float,
    resolution_m: float = 0.025,
) -> bool:
    """Fine-grid connectivity: a free path from the robot to the window end.

    On a ``resolution_m`` grid (0.025 m), 4-connected; the dense-field bench asks it of a whole
    field (``window_m`` its length).
    """
    p_hi = min(p0 + window_m, frame.length)
    grid = ClearanceGrid(frame, p0, p_hi, q_max, obstacles, inflation_m,
                         resolution_m=resolution_m)
    si, sj = grid.node(p0, q0)
    if not grid.free[si, sj]:
        return False
    labels = grid.components(connectivity=4)
    return bool(np.any(labels[-1] == labels[si, sj]))


def evaluate(
    result: Any,
    frame: CurvilinearFrame,
    obstacles: np.ndarray,
    q_max: float,
    radius: float,
    passable: bool,
) -> bool:
    """Success of one plan against the ground truth (see the module docstring)."""
    if not passable:
        if result.status != "blocked":
            return False
        stop_xy = frame.to_xy(result.path_pq[-1:])
        if obstacles.shape[0] == 0:
            return True
        return bool(cKDTree(obstacles).query(stop_xy)[0][0] >= radius)
    if result.status == "blocked":
        return False
    pq = densify(result.path_pq, 0.05)
    if np.any(np.abs(pq[:, 1]) > q_max + 1e-6):
        return False
    if obstacles.shape[0] == 0:
        return True
    d, _ = cKDTree(obstacles).query(frame.to_xy(pq))
    return bool(np.min(d) >= radius)


def run_layouts(
    n_layouts: int,
    seed: int,
    algorithm: str = "bitstar",
    q_max: float = 2.5,
    window_m: float = 14.0,
) -> dict[str, Any]:
    """Plan once on each of ``n_layouts`` seeded layouts; timing and success figures."""
    rng = np.random.default_rng(seed)
    footprint = Footprint()
    frames = {k: CurvilinearFrame(teach_path(k)) for k in ("straight", "arc")}
    times, ompl_times, ok = [], [], []
    n_fallback = 0
    cpu_times: list[float] = []
    counts = {"free": 0, "avoid": 0, "blocked": 0, "gt_blocked": 0}
    for k in range(n_layouts):
        path_kind = "straight" if k % 2 == 0 else "arc"
        frame = frames[path_kind]
        p0 = float(rng.uniform(2.0, 10.0))
        q0 = float(rng.uniform(-0.3, 0.3))
        _, obstacles = random_layout(rng, frame, p0, q_max)
        x, y = frame.to_xy(np.array([[p0, q0]]))[0]
        yaw = float(frame.heading_at(p0))
        planner = CorridorPlanner(
            frame,
            q_max=q_max,
            window_m=window_m,
            algorithm=algorithm,
            footprint=footprint,
            seed=seed * 1000 + k,
        )
        cpu0 = time.process_time()
        res = planner.plan((x, y, yaw), obstacles, t=0.0)
        cpu_times.append(1e3 * (time.process_time() - cpu0))
        passable = passable_ground_truth(
            frame, p0, q0, window_m, q_max, obstacles, footprint.inflation_m
        )
        counts[res.status] += 1
        counts["gt_blocked"] += int(not passable)
        times.append(res.solve_ms)
        if res.planner_called:
            ompl_times.append(res.solve_ms)
        n_fallback += int(res.fallback)
        ok.append(evaluate(res, frame, obstacles, q_max, footprint.radius_m, passable))
    t = np.asarray(times)
    to = np.asarray(ompl_times) if ompl_times else np.full(1, np.nan)
    return {
        "algorithm": algorithm,
        "n_layouts": n_layouts,
        "replan_ms_median": round(float(np.median(t)), 2),
        "replan_ms_p90": round(float(np.percentile(t, 90)), 2),
        "success_rate": round(float(np.mean(ok)), 4),
        "replan_cpu_ms_median": round(float(np.median(cpu_times)), 2),
        "replan_cpu_ms_p90": round(float(np.percentile(cpu_times, 90)), 2),
        "ompl_replans": len(ompl_times),
        "ompl_replan_ms_median": round(float(np.median(to)), 2),
        "ompl_replan_ms_p90": round(float(np.percentile(to, 90)), 2),
        "ompl_fallbacks": n_fallback,
        "n_free": counts["free"],
        "n_avoid": counts["avoid"],
        "n_blocked": counts["blocked"],
        "n_blocked_ground_truth": counts["gt_blocked"],
    }


def run_benchmark(
    *, repeats: int | None = None, seed: int = 0, algorithm: str = "bitstar"
) -> dict[str, Any]:
    """Entry point of ``lasersam bench planner``, from ``seed``.

    ``repeats`` single-object layouts (default 60) and a third as many dense fields (at least
    4; :mod:`planner.bench_dense`).
    """
    n = max(repeats or DEFAULT_LAYOUTS, 1)
    out = run_layouts(n, seed, algorithm=algorithm)
    out.update(run_dense(max(n // 3, 4), seed, algorithm=algorithm))
    return out
