"""Shared fixtures: a tiny scenario (short route, coarse LiDAR) that builds and drives fast."""

from __future__ import annotations

import pytest
from scenario_factories import tiny_scenario_dict

from sim.config import Scenario, parse_scenario


@pytest.fixture
def tiny_scenario() -> Scenario:
    """The tiny scenario, validated."""
    return parse_scenario(tiny_scenario_dict(), "<tiny>")
