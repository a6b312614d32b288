"""Scenario language v2 defaults and jitter: derived settings, tuned defaults, episode jitter."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import sim.config.checks as checks
from sim.config import Scenario, ScenarioError, load_scenario, parse_scenario
from sim.scenarios import (
    JITTER_STREAM,
    jitter_changes,
    jitter_checked,
    jitter_rng,
    jittered_episode,
    list_scenarios,
)

ROUTE = {"waypoints": [[0.0, 0.0], [20.0, 0.0]]}


def _sc(**sections: object) -> Scenario:
    return parse_scenario({"name": "x", "route": ROUTE, **sections})


# --------------------------------------------------------------------------- derived settings
def test_footprint_follows_the_vehicle_unless_given() -> None:
    sc = _sc(vehicle={"length_m": 2.0, "width_m": 1.6, "track_width_m": 1.2})
    assert (sc.planner.footprint_length_m, sc.planner.footprint_width_m) == (2.0, 1.6)
    given = _sc(vehicle={"length_m": 2.0}, planner={"footprint_length_m": 2.5})
    assert (given.planner.footprint_length_m, given.planner.footprint_width_m) == (2.5, 1.38)
    with pytest.raises(ScenarioError, match="shorter than vehicle.length_m 2 m"):
        _sc(vehicle={"length_m": 2.0}, planner={"footprint_length_m": 1.9})


def test_repeat_speed_defaults_to_the_teach_speed() -> None:
    sc = _sc(teach={"speed_mps": 0.7})
    assert sc.repeat.target_speed_mps == sc.planner.target_speed_mps == 0.7
    sc = _sc(teach={"speed_mps": 0.7}, repeat={"target_speed_mps": 1.2})
    assert sc.planner.target_speed_mps == 1.2  # the tracker reads the planner's
    sc = _sc(planner={"target_speed_mps": 1.3})
    assert sc.repeat.target_speed_mps == 1.3
    assert "target_speed_mps" not in _sc().repeat.model_fields_set  # derived, not given


def test_resolved_dump_reloads_to_the_same_scenario() -> None:
    for path in list_scenarios():
        sc = load_scenario(path)
        assert parse_scenario(sc.model_dump(mode="json")) == sc, path.name


def test_tuned_vehicle_and_tracker_are_the_defaults() -> None:
    sc = _sc()
    assert sc.vehicle.wheel_torque_limit_nm == 250.0
    assert (sc.planner.yaw_rate_ratio, sc.planner.max_omega_radps, sc.planner.adapt_slip) == (
        0.45, 1.9, False)
    for path in list_scenarios():  # no shipped scenario copies them any more
        text = Path(path).read_text()
        assert "yaw_rate_ratio" not in text and "wheel_torque_limit_nm" not in text, path.name


# --------------------------------------------------------------------------- jitter
def _jittery() -> Scenario:
    return _sc(world={"extent_m": [60.0, 40.0]},
               changes=[{"type": "cone", "along": [8.0, 0.5], "jitter_m": 0.4},
                        {"type": "cone", "position": [12.0, 3.0], "jitter_m": 1.0},
                        {"type": "sign", "along": [15.0, -1.0]}])


def test_episode_jitter_is_seeded_within_the_disc_and_final() -> None:
    sc = _jittery()
    a, b = jittered_episode(sc), jittered_episode(sc)
    assert a == b  # one seed, one placement
    c = jittered_episode(sc.model_copy(update={"seed": 1}))
    assert c.changes[1].position != a.changes[1].position
    assert math.dist(a.changes[0].along, (8.0, 0.5)) <= 0.4
    assert math.dist(a.changes[1].position, (12.0, 3.0)) <= 1.0
    assert a.changes[2].along == (15.0, -1.0)  # no jitter_m: never moves
    assert all(ch.jitter_m == 0.0 for ch in a.changes)  # config.json reruns it as written
    assert jittered_episode(a) is a
    # the stream: child JITTER_STREAM of the seed's SeedSequence, as jitter_changes draws it
    child = np.random.SeedSequence(sc.seed).spawn(JITTER_STREAM + 1)[JITTER_STREAM]
    direct = jitter_changes(sc, np.random.default_rng(child))
    assert [ch.along or ch.position for ch in direct.changes] == [
        ch.along or ch.position for ch in a.changes]
    assert jitter_rng(sc.seed).random() == np.random.default_rng(child).random()


def test_a_rejected_draw_is_redrawn_and_endless_rejection_is_an_error(monkeypatch) -> None:
    sc = _jittery()
    calls = []

    def reject_twice(s: Scenario):
        calls.append(s)
        return ("changes[1].position", "rejected") if len(calls) <= 2 else None

    monkeypatch.setattr(checks, "first_problem", reject_twice)
    out = jitter_checked(sc, np.random.default_rng(3))
    rng = np.random.default_rng(3)
    third = [jitter_changes(sc, rng) for _ in range(3)][2]
    assert out == third and len(calls) == 3
    monkeypatch.setattr(checks, "first_problem", lambda s: ("changes[1].position", "bad"))
    with pytest.raises(ScenarioError, match="changes\\[1\\].position: bad in each of 20 jitter"):
        jitter_checked(sc, np.random.default_rng(3))
