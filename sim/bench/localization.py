"""``lasersam bench localization``: every localization mode on the same scans, in two halves.

Single shot (this module, figures unprefixed) is open loop, below; the sequence half
(:mod:`sim.bench.localization_sequence`, figures prefixed ``seq_``) mirrors the loop: each mode
tracks its own estimate along a repeat trajectory from wheel odometry with slip.

Single shot:

For each scenario of :data:`SCENARIOS` (teach from the cache, taught once if missing), ``repeats``
poses are drawn along the taught route (evenly spaced vertices, each shifted by up to 0.5 m
along and across the route and turned by N(0, 3 deg)); the repeat world's LiDAR casts one scan at
each (sensor at rest: no deskewing), and every mode registers the same scan from the same prior:
the true pose composed with N(0, :data:`PRIOR_XY_M`) in x and y and N(0, :data:`PRIOR_YAW_DEG`) in
yaw (the error a frame's odometry prior carries when the last estimate was off by that much).

Modes (:data:`MODES`): ``icp`` (the default: GICP with solution remapping, blind directions keep
the prior), ``icp_detect`` (plain GICP: the previous default), ``kiss_icp`` and ``genz_icp``
(their registrations against the same submap, :mod:`sim.robot.peers`; skipped when the
``peers`` extra is missing). ``prior`` is the prior itself: a mode is only useful below it.

Figures per mode: position error p50 / p95 / max [m] over all scans, median wall and process-CPU
time per scan [ms] (the registration call; the submap's preprocessing, cached per vertex, is not
timed: each scan forgets the previous vertex, so the one prepared is the one used), rejected
registrations; ``icp_p95_minus_best_peer_m`` (<= 0: the default at least as good as the best
peer); per GICP mode the NEES of its covariance (:mod:`sim.robot.covariance`, blind directions
keeping the prior's known covariance) over independent scans, the figures of
:func:`~sim.bench.localization_sequence.nees_figures` unprefixed. Open loop, so the remapped
mode's error along a blind direction is the prior's: in closed loop the prior is the wheel
odometry of one period, which is far better than 0.2 m.
"""

from __future__ import annotations

import importlib.util
import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from sim.bench.localization_sequence import nees_figures, sequence_errors
from sim.config import LocalizationConfig, load_scenario
from sim.progress import progress_bar
from sim.robot.covariance import nees, planar_error, result_covariance
from sim.robot.localization import make_registration
from sim.robot.pose import pose2d_to_matrix
from sim.scenarios import find_scenario

# scenario name (@seed overrides the scenario's seed; its teach is cached per seed)
SCENARIOS: tuple[str, ...] = ("flat_lot", "forest", "pedestrian_triggered@19", "loc_three_poles",
                              "loc_straight_track", "loc_tree_corridor", "loc_snowfield")
MODES: dict[str, dict[str, Any]] = {
    "icp": {"mode": "icp", "degeneracy": "remap"},
    "icp_detect": {"mode": "icp", "degeneracy": "detect"},
    "kiss_icp": {"mode": "kiss_icp"},
    "genz_icp": {"mode": "genz_icp"},
}
PRIOR_XY_M = 0.2  # prior error std in x and y [m]
PRIOR_YAW_DEG = 1.0  # prior yaw error std [deg]
SCANS_PER_SCENARIO = 12
FRAMES_PER_SCAN = 5  # sequence frames per scenario = 5 x its single-shot scans


def _available(mode: str) -> bool:
    peer = MODES[mode]["mode"]
    return peer == "icp" or importlib.util.find_spec(peer) is not None


def _scenario(name: str) -> Any:
    base, _, seed = name.partition("@")
    sc = load_scenario(find_scenario(base))
    return sc.model_copy(update={"seed": int(seed)}) if seed else sc


def _poses(teach: Any, n: int, rng: np.random.Generator) -> list[np.ndarray]:
    """``n`` true vehicle poses (4, 4) near evenly spaced teach vertices."""
    K = len(teach.vertex_poses)
    ks = np.linspace(1, max(K - 2, 1), n).round().astype(int)
    out = []
    for k in ks:
        d = rng.uniform(-0.5, 0.5, 2)
        out.append(teach.vertex_poses[k] @ pose2d_to_matrix(d[0], d[1],
                                                            np.deg2rad(rng.normal(0, 3.0))))
    return out


