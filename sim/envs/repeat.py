"""Gymnasium environment for repeat runs: ``lasersam/Repeat-v0``.

One episode is one repeat of a scenario (the teach pass is run once and cached); one step is one
LiDAR period (``1 / scenario.lidar.rate_hz`` s, 0.1 s by default) of the closed-loop runner
:class:`sim.loop.session.RepeatSession`, driven by the agent's ``(v, omega)`` instead of the
built-in tracker. Perception and localization run either way, so a policy can use or ignore the built-in
LaserSAM output.

Spaces (world = map frame; robot frame: x forward, y left). ``state`` and ``path_ahead`` come
from the true vehicle pose, as the runner reports ``p, q`` (privileged but exact); ``changes``
are placed with the localization estimate, as the robot would see them:

- action: ``Box(-1, 1, (2,), float32)``: ``v = a[0] * max_speed``, ``omega = a[1] * max_omega``
  with the scenario's commanded limits ``[planner] max_speed_mps`` / ``max_omega_radps``
  (defaults 1.5 m/s and 0.85 rad/s). ``omega`` is the commanded (wheel-level) yaw rate, the one
  the built-in tracker sends; the skid-steer realises only a fraction of it (wheel scrub).
  Out-of-range values are clipped; a wrong shape or NaN is an error.
- observation ``Dict``:
  ``state`` (4,) float32 ``[p m, q m, heading error rad, speed m/s]`` relative to the teach path;
  ``path_ahead`` (path_points, 2) float32 robot frame [m], the teach path resampled every
  ``path_spacing_m`` from the robot's ``p`` (padded with the last point past the end);
  ``lidar_range`` (beams, columns) float32 [m], 0 = no return; ``lidar_intensity`` (beams,
  columns) float32; ``changes`` (change_points, 3) float32: LaserSAM's latest changed points,
  robot frame ``x, y`` [m] and a valid flag (1/0), the nearest ``change_points`` first.

Reward per step (every term in ``info["reward_terms"]``, the reward is their sum):
``progress = w.progress * (p_t - p_{t-1})``; ``collision = -w.collision`` on a new contact;
``lateral = -w.lateral * max(|q| - w.lateral_dead_band_m, 0) * dt``; ``corridor_exit =
-w.corridor_exit`` when the episode ends by leaving the corridor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sim.config import ChangeConfig, Scenario, load_scenario

MAX_SPEED_MPS = 1.5  # default action scale: a[0] = 1 -> 1.5 m/s (DESIGN: tracker max speed)
MAX_OMEGA_RADPS = 0.85  # default action scale: a[1] = 1 -> 0.85 rad/s
# Episode end reasons of the runner that terminate (the MDP really ends there); "timeout" (the
# scenario's own time limit) truncates instead, like max_episode_steps.
TERMINAL_REASONS = frozenset({"goal", "collision", "left_corridor", "non_finite", "blocked"})
_STATE_SPEED_LIMIT = 5.0  # |speed| bound of the state box [m/s]
_ARC_LENGTH_LIMIT_M = 10_000.0  # p bound of the state box [m]
_LATERAL_LIMIT_M = 1_000.0  # |q| and |path_ahead| bound [m]


class EnvConfigError(ValueError):
    """A constructor argument, reset option or action given to :class:`RepeatEnv` is invalid."""


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the reward terms (all >= 0; penalties enter the reward negated).

    progress: per metre of arc length gained along the teach path; collision: per new
    collision; lateral: per metre of ``|q|`` beyond ``lateral_dead_band_m``, per second;
    corridor_exit: once, when the episode ends by leaving the corridor.
    """

    progress: float = 1.0
    collision: float = 10.0
    lateral: float = 1.0
    lateral_dead_band_m: float = 0.5
    corridor_exit: float = 10.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise EnvConfigError(
                    f"reward weight {f.name} must be a finite number >= 0, got {v!r}"
                )


