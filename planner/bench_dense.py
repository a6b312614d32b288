"""Dense layouts of ``lasersam bench planner``: a plan through a whole field of obstacles.

Each layout is a field of cones (discs of 0.13-0.2 m radius, 17 points each) over 28-32 m of
a 60 m teach path (straight, or a 60 m radius arc), of one of four kinds:

* ``staggered``: 6-9 cones alternately left and right (|q| 0.5-0.9 m), one every 3.5-5 m;
* ``row``: 6-9 cones along one line (q 0.3-0.7 m, either side), 1.6-2.2 m apart: one obstacle;
* ``maze``: 3-4 walls of three cones 1.1 m apart across one half of the corridor, 8-10 m
  apart, open alternately on the left and on the right;
* ``gap``: a wall with one gap 0.1-0.4 m wider than the footprint's inflation (in q, between
  the cone bodies), at a random q.

The robot starts on the teach path 0-2 m before the field and drives along its own plans: after
each replan it is put 1 m further along the plan (on it, along its heading), until it is past
the field's end or the plan is ``blocked``. Ground truth: the connectivity of the whole field's
free nodes on a 0.05 m grid (the bench's 0.1 m planner grid is coarser).

Success (per layout): passable -> never ``blocked``, past the field's end, every window plan
inside the corridor and at least the footprint's circumscribed radius from every cone point;
not passable -> ``blocked`` before any cone comes within that radius. Times: every replan of
every drive (``dense_replan_ms_*``) and the sum over a drive (``dense_field_ms_median``).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from planner.collision import Footprint, densify
from planner.corridor_planner import CorridorPlanner
from planner.curvilinear import CurvilinearFrame

DENSE_KINDS = ("staggered", "row", "maze", "gap")
STEP_M = 1.0  # the robot moves this far along each plan between replans [m]


def long_path(kind: str) -> np.ndarray:
    """``(N, 2)`` 60 m teach path [m]: ``"straight"`` or ``"arc"`` (radius 60 m)."""
    s = np.linspace(0.0, 60.0, 301)
    if kind == "straight":
        return np.stack([s, np.zeros_like(s)], axis=1)
    th = s / 60.0
    return np.stack([60.0 * np.sin(th), 60.0 - 60.0 * np.cos(th)], axis=1)


def _ring(center: np.ndarray, radius: float) -> np.ndarray:
    a = np.linspace(0.0, 2.0 * np.pi, 16, endpoint=False)
    return np.vstack([center + radius * np.stack([np.cos(a), np.sin(a)], axis=1), center[None]])


def dense_layout(
    rng: np.random.Generator, kind: str, p_start: float, q_max: float, inflation: float
) -> tuple[list[tuple[float, float, float]], float]:
    """Cones ``(p, q, radius)`` of one field starting at ``p_start``, and the field's end p."""
    cones: list[tuple[float, float, float]] = []
    p = p_start
    if kind == "staggered":
        n, dp, q = int(rng.integers(6, 10)), rng.uniform(3.5, 5.0), rng.uniform(0.5, 0.9)
        sign = rng.choice([-1.0, 1.0])
        for k in range(n):
            cones.append((p + k * dp, sign * q * (1 if k % 2 == 0 else -1), rng.uniform(0.13, 0.2)))
    elif kind == "row":
        n, dp = int(rng.integers(6, 10)), rng.uniform(1.6, 2.2)
        q = rng.choice([-1.0, 1.0]) * rng.uniform(0.3, 0.7)
        cones = [(p + k * dp, q, rng.uniform(0.13, 0.2)) for k in range(n)]
    elif kind == "maze":
        side = rng.choice([-1.0, 1.0])
        for _ in range(int(rng.integers(3, 5))):
            for q in (0.0, 1.1, 2.2):
                cones.append((p, -side * q, 0.15))
            side = -side
            p += rng.uniform(8.0, 10.0)
    else:  # gap
        width = 2.0 * inflation + rng.uniform(0.1, 0.4)  # between the cone bodies
        qc = rng.uniform(-0.8, 0.8)
        r = 0.15
        for q in (qc - 0.5 * width - r, qc + 0.5 * width + r):
            cones.append((p, q, r))
        for q in np.arange(qc + 0.5 * width + r + 1.1, q_max + 1.2, 1.1):
            cones.append((p, float(q), r))
        for q in np.arange(qc - 0.5 * width - r - 1.1, -q_max - 1.2, -1.1):
            cones.append((p, float(q), r))
    return cones, max(c[0] for c in cones) + 2.0


