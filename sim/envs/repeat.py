"""Gymnasium environment for repeat runs: ``lasersam/Repeat-v0``.

One episode is one repeat of a scenario (the teach pass is run once and cached); one step is one
LiDAR period (``1 / scenario.lidar.rate_hz`` s, 0.1 s by default) of the closed-loop runner
:class:`sim.loop.session.RepeatSession`, driven by the agent's ``(v, omega)`` instead of the
built-in tracker. Perception and localization run either way, so a policy can use or ignore the
built-in LaserSAM output. The agent's command passes the same safety monitor as the tracker's
(:mod:`planner.safety`, against the obstacle memory): it is slowed or zeroed before contact with
a detected obstacle, and ``info["safety_stops"]`` counts the stops (``[planner]
safety_enabled = false`` hands the agent the wheels unchecked).

The spaces are in :mod:`sim.envs.spaces`, the reward in :mod:`sim.envs.rewards`, what an episode
starts from (scenario, jittered changes) in :mod:`sim.envs.episodes`. ``state`` and
``path_ahead`` come from the true vehicle pose, as the runner reports ``p, q`` (privileged but
exact); ``changes`` are placed with the localization estimate, as the robot would see them.
The action scales are the scenario's commanded limits ``[planner] max_speed_mps`` /
``max_omega_radps``; ``omega`` is the commanded (wheel-level) yaw rate, the one the built-in
tracker sends; the skid-steer realises only a fraction of it (wheel scrub).

A change detector that fails (it raises, breaks the detector contract or overruns
``detector_timeout_s`` on a frame; its factory or ``warm_up`` fails for the teach) raises one
exception type from :meth:`RepeatEnv.reset` or :meth:`RepeatEnv.step`:
:class:`lasersam.detectors.DetectorError`, naming the method (``.method``), the frame
(``.frame``) and what went wrong (``.message``); the episode has ended (reset again).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from lasersam.detectors import DetectorSpecError
from sim.config import Scenario
from sim.envs.episodes import resolve_scenario
from sim.envs.errors import EnvArgumentTypeError, EnvConfigError
from sim.envs.rewards import RewardWeights, reward_terms, zero_terms
from sim.envs.spaces import (
    STATE_SPEED_LIMIT,
    action_space,
    changes_array,
    observation_space,
    path_ahead,
    scale_action,
)
from sim.loop.session import RepeatSession, StepInfo
from sim.robot.detectors import check_methods
from sim.scenarios import jitter_checked
from sim.sensors.lidar import Scan
from sim.teach.record import TeachRecord
from sim.viz.topdown import TopDownRenderer, draw_session, renderer_for_session

# Episode end reasons of the runner that terminate (the MDP really ends there); "timeout" (the
# scenario's own time limit) truncates instead, like max_episode_steps.
TERMINAL_REASONS = frozenset({"goal", "collision", "left_corridor", "non_finite", "blocked",
                              "perception_swamped"})
RENDER_MODES = ("rgb_array",)


def _check_int(name: str, value: object, minimum: int, optional: bool = False) -> None:
    if optional and value is None:
        return
    if not isinstance(value, int) or isinstance(value, bool):
        kind = "None or an int" if optional else "an int"
        raise EnvArgumentTypeError(f"{name} must be {kind}, got {type(value).__name__}")
    if value < minimum:
        raise EnvConfigError(f"{name} must be >= {minimum}, got {value!r}")


def _check_arguments(
    max_episode_steps: object,
    render_mode: object,
    path_points: object,
    path_spacing_m: object,
    change_points: object,
    render_size: object,
    cache_dir: object,
) -> None:
    """Raise TypeError/ValueError (both :class:`EnvConfigError`) naming a bad argument."""
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise EnvConfigError(
            f"render_mode must be None or one of {list(RENDER_MODES)}, got {render_mode!r}"
        )
    for name, val in (("path_points", path_points), ("change_points", change_points),
                      ("render_size", render_size)):
        _check_int(name, val, 1)
    _check_int("max_episode_steps", max_episode_steps, 1, optional=True)
    if isinstance(path_spacing_m, bool) or not isinstance(path_spacing_m, (int, float)):
        raise EnvArgumentTypeError(
            f"path_spacing_m must be a number, got {type(path_spacing_m).__name__}"
        )
    if not (math.isfinite(path_spacing_m) and path_spacing_m > 0):
        raise EnvConfigError(f"path_spacing_m must be a finite number > 0, got {path_spacing_m!r}")
    if cache_dir is not None and not isinstance(cache_dir, (str, Path)):
        raise EnvArgumentTypeError(
            f"cache_dir must be None, a str or a Path, got {type(cache_dir).__name__}"
        )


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
        method: the change detector's method spec (``"dufomap"``, ``"pkg.mod:factory"``; see
            :mod:`lasersam.detectors`) used instead of LaserSAM; None: LaserSAM. Built once
            here (a bad one raises now), then per episode.
        detector_timeout_s: stop waiting for a frame's ``detect`` after this long [s]; None:
            wait. A detector's failure raises :class:`lasersam.detectors.DetectorError`.

    Raises:
        EnvConfigError: a bad value (a ``ValueError``); a wrong type raises
            :class:`~sim.envs.errors.EnvArgumentTypeError` (a ``TypeError`` too). The message
            names the argument.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 10}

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
        method: str | None = None,
        detector_timeout_s: float | None = None,
    ) -> None:
        super().__init__()
        _check_arguments(max_episode_steps, render_mode, path_points, path_spacing_m,
                         change_points, render_size, cache_dir)
        if method is not None and not isinstance(method, str):
            raise EnvArgumentTypeError(f"method must be None or a str, got {type(method).__name__}")
        if detector_timeout_s is not None and (
                isinstance(detector_timeout_s, bool)
                or not isinstance(detector_timeout_s, (int, float))):
            raise EnvArgumentTypeError("detector_timeout_s must be None or a number, got "
                                       f"{type(detector_timeout_s).__name__}")
        if detector_timeout_s is not None and not (math.isfinite(detector_timeout_s)
                                                   and detector_timeout_s > 0):
            raise EnvConfigError(f"detector_timeout_s must be > 0, got {detector_timeout_s!r}")
        self.detector_timeout_s = detector_timeout_s
        self.reward_weights: RewardWeights = RewardWeights.coerce(reward_weights)
        self.scenario: Scenario = resolve_scenario(scenario)
        self.method = method
        if method is not None:
            try:
                check_methods([method], self.scenario.perception, self.scenario.seed)
            except DetectorSpecError as exc:
                raise EnvConfigError(f"method: {exc}") from None
        self.render_mode = render_mode
        self.max_episode_steps = max_episode_steps
        self.path_points, self.path_spacing_m = path_points, float(path_spacing_m)
        self.change_points, self.render_size = change_points, render_size
        self.cache_dir = cache_dir
        self.dt = 1.0 / self.scenario.lidar.rate_hz
        self._teach: dict[str, TeachRecord] = {}  # teach_hash -> record, loaded once per env
        self._session: RepeatSession | None = None
        self._reset_scan: Scan | None = None  # scan taken at rest for the reset observation
        self._trail: list[tuple[float, float]] = []  # true xy per step, for render()
        # (session it was built for, renderer)
        self._renderer: tuple[RepeatSession, TopDownRenderer] | None = None
        self._episode_scenario: Scenario | None = None
        self._last_info: StepInfo | None = None
        self._changes_xy = np.zeros((0, 2))
        self._p_prev = 0.0
        self._steps = 0
        self._done = True
        self.observation_space = self._make_observation_space(self.scenario)
        self.action_space = action_space()

    def _make_observation_space(self, sc: Scenario) -> gym.spaces.Dict:
        return observation_space(sc.lidar, self.path_points, self.change_points)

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
        episode_sc = jitter_checked(self.scenario, self.np_random)
        session_seed = int(self.np_random.integers(0, 2**31 - 1))
        if self._session is not None:
            self._session.close()  # its perception worker
        self._session = self._new_session(episode_sc, session_seed)
        self._episode_scenario = episode_sc
        info = self._session.reset()
        if self._session.detector_error is not None:  # its factory or warm_up failed
            self._done = True
            raise self._session.detector_error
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
        if self._session.detector_error is not None:  # the episode has ended
            self._done = True
            raise self._session.detector_error
        self._last_info = info
        self._trail.append(info.pose2d[:2])
        self._steps += 1
        self._update_changes(info)
        end = info.end_reason
        terms = reward_terms(self.reward_weights, self._p_prev, float(info.p), float(info.q),
                             bool(info.collision), end == "left_corridor", self.dt)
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
        if self._session is not None:
            self._session.close()
        self._session = None
        self._renderer = None
        self._done = True

    # ----------------------------------------------------------------- accessors
    @property
    def session(self) -> RepeatSession | None:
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
    def last_step_info(self) -> StepInfo | None:
        """The runner's :class:`sim.loop.session.StepInfo` of the last reset/step (None before)."""
        return self._last_info

    # ----------------------------------------------------------------- internals
    def _new_session(self, sc: Scenario, seed: int) -> RepeatSession:
        key = sc.teach_hash()
        session = RepeatSession(sc, teach=self._teach.get(key), seed=seed, cache_dir=self.cache_dir,
                                method=self.method, detector_timeout_s=self.detector_timeout_s)
        if key not in self._teach and session.teach is not None:
            self._teach[key] = session.teach
        return session

    def _update_changes(self, info: StepInfo) -> None:
        if info.perception_ran:
            self._changes_xy = np.asarray(info.changed_points_xy, np.float64).reshape(-1, 2)

    def _observation(self, info: StepInfo) -> dict[str, np.ndarray]:
        assert self._session is not None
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
                np.clip(info.speed, -STATE_SPEED_LIMIT, STATE_SPEED_LIMIT),
            ],
            dtype=np.float32,
        )
        frame = self._session.frame
        ahead = np.clip(
            path_ahead(frame.points, frame.s, float(info.p), truth, self.path_points,
                       self.path_spacing_m),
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
        else:  # the clipped returns put into fresh images (empty pixels: 0, inside the clip)
            f32 = np.float32
            rng_img = scan.image_of(np.clip(np.asarray(scan.range, f32), 0.0,
                                            sc.lidar.max_range_m))
            int_img = scan.image_of(np.clip(np.asarray(scan.intensity, f32), 0.0,
                                            sc.lidar.intensity_max))
        changes = changes_array(self._changes_xy, est, self.change_points, sc.lidar.max_range_m)
        return {
            "state": state,
            "path_ahead": ahead,
            "lidar_range": rng_img,
            "lidar_intensity": int_img,
            "changes": changes,
        }

    def _info(self, info: StepInfo, terms: dict[str, float] | None) -> dict[str, Any]:
        # Only simulated quantities: wall-clock timings would break step determinism.
        return {
            "reward_terms": dict(terms) if terms is not None else zero_terms(),
            "collisions": int(info.collisions),
            "safety_stops": int(info.safety_stops),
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
        """Pooled point-wise figures so far; None while undefined (no points yet).

        The ``perception`` figures of :meth:`RepeatSession.metrics`, read from the pooled
        counts alone (the whole metrics dict, with its medians over every step's timings, grew
        with the episode: a per-step cost that grew with its length).
        """
        assert self._session is not None
        m = self._session.truth.metrics
        perc = {"frames": m.perception_frames, **m.counts.summary()}
        out: dict[str, float | None] = {"frames": float(perc.get("frames", 0) or 0)}
        for k in ("iou", "precision", "recall"):
            v = perc.get(k)
            out[k] = float(v) if v is not None and math.isfinite(float(v)) else None
        return out


def _scan_at_rest(session: RepeatSession) -> Scan:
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


__all__ = ["TERMINAL_REASONS", "EnvArgumentTypeError", "EnvConfigError", "RepeatEnv",
           "RewardWeights"]