# --------------------------------------------------------------------------- pure helpers
def scale_action(
    action: Any, max_speed: float = MAX_SPEED_MPS, max_omega: float = MAX_OMEGA_RADPS
) -> tuple[float, float]:
    """Map a normalised action (2,) in [-1, 1] to ``(v [m/s], omega [rad/s])``.

    ``v = a[0] * max_speed``, ``omega = a[1] * max_omega``; values outside [-1, 1] are clipped.
    Raises :class:`EnvConfigError` on a wrong shape or NaN/inf.
    """
    a = np.asarray(action, dtype=np.float64)
    if a.shape != (2,):
        raise EnvConfigError(f"action must have shape (2,), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise EnvConfigError(f"action contains NaN or inf: {a.tolist()}")
    a = np.clip(a, -1.0, 1.0)
    return float(a[0] * max_speed), float(a[1] * max_omega)


def normalise_command(
    v: float, omega: float, max_speed: float = MAX_SPEED_MPS, max_omega: float = MAX_OMEGA_RADPS
) -> np.ndarray:
    """Inverse of :func:`scale_action`: ``(v, omega)`` -> (2,) float32 action in [-1, 1]."""
    a = np.array([v / max_speed, omega / max_omega], dtype=np.float64)
    return np.clip(np.nan_to_num(a), -1.0, 1.0).astype(np.float32)


def world_to_robot(points_xy: np.ndarray, pose2d: tuple[float, float, float]) -> np.ndarray:
    """World xy (N,2) [m] -> robot frame (N,2) float64 for a robot at ``(x, y, yaw)``."""
    x, y, yaw = pose2d
    c, s = math.cos(yaw), math.sin(yaw)
    d = np.asarray(points_xy, dtype=np.float64).reshape(-1, 2) - (x, y)
    return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], axis=1)


def path_ahead(
    path_xy: np.ndarray,
    path_s: np.ndarray,
    p: float,
    pose2d: tuple[float, float, float],
    n_points: int,
    spacing_m: float,
) -> np.ndarray:
    """Teach path ahead of the robot in the robot frame.

    Args:
        path_xy: (N,2) teach path, world frame [m].
        path_s: (N,) its arc length [m], increasing.
        p: the robot's arc length on the path [m].
        pose2d: robot ``(x, y, yaw)``, world frame [m, m, rad].
        n_points: number of samples.
        spacing_m: arc-length step between samples [m].

    Returns:
        (n_points, 2) float32, robot frame [m]: the path at ``s_k = p + k * spacing_m``,
        k = 0..n_points-1, with ``s_k`` clamped to the path's ends (so points past the end
        repeat the last point).
    """
    s = np.clip(p + spacing_m * np.arange(n_points), path_s[0], path_s[-1])
    pts = np.stack([np.interp(s, path_s, path_xy[:, 0]), np.interp(s, path_s, path_xy[:, 1])], 1)
    return world_to_robot(pts, pose2d).astype(np.float32)


def changes_array(
    points_xy: np.ndarray,
    pose2d: tuple[float, float, float],
    n_points: int,
    max_range_m: float,
) -> np.ndarray:
    """Fixed-size array of changed points in the robot frame.

    Args:
        points_xy: (K,2) changed points, world frame [m] (K may be 0).
        pose2d: robot ``(x, y, yaw)``, world frame [m, m, rad].
        n_points: rows of the output.
        max_range_m: points farther than this from the robot are dropped.

    Returns:
        (n_points, 3) float32 rows ``[x, y, valid]``: the nearest points first (a stable sort,
        so deterministic), valid = 1; remaining rows are zeros with valid = 0.
    """
    out = np.zeros((n_points, 3), dtype=np.float32)
    rel = world_to_robot(points_xy, pose2d)
    d = np.hypot(rel[:, 0], rel[:, 1])
    keep = np.isfinite(d) & (d <= max_range_m)
    rel, d = rel[keep], d[keep]
    order = np.argsort(d, kind="stable")[:n_points]
    out[: len(order), :2] = rel[order]
    out[: len(order), 2] = 1.0
    return out


