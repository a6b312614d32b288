"""Tracking benchmark: how closely the path tracker follows planned detours on the MuJoCo vehicle.

A flat, empty world with a 40 m straight route is built from a small scenario dict. For each
layout of hand-placed obstacles (virtual: the planner is told about them, the world holds no
geometry), the corridor planner plans one detour from the start pose; the tracker then drives
the MuJoCo skid-steer vehicle along it (true pose, tracker at ``repeat.tracker_hz``, physics at
``repeat.physics_hz``) until it has passed the obstacles by ``RUN_OUT_M``. Layouts:

* ``curve``: one cone on the path (a single swerve and the rejoin),
* ``s_curve``: a cone left then a cone right of the path, 6 m apart (an S, as in cones_lot),
* ``barrel``: a wide barrel at q = 0 (a longer, deeper detour).

Each repeat jitters the obstacle positions (+-0.1 m, seeded) so the planner gives other paths.
The lateral error is the true vehicle centre's offset from the planned path (its own
curvilinear frame), sampled at every tracker tick; reported per speed: median, p95 and max of
``|error|`` [m], the smallest footprint clearance to the obstacle points [m] and the measured
realised / commanded yaw-rate ratio the tracker ended with.

The tracker settings are ``PlannerConfig()`` defaults (no per-scenario tuning) with only the
target speed changed; the planner window is ``WINDOW_M`` so that one plan holds the whole
detour (the closed loop replans a 14 m window at 4 Hz). The vehicle has the 250 N m wheels of
every shipped scenario. ``settings="suite"`` uses the shipped scenarios' tracker tuning instead
(fixed yaw-rate ratio 0.45, 1.9 rad/s command limit).
"""

from __future__ import annotations

import math
import time
from typing import Any, Literal

import numpy as np

from planner.config import PlannerConfig
from planner.curvilinear import CurvilinearFrame
from planner.factory import make_planner, make_tracker
from sim.config import parse_scenario
from sim.loop.metrics import footprint_clearance
from sim.world.build import build_world
from sim.world.stepping import Simulation

SPEEDS = (1.0, 1.5)
DEFAULT_REPEATS = 3
RUN_OUT_M = 6.0  # keep measuring this far past the last obstacle [m]
ROUTE_START_X = -20.0
JITTER_M = 0.1
WINDOW_M = 24.0  # one plan holds the whole detour: the error is measured against one path
TARGETS = {1.0: {"median_m": 0.15, "p95_m": 0.35}}  # issue 16
# (p along the route [m], q [m], radius [m]) of the virtual obstacles
LAYOUTS: dict[str, list[tuple[float, float, float]]] = {
    "curve": [(8.0, 0.2, 0.2)],
    "s_curve": [(6.0, 0.3, 0.2), (12.0, -0.3, 0.2)],
    "barrel": [(8.0, 0.0, 0.4)],
}
SUITE_PLANNER = {"yaw_rate_ratio": 0.45, "adapt_slip": False, "max_omega_radps": 1.9}
SUITE_VEHICLE = {"wheel_torque_limit_nm": 250.0}
Settings = Literal["default", "suite"]


def scenario_dict(speed: float, settings: Settings = "default", seed: int = 0) -> dict[str, Any]:
    """A flat 50 x 20 m world with a 40 m straight route, no objects, no changes."""
    planner: dict[str, Any] = {"target_speed_mps": speed, "seed": seed, "window_m": WINDOW_M}
    vehicle: dict[str, Any] = dict(SUITE_VEHICLE)
    if settings == "suite":
        planner.update(SUITE_PLANNER)
    return {
        "name": "tracking_bench",
        "seed": seed,
        "world": {"extent_m": [50.0, 20.0]},
        "route": {"waypoints": [[ROUTE_START_X, 0.0], [-ROUTE_START_X, 0.0]]},
        "planner": planner,
        "vehicle": vehicle,
    }


def _disc(p: float, q: float, r: float, n: int = 16) -> np.ndarray:
    """Obstacle points on a disc boundary and its centre, route frame = world (x = p - 20)."""
    a = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    c = np.array([ROUTE_START_X + p, q])
    return np.vstack([c + r * np.stack([np.cos(a), np.sin(a)], axis=1), c[None]])