def _setup(name: str, rng: np.random.Generator, cache_dir: str | None) -> tuple[Any, Any, Any]:
    """The scenario, its teach record (cached) and the repeat world's LiDAR."""
    from sim.sensors.lidar import Lidar
    from sim.teach.cache import load_or_teach
    from sim.world.build import build_world

    sc = _scenario(name)
    teach, _ = load_or_teach(sc, cache_dir=cache_dir)
    world = build_world(sc, "repeat")
    return sc, teach, Lidar(world, sc.lidar, np.random.default_rng(rng.integers(2**31)))


def scenario_errors(teach: Any, lidar: Any, modes: list[str], n: int,
                    rng: np.random.Generator) -> dict[str, dict[str, list[float]]]:
    """Single shot, per mode (and ``prior``): errors [m], wall and CPU times [ms], fallbacks."""
    T_vs = teach.T_vehicle_sensor
    loc = {m: make_registration(LocalizationConfig(**MODES[m]), teach.vertex_poses,
                                lambda k: teach.submap(k)[0], T_vs) for m in modes}
    out: dict[str, dict[str, list[float]]] = {
        m: {"err": [], "ms": [], "cpu_ms": [], "fallback": [], "nees": [], "nees_raw": []}
        for m in [*modes, "prior"]}
    sy = np.deg2rad(PRIOR_YAW_DEG)
    P_prior = np.diag([PRIOR_XY_M**2, PRIOR_XY_M**2, sy**2])  # isotropic in xy: any frame
    for T_true in _poses(teach, n, rng):
        T_ws = T_true @ T_vs
        scan = lidar.scan(T_ws, T_ws, 0.0)
        e = rng.normal(0.0, 1.0, 3)
        prior = T_true @ pose2d_to_matrix(PRIOR_XY_M * e[0], PRIOR_XY_M * e[1], sy * e[2])
        out["prior"]["err"].append(float(np.linalg.norm(prior[:2, 3] - T_true[:2, 3])))
        for m, reg in loc.items():
            stride = max(1, len(scan) // reg.max_source_points)  # as IcpLocalization does
            reg.reset()  # an independent scan: no previous vertex to keep
            reg.prepare(reg.nearest_vertex((prior[0, 3], prior[1, 3])))  # not timed: cached
            w0, c0 = time.perf_counter(), time.process_time()
            res = reg.localize(scan.xyz[::stride], prior)
            out[m]["cpu_ms"].append((time.process_time() - c0) * 1e3)
            out[m]["ms"].append((time.perf_counter() - w0) * 1e3)
            err = float(np.linalg.norm(res.T_world_vehicle[:2, 3] - T_true[:2, 3]))
            out[m]["err"].append(err)
            out[m]["fallback"].append(float(res.fallback))
            P = result_covariance(res, P_prior, T_vs)
            if P is not None:  # independent scans: the prior's covariance is the one drawn
                e = planar_error(res.T_world_vehicle, T_true)
                out[m]["nees"].append(nees(e, P))
                out[m]["nees_raw"].append(nees(e, result_covariance(res, P_prior, T_vs, 1.0)))
    return out


def _figures(fig: dict[str, Any], prefix: str, modes: list[str],
             pooled: dict[str, dict[str, list[float]]],
             per_scenario: dict[str, dict[str, dict[str, list[float]]]]) -> None:
    """Add the pooled and per-scenario figures of one half (``prefix`` "" or "seq_") to fig."""
    for m, d in pooled.items():
        err = np.asarray(d["err"])
        fig[f"{prefix}{m}_p50_m"] = round(float(np.percentile(err, 50)), 4)
        fig[f"{prefix}{m}_p95_m"] = round(float(np.percentile(err, 95)), 4)
        fig[f"{prefix}{m}_max_m"] = round(float(err.max()), 4)
        if d["ms"]:
            fig[f"{prefix}{m}_ms"] = round(float(np.median(d["ms"])), 2)
            fig[f"{prefix}{m}_cpu_ms"] = round(float(np.median(d["cpu_ms"])), 2)
            fig[f"{prefix}{m}_mean_ms"] = round(float(np.mean(d["ms"])), 2)
            fig[f"{prefix}{m}_fallbacks"] = int(sum(d["fallback"]))
    for s, res in per_scenario.items():
        for m, d in res.items():
            fig[f"{prefix}{m}_p95_m@{s}"] = round(float(np.percentile(d["err"], 95)), 4)
            fig[f"{prefix}{m}_max_m@{s}"] = round(float(np.max(d["err"])), 4)
    peers = [fig[f"{prefix}{m}_p95_m"] for m in modes if m in ("kiss_icp", "genz_icp")]
    fig[f"{prefix}icp_p95_minus_best_peer_m"] = (
        round(fig[f"{prefix}icp_p95_m"] - min(peers), 4) if peers else None)


def run_benchmark(*, repeats: int | None = None, seed: int = 0,
                  scenarios: tuple[str, ...] = SCENARIOS,
                  progress: Callable[[str], None] | None = None,
                  cache_dir: str | None = None) -> dict[str, Any]:
    """Localization error and time per scan of every mode over ``scenarios``.

    Args:
        repeats: scans per scenario (default :data:`SCANS_PER_SCENARIO`).
        seed: the poses, priors and LiDAR noise.
        scenarios: scenario names (``name@seed`` for another seed's world).
        progress: called with each scenario's name before it runs.
        cache_dir: teach cache (default ``$LASERSAM_CACHE``, else the runner's default).

    Returns:
        Flat figures. Single shot: ``scans``, ``modes`` and, per mode M (``prior`` too),
        ``M_p50_m``, ``M_p95_m``, ``M_max_m``; per registration mode ``M_ms`` (median wall),
        ``M_cpu_ms`` (median process CPU), ``M_mean_ms`` and ``M_fallbacks``; per scenario S
        ``M_p95_m@S`` and ``M_max_m@S``; ``icp_p95_minus_best_peer_m``. Sequence
        (:mod:`sim.bench.localization_sequence`, ``FRAMES_PER_SCAN x repeats`` frames per
        scenario): the same figures prefixed ``seq_`` (``odometry`` in place of ``prior``) and
        ``seq_frames``; the NEES of each covariance
        (:func:`~sim.bench.localization_sequence.nees_figures`).
    """
    n = int(repeats or SCANS_PER_SCENARIO)
    frames = FRAMES_PER_SCAN * n
    rng = np.random.default_rng(seed)
    modes = [m for m in MODES if _available(m)]
    halves: dict[str, dict[str, dict[str, dict[str, list[float]]]]] = {"": {}, "seq_": {}}
    t0 = time.perf_counter()
    cache = cache_dir if cache_dir is not None else os.environ.get("LASERSAM_CACHE")
    for name in progress_bar(scenarios, desc="bench localization", unit="scenario", leave=False):
        if progress is not None:
            progress(name)
        sc, teach, lidar = _setup(name, rng, cache)
        halves[""][name] = scenario_errors(teach, lidar, modes, n, rng)
        halves["seq_"][name] = sequence_errors(sc, teach, lidar, {m: MODES[m] for m in modes},
                                               frames, rng)
    fig: dict[str, Any] = {"scans": n * len(scenarios), "modes": ",".join(modes),
                           "prior_xy_std_m": PRIOR_XY_M, "prior_yaw_std_deg": PRIOR_YAW_DEG}
    for prefix, per_scenario in halves.items():
        pooled: dict[str, dict[str, list[float]]] = {}
        for res in per_scenario.values():
            for m, d in res.items():
                for k, v in d.items():
                    pooled.setdefault(m, {}).setdefault(k, []).extend(v)
        _figures(fig, prefix, modes, pooled, per_scenario)
    nees_figures(fig, halves[""], "")
    nees_figures(fig, halves["seq_"])
    fig["seq_frames"] = len(pooled["odometry"]["err"])
    fig["wall_s"] = round(time.perf_counter() - t0, 1)
    return fig