def reward_terms(
    weights: RewardWeights,
    p_prev: float,
    p: float,
    q: float,
    new_collision: bool,
    left_corridor: bool,
    dt: float,
) -> dict[str, float]:
    """The reward terms of one step (see the module docstring); the reward is their sum."""
    return {
        "progress": weights.progress * (p - p_prev),
        "collision": -weights.collision if new_collision else 0.0,
        "lateral": -weights.lateral * max(abs(q) - weights.lateral_dead_band_m, 0.0) * dt,
        "corridor_exit": -weights.corridor_exit if left_corridor else 0.0,
    }


def jitter_changes(scenario: Scenario, rng: np.random.Generator) -> Scenario:
    """A copy of ``scenario`` with each change moved uniformly within its ``jitter_m`` disc.

    A change placed by world ``position`` moves by ``(dx, dy)``; one placed ``along`` the route
    moves by ``(ds, dq)`` in route coordinates (the same disc, locally). A pedestrian's
    waypoints are relative to its start, so its whole walk moves with it. Two uniforms are
    drawn per change, jitter or not, so the stream does not depend on which changes jitter.
    Positions stay inside the world extent.
    """
    hx, hy = scenario.world.extent_m[0] / 2, scenario.world.extent_m[1] / 2
    out: list[ChangeConfig] = []
    for c in scenario.changes:
        u = rng.random(2)
        r, th = c.jitter_m * math.sqrt(float(u[0])), 2.0 * math.pi * float(u[1])
        dx, dy = r * math.cos(th), r * math.sin(th)
        if c.position is not None:
            x = min(max(c.position[0] + dx, -hx), hx)
            y = min(max(c.position[1] + dy, -hy), hy)
            out.append(c.model_copy(update={"position": (x, y)}))
        else:
            assert c.along is not None
            out.append(c.model_copy(update={"along": (max(c.along[0] + dx, 0.0), c.along[1] + dy)}))
    return scenario.model_copy(update={"changes": out})


def resolve_scenario(scenario: str | Path | Scenario | None) -> Scenario:
    """A :class:`Scenario` from a model, a TOML path, a scenario name, or None (the default)."""
    if isinstance(scenario, Scenario):
        return scenario
    from sim import scenarios as scenarios_index

    if scenario is None:
        scenario = scenarios_index.DEFAULT_SCENARIO
    if not isinstance(scenario, (str, Path)):
        raise EnvConfigError(
            f"scenario must be a Scenario, a path or a name, got {type(scenario).__name__}"
        )
    return load_scenario(scenarios_index.find_scenario(scenario))