def drive_detour(speed: float, layout: list[tuple[float, float, float]],
                 settings: Settings = "default", seed: int = 0) -> dict[str, Any]:
    """Plan one detour around ``layout`` and drive it; errors and clearances of the run."""
    sc = parse_scenario(scenario_dict(speed, settings, seed))
    world = build_world(sc, "repeat")
    sim, vehicle = Simulation(world), world.vehicle
    route_xy = world.route.xy
    obstacles = np.vstack([_disc(*o) for o in layout])
    radii = np.zeros(len(obstacles))  # points: the footprint's distance to each
    pc: PlannerConfig = sc.planner
    plan = make_planner(pc, route_xy).plan(vehicle.pose2d(), obstacles, 0.0)
    if plan.status == "blocked":
        raise RuntimeError(f"layout {layout} is blocked for the planner")
    tracker = make_tracker(pc, plan.path_xy)
    frame = CurvilinearFrame(plan.path_xy)
    n_phys = max(1, int(round(1.0 / sc.repeat.tracker_hz / sim.dt)))
    x_end = ROUTE_START_X + max(o[0] for o in layout) + RUN_OUT_M
    errors, clearance = [], math.inf
    hint = None
    t_max = 3.0 * (x_end - ROUTE_START_X) / speed + 10.0
    while sim.time < t_max:
        x, y, yaw = vehicle.pose2d()
        if x >= x_end:
            break
        p, q = frame.to_pq(np.array([[x, y]]), p_hint=hint)[0]
        hint = float(p)
        errors.append(abs(float(q)))
        clearance = min(clearance, float(np.min(footprint_clearance(
            (x, y, yaw), sc.vehicle.length_m, sc.vehicle.width_m, obstacles, radii))))
        v, w = tracker.command(x, y, yaw, vehicle.velocity()[0], t=sim.time)
        vehicle.set_command(v, w)
        sim.step(n_phys)
    return {"errors": np.asarray(errors), "clearance_m": clearance,
            "mean_speed_mps": (vehicle.pose2d()[0] - ROUTE_START_X) / max(sim.time, 1e-9),
            "yaw_rate_ratio": tracker.yaw_rate_ratio, "sim_time_s": sim.time,
            "reached": bool(vehicle.pose2d()[0] >= x_end)}


def run_benchmark(*, repeats: int | None = None, seed: int = 0,
                  settings: Settings = "default") -> dict[str, Any]:
    """Lateral tracking error per speed over every layout and ``repeats`` jittered copies.

    Returns:
        ``{"settings", "repeats", "speeds": {"1.0": {"median_m", "p95_m", "max_m",
        "min_clearance_m", "yaw_rate_ratio", "mean_speed_mps", "runs", "reached",
        "per_layout": {...}}, ...},
        "targets", "pass", "wall_s"}``.
    """
    n = DEFAULT_REPEATS if repeats is None else int(repeats)
    if n < 1:
        raise ValueError(f"repeats must be >= 1, got {n}")
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    speeds: dict[str, Any] = {}
    for speed in SPEEDS:
        all_err, per_layout, clear, ratios, reached, vmean = [], {}, math.inf, [], 0, []
        for name, layout in LAYOUTS.items():
            errs = []
            for k in range(n):
                jit = [(p + rng.uniform(-JITTER_M, JITTER_M), q + rng.uniform(-JITTER_M, JITTER_M),
                        r) for p, q, r in layout]
                run = drive_detour(speed, jit, settings, seed=seed * 1000 + k)
                errs.append(run["errors"])
                clear = min(clear, run["clearance_m"])
                ratios.append(run["yaw_rate_ratio"])
                vmean.append(run["mean_speed_mps"])
                reached += run["reached"]
            e = np.concatenate(errs)
            all_err.append(e)
            per_layout[name] = {"median_m": float(np.median(e)),
                                "p95_m": float(np.percentile(e, 95)), "max_m": float(e.max())}
        e = np.concatenate(all_err)
        speeds[f"{speed:.1f}"] = {
            "median_m": float(np.median(e)), "p95_m": float(np.percentile(e, 95)),
            "max_m": float(e.max()), "min_clearance_m": clear,
            "yaw_rate_ratio": float(np.median(ratios)), "mean_speed_mps": float(np.mean(vmean)),
            "runs": n * len(LAYOUTS),
            "reached": reached, "per_layout": per_layout,
        }
    ok = all(speeds[f"{v:.1f}"][k] <= lim for v, t in TARGETS.items() for k, lim in t.items())
    flat = {f"lateral_{k}_m_at_{v}": speeds[v][f"{k}_m"] for v in speeds for k in ("median", "p95")}
    return {**flat, "settings": settings, "repeats": n, "speeds": speeds,
            "targets": {f"{v:.1f}": t for v, t in TARGETS.items()}, "pass": bool(ok),
            "wall_s": time.perf_counter() - t0}
