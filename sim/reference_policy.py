"""The built-in LaserSAM + planner + tracker stack as a policy for :class:`sim.env.RepeatEnv`.

The env's runner keeps running localization, LaserSAM, the obstacle memory and the corridor
planner whatever the agent does; this policy closes the loop the way the built-in stack does:
it follows the runner's current plan (the teach path when the corridor is free, the avoidance
path or the stop-before-obstacle path otherwise) with the project's path tracker, from the
*estimated* pose, and returns the normalised action for ``env.step``::

    env = gymnasium.make("lasersam/Repeat-v0")
    policy = ReferencePolicy(env)
    obs, info = env.reset(seed=0)
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        if terminated or truncated:
            break

One difference from ``lasersam run``: the env holds each action for a whole LiDAR period
(0.1 s), so the tracker runs at 10 Hz here instead of the runner's tracker rate.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from sim.env import MAX_OMEGA_RADPS, MAX_SPEED_MPS, RepeatEnv, normalise_command


class ReferencePolicy:
    """Callable ``policy(obs=None) -> action`` (2,) float32 in [-1, 1] for ``env.step``.

    Args:
        env: a :class:`RepeatEnv`, or any wrapper around one (``gymnasium.make`` output).
    """

    def __init__(self, env: gym.Env) -> None:
        unwrapped = env.unwrapped
        if not isinstance(unwrapped, RepeatEnv):
            raise TypeError(f"ReferencePolicy needs a RepeatEnv, got {type(unwrapped).__name__}")
        self.env: RepeatEnv = unwrapped
        self._session: Any = None  # the session the tracker was built for
        self._plan: Any = None  # the plan object currently followed
        self._tracker: Any = None

    def __call__(self, obs: Any = None) -> np.ndarray:
        """The action the built-in stack commands now (``obs`` is not needed: it reads the env)."""
        v, omega = self.command()
        return normalise_command(v, omega)

    def command(self) -> tuple[float, float]:
        """``(v [m/s], omega [rad/s])`` from the tracker on the runner's current plan."""
        session, info = self.env.session, self.env._last_info
        if session is None or info is None:
            raise gym.error.ResetNeeded("reset the env before asking the policy for an action")
        if session is not self._session:
            self._session, self._plan, self._tracker = session, None, None
        plan = session.plan
        path = _plan_path(session, plan)
        if self._tracker is None:
            self._tracker = _make_tracker(session, path)
        elif plan is not self._plan:
            self._tracker.set_path(path)
        self._plan = plan
        x, y, yaw = (float(a) for a in info.estimated_pose2d)
        v, omega = self._tracker.command(x, y, yaw, float(info.speed), t=float(info.time))
        return float(np.clip(v, -MAX_SPEED_MPS, MAX_SPEED_MPS)), float(
            np.clip(omega, -MAX_OMEGA_RADPS, MAX_OMEGA_RADPS)
        )


def _plan_path(session: Any, plan: Any) -> np.ndarray:
    """The path to follow: the plan's path, or the teach path before the first plan."""
    if plan is not None and getattr(plan, "path_xy", None) is not None and len(plan.path_xy) >= 2:
        return np.asarray(plan.path_xy, dtype=np.float64)
    return np.asarray(session.frame.points, dtype=np.float64)


def _make_tracker(session: Any, path_xy: np.ndarray) -> Any:
    """The project's tracker with the scenario's settings (same factory as the runner)."""
    from planner import tracker as tracker_mod

    cfg = session.scenario.planner
    make = getattr(tracker_mod, "make_tracker", None)
    if make is not None:
        return make(cfg, path_xy)
    return tracker_mod.PathTracker(
        path_xy,
        target_speed=cfg.target_speed_mps,
        max_speed=MAX_SPEED_MPS,
        max_omega=MAX_OMEGA_RADPS,
    )