# --------------------------------------------------------------------------- the environment
class RepeatEnv(gym.Env):
    """One repeat of a teach-and-repeat scenario as a gymnasium environment.

    Args:
        scenario: a :class:`Scenario`, a TOML path, a scenario name, or None for the runner's
            default scenario. It fixes the LiDAR image shape of the observation space.
        max_episode_steps: truncate after this many steps (None: only the scenario's repeat
            timeout; ``gymnasium.make`` adds its own TimeLimit from the registration).
        render_mode: None or ``"rgb_array"`` (a top-down picture, ``render_size`` pixels square).
        path_points: rows of ``path_ahead``; path_spacing_m: their arc-length spacing [m].
        change_points: rows of ``changes``.
        reward_weights: :class:`RewardWeights` or a dict of its fields.
        cache_dir: teach cache directory (None: the runner's default).
        render_size: side of the rendered image [px].
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        scenario: str | Path | Scenario | None = None,
        *,
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
        path_points: int = 20,
        path_spacing_m: float = 0.5,
        change_points: int = 64,
        reward_weights: RewardWeights | dict[str, float] | None = None,
        cache_dir: str | Path | None = None,
        render_size: int = 512,
    ) -> None:
        super().__init__()
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise EnvConfigError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, "
                f"got {render_mode!r}"
            )
        for name, val in (
            ("path_points", path_points),
            ("change_points", change_points),
            ("render_size", render_size),
        ):
            if not isinstance(val, int) or isinstance(val, bool) or val < 1:
                raise EnvConfigError(f"{name} must be an int >= 1, got {val!r}")
        if max_episode_steps is not None and (
            not isinstance(max_episode_steps, int) or max_episode_steps < 1
        ):
            raise EnvConfigError(
                f"max_episode_steps must be None or an int >= 1, got {max_episode_steps!r}"
            )
        if not (
            isinstance(path_spacing_m, (int, float))
            and math.isfinite(path_spacing_m)
            and path_spacing_m > 0
        ):
            raise EnvConfigError(
                f"path_spacing_m must be a finite number > 0, got {path_spacing_m!r}"
            )
        if reward_weights is None:
            reward_weights = RewardWeights()
        elif isinstance(reward_weights, dict):
            known = {f.name for f in fields(RewardWeights)}
            unknown = set(reward_weights) - known
            if unknown:
                raise EnvConfigError(
                    f"unknown reward weight(s) {sorted(unknown)}; known: {sorted(known)}"
                )
            reward_weights = RewardWeights(**reward_weights)
        elif not isinstance(reward_weights, RewardWeights):
            raise EnvConfigError(
                "reward_weights must be RewardWeights, a dict or None, "
                f"got {type(reward_weights).__name__}"
            )
        self.scenario: Scenario = resolve_scenario(scenario)
        self.render_mode = render_mode
        self.max_episode_steps = max_episode_steps
        self.path_points, self.path_spacing_m = path_points, float(path_spacing_m)
        self.change_points, self.render_size = change_points, render_size
        self.reward_weights: RewardWeights = reward_weights
        self.cache_dir = cache_dir
        self.dt = 1.0 / self.scenario.lidar.rate_hz
        self._teach: dict[str, Any] = {}  # teach_hash -> TeachRecord, loaded once per env
        self._session: Any = None
        self._reset_scan: Any = None  # scan taken at rest for the reset observation
        self._trail: list[tuple[float, float]] = []  # true xy per step, for render()
        self._renderer: tuple[Any, Any] | None = None  # (session it was built for, renderer)
        self._episode_scenario: Scenario | None = None
        self._last_info: Any = None
        self._changes_xy = np.zeros((0, 2))
        self._p_prev = 0.0
        self._steps = 0
        self._done = True
        self.observation_space = self._make_observation_space(self.scenario)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

    # ----------------------------------------------------------------- spaces
    def _make_observation_space(self, sc: Scenario) -> spaces.Dict:
        # Only the LiDAR shapes the space, so reset(options={"scenario": ...}) may switch to any
        # scenario with the same LiDAR; p, q and the path have fixed generous bounds.
        lid = sc.lidar
        reach = _LATERAL_LIMIT_M
        state_hi = np.array([_ARC_LENGTH_LIMIT_M, reach, math.pi, _STATE_SPEED_LIMIT], np.float32)
        state_lo = np.array([0.0, -reach, -math.pi, -_STATE_SPEED_LIMIT], np.float32)
        change_lo = np.tile(
            np.array([-lid.max_range_m, -lid.max_range_m, 0.0], np.float32), (self.change_points, 1)
        )
        change_hi = np.tile(
            np.array([lid.max_range_m, lid.max_range_m, 1.0], np.float32), (self.change_points, 1)
        )
        img = (lid.beams, lid.columns)
        return spaces.Dict(
            {
                "state": spaces.Box(state_lo, state_hi, dtype=np.float32),
                "path_ahead": spaces.Box(-reach, reach, (self.path_points, 2), np.float32),
                "lidar_range": spaces.Box(0.0, lid.max_range_m, img, np.float32),
                "lidar_intensity": spaces.Box(0.0, lid.intensity_max, img, np.float32),
                "changes": spaces.Box(change_lo, change_hi, dtype=np.float32),
            }
        )

    # ----------------------------------------------------------------- gym API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Start a repeat. ``options={"scenario": name | path | Scenario}`` switches scenario.

        The scenario's changes are moved within their ``jitter_m`` with ``self.np_random``, and
        the runner is seeded from it, so ``reset(seed=s)`` is reproducible. The new scenario stays
        for later resets. One whose LiDAR (beams, columns, max range, intensity range) differs
        from the constructor's would not fit the observation space: :class:`EnvConfigError`.
        """
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"scenario"}
        if unknown:
            raise EnvConfigError(f"unknown reset option(s) {sorted(unknown)}; known: ['scenario']")
        if "scenario" in options:
            sc = resolve_scenario(options["scenario"])
            if self._make_observation_space(sc) != self.observation_space:
                raise EnvConfigError(
                    f"scenario {sc.name!r} does not fit this env's observation space "
                    "(its LiDAR beams, columns, max range or intensity range differ): "
                    "make a new env for it"
                )
            self.scenario = sc
        episode_sc = jitter_changes(self.scenario, self.np_random)
        session_seed = int(self.np_random.integers(0, 2**31 - 1))
        self._session = self._new_session(episode_sc, session_seed)
        self._episode_scenario = episode_sc
        info = self._session.reset()
        self._reset_scan = _scan_at_rest(self._session)
        self._last_info = info
        self._trail = [info.pose2d[:2]]
        self._changes_xy = np.zeros((0, 2))
        self._update_changes(info)
        self._p_prev = float(info.p)
        self._steps = 0
        self._done = False
        return self._observation(info), self._info(info, None)

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """Advance one LiDAR period with ``action`` held; see the module docstring."""
        if self._session is None or self._done:
            raise gym.error.ResetNeeded("call reset() before step() (the episode has ended)")
        v, omega = scale_action(action, self.max_speed, self.max_omega)
        info = self._session.step((v, omega))
        self._last_info = info
        self._trail.append(info.pose2d[:2])
        self._steps += 1
        self._update_changes(info)
        end = info.end_reason
        terms = reward_terms(
            self.reward_weights,
            self._p_prev,
            float(info.p),
            float(info.q),
            bool(info.collision),
            end == "left_corridor",
            self.dt,
        )
        self._p_prev = float(info.p)
        terminated = end in TERMINAL_REASONS
        truncated = not terminated and (
            end is not None
            or (self.max_episode_steps is not None and self._steps >= self.max_episode_steps)
        )
        self._done = terminated or truncated
        reward = float(sum(terms.values()))
        return self._observation(info), reward, terminated, truncated, self._info(info, terms)

    def render(self) -> np.ndarray | None:
        """``rgb_array``: (render_size, render_size, 3) uint8 top-down view; None otherwise."""
        if self.render_mode is None:
            return None
        if self._session is None:
            raise gym.error.ResetNeeded("call reset() before render()")
        from sim.viz.topdown import draw_session, renderer_for_session

        if self._renderer is None or self._renderer[0] is not self._session:
            self._renderer = (self._session, renderer_for_session(self._session, self.render_size))
        return draw_session(
            self._renderer[1],
            self._session,
            self._last_info,
            self._changes_xy,
            np.asarray(self._trail, dtype=np.float64).reshape(-1, 2),
        )

    def close(self) -> None:
        """Release the simulator (safe to call twice)."""
        self._session = None
        self._renderer = None
        self._done = True

    # ----------------------------------------------------------------- internals
    @property
    def session(self) -> Any:
        """The running :class:`sim.loop.session.RepeatSession` (None before the first reset)."""
        return self._session

    @property
    def episode_scenario(self) -> Scenario | None:
        """The scenario of the current episode, changes as placed by the last reset."""
        return self._episode_scenario

    @property
    def max_speed(self) -> float:
        """Action scale of ``v`` [m/s]: the scenario's ``planner.max_speed_mps``."""
        return float(self.scenario.planner.max_speed_mps)

    @property
    def max_omega(self) -> float:
        """Action scale of ``omega`` [rad/s]: the scenario's ``planner.max_omega_radps``."""
        return float(self.scenario.planner.max_omega_radps)

    @property
    def last_step_info(self) -> Any:
        """The runner's :class:`sim.loop.session.StepInfo` of the last reset/step (None before)."""
        return self._last_info

    def _new_session(self, sc: Scenario, seed: int) -> Any:
        from sim.loop.session import RepeatSession

        key = sc.teach_hash()
        session = RepeatSession(sc, teach=self._teach.get(key), seed=seed, cache_dir=self.cache_dir)
        if key not in self._teach and getattr(session, "teach", None) is not None:
            self._teach[key] = session.teach
        return session

    def _update_changes(self, info: Any) -> None:
        pts = getattr(info, "changed_points_xy", None)
        if pts is not None and self._perception_ran(info):
            self._changes_xy = np.asarray(pts, dtype=np.float64).reshape(-1, 2)

    @staticmethod
    def _perception_ran(info: Any) -> bool:
        return bool(getattr(info, "perception_ran", True))

    def _observation(self, info: Any) -> dict[str, np.ndarray]:
        sc = self.scenario
        est = tuple(float(v) for v in info.estimated_pose2d)
        truth = tuple(float(v) for v in info.pose2d)
        length = float(self.observation_space["state"].high[0])
        reach = float(self.observation_space["state"].high[1])
        state = np.array(
            [
                np.clip(info.p, 0.0, length),
                np.clip(info.q, -reach, reach),
                float(info.heading_error),  # wrapped to [-pi, pi) by the session
                np.clip(info.speed, -_STATE_SPEED_LIMIT, _STATE_SPEED_LIMIT),
            ],
            dtype=np.float32,
        )
        frame = self._session.frame
        ahead = np.clip(
            path_ahead(
                frame.points, frame.s, float(info.p), truth, self.path_points, self.path_spacing_m
            ),
            -reach,
            reach,
        )
        scan = self._session.last_scan
        if scan is None:  # just reset: the runner has not scanned yet
            scan = self._reset_scan
        img = (sc.lidar.beams, sc.lidar.columns)
        if scan is None:
            rng_img = np.zeros(img, np.float32)
            int_img = np.zeros(img, np.float32)
        else:
            rng_img = np.clip(np.asarray(scan.range_image(), np.float32), 0.0, sc.lidar.max_range_m)
            int_img = np.clip(
                np.asarray(scan.intensity_image(), np.float32), 0.0, sc.lidar.intensity_max
            )
        changes = changes_array(self._changes_xy, est, self.change_points, sc.lidar.max_range_m)
        return {
            "state": state,
            "path_ahead": ahead,
            "lidar_range": rng_img.copy() if scan is not None else rng_img,
            "lidar_intensity": int_img.copy() if scan is not None else int_img,
            "changes": changes,
        }

    def _info(self, info: Any, terms: dict[str, float] | None) -> dict[str, Any]:
        # Only simulated quantities: wall-clock timings would break step determinism.
        if terms is None:
            terms = {"progress": 0.0, "collision": 0.0, "lateral": 0.0, "corridor_exit": 0.0}
        return {
            "reward_terms": dict(terms),
            "collisions": int(info.collisions),
            "changes_passed": int(info.changes_passed),
            "perception": self._perception_so_far(),
            "end_reason": info.end_reason,
            "sim_time": float(info.time),
            "p": float(info.p),
            "q": float(info.q),
            "plan_status": str(info.plan_status) if info.plan_status is not None else None,
            "scenario": self.scenario.name,
        }

    def _perception_so_far(self) -> dict[str, float | None]:
        """Pooled point-wise figures so far; None while undefined (no points yet)."""
        perc = self._session.metrics(complete=False).get("perception", {})
        out: dict[str, float | None] = {"frames": float(perc.get("frames", 0) or 0)}
        for k in ("iou", "precision", "recall"):
            v = perc.get(k)
            out[k] = float(v) if v is not None and math.isfinite(float(v)) else None
        return out


def _scan_at_rest(session: Any) -> Any:
    """A scan from the vehicle's start pose for the reset observation.

    The LiDAR's noise generator is restored afterwards, so the episode that follows draws the
    same noise as ``run_episode`` with the same seed would.
    """
    lidar = session.lidar
    state = lidar.rng.bit_generator.state
    try:
        return lidar.scan_now(session.time)
    finally:
        lidar.rng.bit_generator.state = state


__all__ = [
    "MAX_OMEGA_RADPS",
    "MAX_SPEED_MPS",
    "EnvConfigError",
    "RepeatEnv",
    "RewardWeights",
    "changes_array",
    "jitter_changes",
    "normalise_command",
    "path_ahead",
    "resolve_scenario",
    "reward_terms",
    "scale_action",
    "world_to_robot",
]
