"""What each episode of ``lasersam/Repeat-v0`` starts from: the scenario, its changes jittered."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from sim import scenarios as scenarios_index
from sim.config import ChangeConfig, Scenario, load_scenario
from sim.envs.errors import EnvArgumentTypeError


def resolve_scenario(scenario: str | Path | Scenario | None) -> Scenario:
    """A :class:`Scenario` from a model, a TOML path, a scenario name, or None (the default)."""
    if isinstance(scenario, Scenario):
        return scenario
    if scenario is None:
        scenario = scenarios_index.DEFAULT_SCENARIO
    if not isinstance(scenario, (str, Path)):
        raise EnvArgumentTypeError(
            f"scenario must be a Scenario, a path or a name, got {type(scenario).__name__}"
        )
    return load_scenario(scenarios_index.find_scenario(scenario))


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
