"""The sequence half of ``lasersam bench localization``: every mode tracks itself, as the loop does.

The single-shot half (:mod:`sim.bench.localization`) starts every scan from a prior 0.2 m off;
the loop never does. Here every mode follows one repeat trajectory of the scenario
(:func:`repeat_trajectory`: the taught route from its first vertex at the repeat speed, weaving
up to 0.5 m off it, one pose per LiDAR period) and localizes each scan from its *own* previous
estimate moved by the wheel odometry of that period: the loop's
:class:`~sim.robot.localization.Odometry` with its default slip noise, one noisy increment per
period drawn from the seed and shared by every mode (one odometry, several localizers). The scans
are cast while the sensor moves (the modes deskew them as in the loop) and each mode is the loop's
own :func:`~sim.robot.localization.make_localization` object. A mode that loses itself stays lost:
its error is carried into the next prior, as in the loop. ``odometry`` is dead reckoning alone (the
same increments, no registration): a mode is only useful below it.

Figures per mode (prefix ``seq_``): position error p50 / p95 / max [m] over all frames, median
wall and process-CPU time per scan [ms] of the whole ``localize`` call (deskewing, registration
and, when the vertex changes, preparing the new target submap: the mean shows that amortised
cost; the teach record's own lazy submap assembly is done before timing), rejected registrations.

Covariance (:mod:`sim.robot.covariance`): each GICP mode's estimate carries its world (x, y, yaw)
covariance, predicted with the odometry's noise model at every increment and updated by every
registration; ``odometry`` carries the dead-reckoned one. Per frame the NEES of the true planar
error under it (``nees``: the calibrated covariance the estimate carries; ``nees_raw``: the same
with the registration's residual-scaled inverse Hessian uninflated), and per scenario
(:func:`nees_figures`) the mean NEES against its two-sided 95 % chi-square bounds for 3 degrees
of freedom (:func:`~sim.robot.covariance.nees_bounds`). The frames of one sequence are not
independent (the error along a blind direction carries over, dead reckoning's error is a random
walk), and the bounds of independent samples reject even the odometry's exact noise model. So
each scenario's test is made twice: with the bounds of independent samples (``_inside``), and
with those of the series' effective sample size (``_inside_eff``: ``n / tau``, ``tau`` its
integrated autocorrelation time, :func:`~sim.robot.covariance.effective_samples`). The
odometry row, whose covariance is its own exact noise model, checks that yardstick.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from sim.config import LocalizationConfig
from sim.robot.covariance import (
    PoseCovariance,
    effective_samples,
    nees,
    nees_bounds,
    planar_error,
)
from sim.robot.localization import Odometry, make_localization, make_registration
from sim.robot.pose import pose2d_to_matrix

WEAVE_M = 0.5  # largest lateral offset of the repeat trajectory from the taught route [m]
WEAVE_PERIOD_M = 10.0  # route length of one weave [m]


def repeat_trajectory(vertex_poses: np.ndarray, step_m: float, frames: int,
                      amplitude_m: float, period_m: float = WEAVE_PERIOD_M) -> list[np.ndarray]:
    """``frames + 1`` true vehicle poses (4, 4), ``step_m`` apart along the taught route.

    The route is the polyline of the vertices' xy (heading and height interpolated between
    them); pose i lies at arc length ``s = i * step_m``, offset to the left by
    ``amplitude_m * sin(2 pi s / period_m)`` (0 at the start: the repeat starts localized on the
    route) and turned by the offset's slope. Stops at the route's end (fewer poses then).
    """
    poses = np.asarray(vertex_poses, np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4) or len(poses) < 2:
        raise ValueError(f"vertex_poses must be (K>=2, 4, 4), got {poses.shape}")
    if step_m <= 0 or frames < 1:
        raise ValueError(f"step_m must be > 0 and frames >= 1, got {step_m}, {frames}")
    xy = poses[:, :2, 3]
    s_v = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))]
    yaw_v = np.unwrap(np.arctan2(poses[:, 1, 0], poses[:, 0, 0]))
    s = np.arange(frames + 1) * step_m
    s = s[s <= s_v[-1]]
    x, y = np.interp(s, s_v, xy[:, 0]), np.interp(s, s_v, xy[:, 1])
    z, yaw = np.interp(s, s_v, poses[:, 2, 3]), np.interp(s, s_v, yaw_v)
    w = 2.0 * np.pi / period_m
    d, slope = amplitude_m * np.sin(w * s), amplitude_m * w * np.cos(w * s)
    x, y = x - d * np.sin(yaw), y + d * np.cos(yaw)
    return [pose2d_to_matrix(x[i], y[i], yaw[i] + np.arctan(slope[i]), z=z[i])
            for i in range(len(s))]


def sequence_errors(sc: Any, teach: Any, lidar: Any, modes: dict[str, dict[str, Any]],
                    frames: int, rng: np.random.Generator) -> dict[str, dict[str, list[float]]]:
    """Per mode (and ``odometry``): errors [m], wall and CPU times [ms], fallbacks per frame.

    ``sc``: the scenario; ``teach``: its teach record; ``lidar``: the repeat world's LiDAR;
    ``modes``: name -> :class:`~sim.config.LocalizationConfig` fields.
    """
    period = 1.0 / sc.lidar.rate_hz
    amplitude = float(rng.uniform(0.5, 1.0) * rng.choice([-1.0, 1.0]) * WEAVE_M)
    traj = repeat_trajectory(teach.vertex_poses, sc.repeat.target_speed_mps * period, frames,
                             amplitude)
    T_vs = teach.T_vehicle_sensor
    near = {teach.nearest_vertex(T[:2, 3]) for T in traj}
    for k in range(max(min(near) - 3, 0), min(max(near) + 4, len(teach.vertex_poses))):
        teach.submap(k)  # the teach record assembles submaps lazily: its cost, not a mode's
    loc = {}
    odometry = Odometry(np.random.default_rng(rng.integers(2**31)))  # the loop's noise model
    for m, fields in modes.items():
        cfg = LocalizationConfig(**fields)
        reg = make_registration(cfg, teach.vertex_poses, lambda k: teach.submap(k)[0], T_vs)
        loc[m] = make_localization(cfg, reg, lambda: traj[0], period, rng, odometry=odometry)
    est = {m: traj[0].copy() for m in [*modes, "odometry"]}
    # the covariance each estimate carries (calibrated) and the raw one (inflation 1)
    cov = {m: getattr(loc.get(m), "covariance", None) for m in est}
    cov["odometry"] = PoseCovariance(odometry, T_vs)
    raw = {m: PoseCovariance(odometry, T_vs, inflation=1.0) for m in est if cov[m] is not None}
    out: dict[str, dict[str, list[float]]] = {
        m: {"err": [], "ms": [], "cpu_ms": [], "fallback": [], "nees": [], "nees_raw": []}
        for m in est}
    for i in range(1, len(traj)):
        T_prev, T_now = traj[i - 1], traj[i]
        scan = lidar.scan(T_prev @ T_vs, T_now @ T_vs, (i - 1) * period)
        step = odometry.predict(np.eye(4), T_prev, T_now)  # one noisy increment for every mode
        for m in est:
            prior = est[m] @ step
            for c in (cov[m], raw.get(m)):
                if c is not None:
                    c.predict(est[m], prior)
            P = P_raw = cov["odometry"].P if m == "odometry" else None
            if m == "odometry":
                est[m] = prior
            else:
                w0, c0 = time.perf_counter(), time.process_time()
                pe = loc[m].localize(scan, prior)
                out[m]["cpu_ms"].append((time.process_time() - c0) * 1e3)
                out[m]["ms"].append((time.perf_counter() - w0) * 1e3)
                out[m]["fallback"].append(float(pe.fallback))
                est[m] = pe.T_world_vehicle
                P = pe.cov_xy_yaw
                if m in raw and pe.registration is not None:
                    P_raw = raw[m].update(pe.registration)
            out[m]["err"].append(float(np.linalg.norm(est[m][:2, 3] - T_now[:2, 3])))
            e = planar_error(est[m], T_now)
            if P is not None and P_raw is not None:
                out[m]["nees"].append(nees(e, P))
                out[m]["nees_raw"].append(nees(e, P_raw))
    return out


def nees_figures(fig: dict[str, Any], per_scenario: dict[str, dict[str, dict[str, list[float]]]],
                 prefix: str = "seq_") -> None:
    """Add the NEES figures of one half (``prefix`` ``seq_`` or ``""``) to ``fig``.

    Per scenario S and mode M with a covariance: ``seq_M_nees@S`` (mean NEES, calibrated),
    ``seq_M_nees_raw@S`` (uninflated), ``seq_M_nees_lo@S`` / ``seq_M_nees_hi@S`` (the 95 %
    bounds of a mean of that many 3-DOF samples) and ``seq_M_nees_inside@S`` (calibrated mean
    within them); ``seq_M_nees_neff@S`` (the series' effective sample size), its bounds
    ``seq_M_nees_lo_eff@S`` / ``seq_M_nees_hi_eff@S`` and ``seq_M_nees_inside_eff@S``; over
    the scenarios ``seq_M_nees_inside`` and ``seq_M_nees_inside_eff`` (scenarios inside),
    ``seq_M_nees_scenarios``, and the pooled frames' ``seq_M_nees`` (mean NEES, calibrated),
    ``seq_M_nees_raw``, ``seq_M_nees_lo`` / ``seq_M_nees_hi`` and ``seq_M_nees_pooled_inside``.
    """
    inside: dict[str, int] = {}
    inside_eff: dict[str, int] = {}
    counted: dict[str, int] = {}
    pooled: dict[str, tuple[list[float], list[float]]] = {}
    for s, res in per_scenario.items():
        for m, d in res.items():
            x = np.asarray(d.get("nees", []), np.float64)
            ok = np.isfinite(x)
            if not ok.any():
                continue
            lo, hi = nees_bounds(int(ok.sum()))
            mean = float(x[ok].mean())
            raw = np.asarray(d["nees_raw"], np.float64)
            fig[f"{prefix}{m}_nees@{s}"] = round(mean, 3)
            fig[f"{prefix}{m}_nees_raw@{s}"] = round(float(np.nanmean(raw)), 3)
            fig[f"{prefix}{m}_nees_lo@{s}"] = round(lo, 3)
            fig[f"{prefix}{m}_nees_hi@{s}"] = round(hi, 3)
            fig[f"{prefix}{m}_nees_inside@{s}"] = bool(lo <= mean <= hi)
            inside[m] = inside.get(m, 0) + int(lo <= mean <= hi)
            neff = effective_samples(x[ok])
            lo_e, hi_e = nees_bounds(neff)
            fig[f"{prefix}{m}_nees_neff@{s}"] = round(neff, 1)
            fig[f"{prefix}{m}_nees_lo_eff@{s}"] = round(lo_e, 3)
            fig[f"{prefix}{m}_nees_hi_eff@{s}"] = round(hi_e, 3)
            fig[f"{prefix}{m}_nees_inside_eff@{s}"] = bool(lo_e <= mean <= hi_e)
            inside_eff[m] = inside_eff.get(m, 0) + int(lo_e <= mean <= hi_e)
            counted[m] = counted.get(m, 0) + 1
            cal_raw = pooled.setdefault(m, ([], []))
            cal_raw[0].extend(x[ok].tolist())
            cal_raw[1].extend(raw[np.isfinite(raw)].tolist())
    for m, n in counted.items():
        fig[f"{prefix}{m}_nees_inside"] = inside[m]
        fig[f"{prefix}{m}_nees_inside_eff"] = inside_eff[m]
        fig[f"{prefix}{m}_nees_scenarios"] = n
        cal, raw_all = pooled[m]
        lo, hi = nees_bounds(len(cal))
        fig[f"{prefix}{m}_nees"] = round(float(np.mean(cal)), 3)
        fig[f"{prefix}{m}_nees_raw"] = round(float(np.mean(raw_all)), 3)
        fig[f"{prefix}{m}_nees_lo"], fig[f"{prefix}{m}_nees_hi"] = round(lo, 3), round(hi, 3)
        fig[f"{prefix}{m}_nees_pooled_inside"] = bool(lo <= np.mean(cal) <= hi)
