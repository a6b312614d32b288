"""What each episode of ``lasersam/Repeat-v0`` starts from: the scenario.

Its changes are jittered by :func:`sim.scenarios.jitter_checked` at each reset.
"""

from __future__ import annotations

from pathlib import Path

from sim import scenarios as scenarios_index
from sim.config import Scenario, load_scenario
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
