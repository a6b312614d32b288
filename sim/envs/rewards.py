"""Reward terms of ``lasersam/Repeat-v0`` and their weights.

Reward per step (every term in ``info["reward_terms"]``, the reward is their sum):
``progress = w.progress * (p_t - p_{t-1})``; ``collision = -w.collision`` on a new contact;
``lateral = -w.lateral * max(|q| - w.lateral_dead_band_m, 0) * dt``; ``corridor_exit =
-w.corridor_exit`` when the episode ends by leaving the corridor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from sim.envs.errors import EnvArgumentTypeError, EnvConfigError

REWARD_TERMS = ("progress", "collision", "lateral", "corridor_exit")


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
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise EnvArgumentTypeError(
                    f"reward weight {f.name} must be a number, got {type(v).__name__}"
                )
            if not math.isfinite(v) or v < 0:
                raise EnvConfigError(
                    f"reward weight {f.name} must be a finite number >= 0, got {v!r}"
                )

    @classmethod
    def coerce(cls, value: RewardWeights | dict[str, float] | None) -> RewardWeights:
        """``value`` as weights: None gives the defaults, a dict names some of the fields."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, dict):
            known = {f.name for f in fields(cls)}
            unknown = set(value) - known
            if unknown:
                raise EnvConfigError(
                    f"unknown reward weight(s) {sorted(unknown)}; known: {sorted(known)}"
                )
            return cls(**value)
        raise EnvArgumentTypeError(
            f"reward_weights must be RewardWeights, a dict or None, got {type(value).__name__}"
        )


def reward_terms(
    weights: RewardWeights,
    p_prev: float,
    p: float,
    q: float,
    new_collision: bool,
    left_corridor: bool,
    dt: float,
) -> dict[str, float]:
    """The reward terms of one step (see the module docstring); the reward is their sum.

    ``p_prev``, ``p``: arc length on the teach path before and after the step [m]; ``q``:
    lateral offset after it [m]; ``dt``: step length [s].
    """
    return {
        "progress": weights.progress * (p - p_prev),
        "collision": -weights.collision if new_collision else 0.0,
        "lateral": -weights.lateral * max(abs(q) - weights.lateral_dead_band_m, 0.0) * dt,
        "corridor_exit": -weights.corridor_exit if left_corridor else 0.0,
    }


def zero_terms() -> dict[str, float]:
    """Every reward term at 0 (the reset's ``info``)."""
    return dict.fromkeys(REWARD_TERMS, 0.0)
