"""Factories: unpack a :class:`~planner.config.PlannerConfig` into explicit arguments."""

from __future__ import annotations

import numpy as np

from planner.collision import Footprint
from planner.config import PlannerConfig
from planner.corridor_planner import CorridorPlanner
from planner.curvilinear import CurvilinearFrame
from planner.obstacles import ObstacleMemory
from planner.safety import SafetyMonitor
from planner.tracker import PathTracker
from planner.yielding import MovingObstacles


def make_planner(config: PlannerConfig, teach_path_xy: np.ndarray) -> CorridorPlanner:
    """Corridor planner over the teach path ``(N, 2)`` map frame [m]."""
    return CorridorPlanner(
        CurvilinearFrame(teach_path_xy),
        q_max=config.q_max_m,
        window_m=config.window_m,
        lookahead_m=config.lookahead_m,
        alpha=config.alpha,
        algorithm=config.algorithm,
        footprint=Footprint(config.footprint_length_m, config.footprint_width_m, config.margin_m),
        resolution_m=config.grid_resolution_m,
        stop_buffer_m=config.stop_buffer_m,
        rejoin_m=config.rejoin_m,
        outside_tol_m=config.outside_tol_m,
        seed=config.seed,
        refine_iterations=config.refine_iterations,
        max_iterations=config.max_iterations,
        deterministic=config.deterministic,
        time_budget_ms=config.time_budget_ms,
        samples_per_batch=config.samples_per_batch,
        homotopy_hysteresis=config.homotopy_hysteresis,
    )


def make_tracker(
    config: PlannerConfig, path_xy: np.ndarray, control_dt: float | None = None
) -> PathTracker:
    """Path tracker over ``path_xy`` ``(N, 2)`` map frame [m]; ``control_dt`` [s] call period."""
    return PathTracker(
        path_xy,
        target_speed=config.target_speed_mps,
        max_speed=config.max_speed_mps,
        max_omega=config.max_omega_radps,
        k_lateral=config.k_lateral,
        k_heading=config.k_heading,
        max_accel=config.max_accel_mps2,
        yaw_rate_ratio=config.yaw_rate_ratio,
        adapt_slip=config.adapt_slip,
        control_dt=control_dt,
        near_speed=config.near_obstacle_speed_mps,
        slow_clearance_m=Footprint(config.footprint_length_m, config.footprint_width_m,
                                   config.margin_m).inflation_m,
        near_gap_m=config.near_obstacle_gap_m,
    )


def make_obstacle_memory(config: PlannerConfig) -> ObstacleMemory:
    """Obstacle memory with the configured persistence rules."""
    return ObstacleMemory(
        n_frames=config.memory_frames,
        support_radius_m=config.support_radius_m,
        min_support=config.min_support,
        max_age_s=config.memory_max_age_s,
        blind_radius_m=config.blind_radius_m,
        blind_max_age_s=config.blind_max_age_s,
        blind_height_m=config.blind_height_m,
    )


def make_safety_monitor(config: PlannerConfig) -> SafetyMonitor | None:
    """Safety monitor for the configured footprint and braking figures (None if disabled)."""
    if not config.safety_enabled:
        return None
    return SafetyMonitor(
        length_m=config.footprint_length_m,
        width_m=config.footprint_width_m,
        margin_m=config.safety_margin_m,
        decel_mps2=config.safety_decel_mps2,
        latency_s=config.safety_latency_s,
        min_speed_mps=config.safety_min_speed_mps,
        release_speed_mps=min(config.safety_release_speed_mps, config.max_speed_mps),
    )


def make_moving_obstacles(config: PlannerConfig) -> MovingObstacles | None:
    """Tracker of moving obstacles for yielding (None if ``yield_enabled`` is false)."""
    if not config.yield_enabled:
        return None
    return MovingObstacles(trail_s=config.memory_max_age_s + 0.5,
                           static_keep_s=max(config.blind_max_age_s, config.memory_max_age_s)
                           + 0.5)
