"""The built-in LaserSAM + planner + tracker stack as a policy for the repeat env.

See :class:`sim.envs.repeat.RepeatEnv`.

The env's runner keeps running localization, LaserSAM, the obstacle memory and the corridor
planner whatever the agent does; this policy closes the loop the way the built-in stack does:
it follows the runner's current plan (the teach path when the corridor is free, the avoidance
path or the stop-before-obstacle path otherwise) with the runner's own path tracker, from the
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

from sim.envs.repeat import RepeatEnv
from sim.envs.spaces import normalise_command


class ReferencePolicy:
    """Callable ``policy(obs=None) -> action`` (2,) float32 in [-1, 1] for ``env.step``.

    It asks the runner's own tracker (``session.tracker``, the one ``lasersam run`` drives
    with; the runner hands it every new plan) for ``(v, omega)`` from the localization estimate,
    the measured speed and the sim time, and normalises it. The tracker is the runner's, so its
    state (progress on the path, yaw-slip estimate) carries over from step to step as in the
    built-in loop; the runner does not call it itself while the env supplies the commands.

    Args:
        env: a :class:`RepeatEnv`, or any wrapper around one (``gymnasium.make`` output).
    """

    def __init__(self, env: gym.Env) -> None:
        unwrapped = env.unwrapped
        if not isinstance(unwrapped, RepeatEnv):
            raise TypeError(f"ReferencePolicy needs a RepeatEnv, got {type(unwrapped).__name__}")
        self.env: RepeatEnv = unwrapped

    def __call__(self, obs: Any = None) -> np.ndarray:
        """The action the built-in stack commands now (``obs`` is not needed: it reads the env)."""
        v, omega = self.command()
        return normalise_command(v, omega, self.env.max_speed, self.env.max_omega)

    def command(self) -> tuple[float, float]:
        """``(v [m/s], omega [rad/s])``: the built-in tracker on the runner's current plan."""
        session, info = self.env.session, self.env.last_step_info
        if session is None or info is None:
            raise gym.error.ResetNeeded("reset the env before asking the policy for an action")
        x, y, yaw = (float(a) for a in info.estimated_pose2d)
        v, omega = session.tracker.command(x, y, yaw, float(info.speed), t=float(info.time))
        vmax, wmax = self.env.max_speed, self.env.max_omega
        return float(np.clip(v, -vmax, vmax)), float(np.clip(omega, -wmax, wmax))