def drive_through(
    planner: CorridorPlanner,
    frame: CurvilinearFrame,
    p0: float,
    p_end: float,
    obstacles: np.ndarray,
    radius: float,
) -> tuple[bool, bool, list[float], list[float]]:
    """Replan and move along each plan through the field.

    Returns (reached the end, safe, replan wall ms, replan process CPU ms).
    """
    tree = cKDTree(obstacles)
    p, q = p0, 0.0
    yaw = float(frame.heading_at(p0))
    times: list[float] = []
    cpu: list[float] = []
    for _ in range(int(math.ceil((p_end - p0) / STEP_M)) + 5):
        x, y = frame.to_xy(np.array([[p, q]]))[0]
        c0 = time.process_time()
        res = planner.plan((x, y, yaw), obstacles)
        cpu.append(1e3 * (time.process_time() - c0))
        times.append(res.solve_ms)
        pq = densify(res.path_pq, 0.05)
        if np.any(np.abs(pq[:, 1]) > planner.q_max + 1e-6):
            return False, False, times, cpu
        if float(np.min(tree.query(frame.to_xy(pq))[0])) < radius:
            return False, False, times, cpu
        if res.status == "blocked":
            return False, True, times, cpu
        if p >= p_end:
            return True, True, times, cpu
        # the next pose: STEP_M along the plan, heading along it
        xy = frame.to_xy(pq)
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
        u = min(STEP_M, float(s[-1]))
        i = int(min(np.searchsorted(s, u), len(s) - 1))
        d = xy[i] - xy[max(i - 1, 0)]
        p, q = float(np.interp(u, s, pq[:, 0])), float(np.interp(u, s, pq[:, 1]))
        yaw = float(math.atan2(d[1], d[0])) if np.hypot(*d) > 1e-9 else yaw
    return p >= p_end, True, times, cpu


def run_dense(n_layouts: int, seed: int, algorithm: str = "bitstar",
              q_max: float = 2.5) -> dict[str, Any]:
    """Drive through ``n_layouts`` seeded dense fields; success and timing figures."""
    rng = np.random.default_rng(seed + 7919)
    footprint = Footprint()
    frames = {k: CurvilinearFrame(long_path(k)) for k in ("straight", "arc")}
    ok, times, cpu_times, field_ms = [], [], [], []
    from planner.bench import passable_ground_truth  # planner.bench imports this module

    n_passable = 0
    for k in range(n_layouts):
        frame = frames["straight" if k % 2 == 0 else "arc"]
        kind = DENSE_KINDS[k % len(DENSE_KINDS)]
        p0 = float(rng.uniform(1.0, 3.0))
        cones, p_end = dense_layout(rng, kind, p0 + rng.uniform(4.0, 6.0), q_max,
                                    footprint.inflation_m)
        centers = frame.to_xy(np.array([[c[0], c[1]] for c in cones]))
        obstacles = np.vstack([_ring(c, r[2]) for c, r in zip(centers, cones, strict=True)])
        passable = passable_ground_truth(frame, p0, 0.0, p_end - p0, q_max, obstacles,
                                         footprint.inflation_m, resolution_m=0.05)
        n_passable += int(passable)
        planner = CorridorPlanner(frame, q_max=q_max, algorithm=algorithm, footprint=footprint,
                                  seed=seed * 1000 + k)
        reached, safe, t, c = drive_through(planner, frame, p0, p_end, obstacles,
                                            footprint.radius_m)
        ok.append(safe and reached == passable)
        times += t
        cpu_times += c
        field_ms.append(sum(t))
    t_arr = np.asarray(times)
    return {
        "dense_n_layouts": n_layouts,
        "dense_n_passable": n_passable,
        "dense_success_rate": round(float(np.mean(ok)), 4),
        "dense_replans": int(t_arr.size),
        "dense_replan_ms_median": round(float(np.median(t_arr)), 2),
        "dense_replan_ms_p90": round(float(np.percentile(t_arr, 90)), 2),
        "dense_replan_cpu_ms_median": round(float(np.median(cpu_times)), 2),
        "dense_replan_cpu_ms_p90": round(float(np.percentile(cpu_times, 90)), 2),
        "dense_field_ms_median": round(float(np.median(field_ms)), 1),
    }
