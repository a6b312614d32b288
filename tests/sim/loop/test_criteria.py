"""Criteria v2: the metrics they read and check_criteria's verdicts, from hand-computed runs."""

from __future__ import annotations

import numpy as np
import pytest

from sim.config import ChangeCriteria, CriteriaConfig
from sim.loop.criteria import check_criteria
from sim.loop.metrics import EpisodeMetrics, false_evasions_beyond

CHANGE_XY = np.array([[10.0, 0.0]])


def _drive() -> dict:
    """A straight drive along y = 0 past a cone disc (r 0.5 m) at (10, 0), with two evasions.

    Evasion 1 (t 1-2, |q| = 1 at x = 3, 4): nearest change hypot(6, 1) = 6.083 m, a false
    evasion at the 6 m rule. Evasion 2 (t 4, x = 9, q = 1.2): nearest hypot(1, 1.2) = 1.562 m.
    Clearance of the 1.52 x 1.38 footprint at (9, 1.2): local offset (1, -1.2), outside the
    half-size (0.76, 0.69) by (0.24, 0.51), |.| = 0.5637, minus r: 0.0637 m.
    """
    m = EpisodeMetrics("t", 0, change_ids=[7], change_radii=np.array([0.5]))
    for t, (x, y) in enumerate([(0, 0), (3, 1.0), (4, 1.0), (5, 0), (9, 1.2), (12, 0)]):
        m.record_step(float(t), (x, y, 0.0), p=float(x), q=float(y), speed=1.0,
                      contact_instances=set(), change_xy=CHANGE_XY, change_p=np.array([10.0]))
    m.reached_goal = True
    return m.result(complete=True, end_reason="goal", wall_time_s=1.0)


def test_metrics_record_evasion_distances_and_per_change_clearance() -> None:
    r = _drive()
    assert r["evasions"] == 2 and r["false_evasions"] == 1
    assert r["evasion_change_distance_m"] == pytest.approx([6.0828, 1.5620], abs=1e-4)
    assert r["min_clearance_m"] == pytest.approx(0.0637, abs=1e-4)
    (c,) = r["changes"]["per_change"]
    assert c == {"index": 0, "moving": False, "passed": True, "contact": False, "avoided": True,
                 "min_clearance_m": pytest.approx(0.0637, abs=1e-4)}
    # the 6 m rule is the false_evasions count; 7 m: the first had a change within 7 m
    assert false_evasions_beyond(r, 6.0) == r["false_evasions"] == 1
    assert false_evasions_beyond(r, 7.0) == 0
    assert false_evasions_beyond(r, 1.0) == 2


def test_no_change_at_all_makes_every_evasion_count() -> None:
    m = EpisodeMetrics("t", 0, change_ids=[], change_radii=np.zeros(0))
    for t, q in enumerate([0.0, 1.0, 0.0]):
        m.record_step(float(t), (t, q, 0.0), p=float(t), q=q, speed=1.0, contact_instances=set(),
                      change_xy=np.zeros((0, 2)), change_p=np.zeros(0))
    r = m.result(complete=True, end_reason="goal", wall_time_s=1.0)
    assert r["evasion_change_distance_m"] == [None] and r["min_clearance_m"] is None
    assert false_evasions_beyond(r, 1000.0) == 1


def test_each_new_criterion_fails_in_words() -> None:
    r = _drive()
    assert check_criteria(r, CriteriaConfig()) == []
    cases = {
        "1 evasion with no change within 6 m of the robot": CriteriaConfig(no_evasion_beyond_m=6),
        "2 evasions (|q| > 0.5 m) but the scenario expects none":
            CriteriaConfig(must_not_evade=True),
        "evasions 2 > 1": CriteriaConfig(max_evasions=1),
        "min clearance 0.064 m < 0.1 m": CriteriaConfig(min_clearance_m=0.1),
        "episode took 5.0 s > max_time_s 4 s": CriteriaConfig(max_time_s=4.0),
        "change 0: min clearance 0.064 m < 0.2 m":
            CriteriaConfig(changes=[ChangeCriteria(index=0, min_clearance_m=0.2)]),
        "perception precision undefined < 0.5": CriteriaConfig(min_perception_precision=0.5),
        "corridor IoU undefined < 0.5": CriteriaConfig(min_corridor_iou=0.5),
        "corridor precision undefined < 0.5": CriteriaConfig(min_corridor_precision=0.5),
    }
    for line, crit in cases.items():
        assert check_criteria(r, crit) == [line]
    passing = CriteriaConfig(no_evasion_beyond_m=7.0, max_evasions=2, min_clearance_m=0.05,
                             max_time_s=5.0, max_stops=0,
                             changes=[ChangeCriteria(index=0, must_avoid=True,
                                                     min_clearance_m=0.05)])
    assert check_criteria(r, passing) == []


def test_stops_and_per_change_avoidance() -> None:
    r = _drive()
    stopped = dict(r, stops=3)
    assert check_criteria(stopped, CriteriaConfig(max_stops=2)) == ["stops 3 > 2"]
    touched = dict(r, changes={**r["changes"], "per_change": [
        {**r["changes"]["per_change"][0], "contact": True, "avoided": False}]})
    crit = CriteriaConfig(changes=[ChangeCriteria(index=0, must_avoid=True)])
    assert check_criteria(touched, crit) == ["change 0: must be avoided, but was touched"]
    missing = {k: v for k, v in r.items() if k != "evasion_change_distance_m"}
    assert check_criteria(missing, CriteriaConfig(no_evasion_beyond_m=6.0)) == [
        "metric evasion_change_distance_m missing from the results"]


def test_localization_error_and_health_reach_the_metrics_and_criteria() -> None:
    m = EpisodeMetrics("t", 0, change_ids=[], change_radii=np.zeros(0))
    for err in (0.1, 0.4, 0.2):
        m.record_localization(err, fallback=False)
    assert m.record_registration(5.0, 0, False) is False
    assert m.record_registration(0.3, 1, True) is True  # the first blind frame
    assert m.record_registration(0.6, 2, True) is False
    m.reached_goal = True
    r = m.result(complete=True, end_reason="goal", wall_time_s=1.0)
    loc = r["localization"]
    assert loc["max_error_m"] == pytest.approx(0.4)
    assert loc["min_health"] == pytest.approx(0.3)
    assert (loc["degenerate_frames"], loc["remapped_frames"]) == (2, 2)
    assert check_criteria(r, CriteriaConfig(max_localization_error_m=0.5)) == []
    assert check_criteria(r, CriteriaConfig(max_localization_error_m=0.3)) == [
        "localization error 0.400 m > 0.3 m"]


def test_verdict_text_is_lasersam_runs_wording() -> None:
    from sim.loop.criteria import verdict_text

    assert verdict_text([], "lot") == "criteria: held (lot's [criteria])"
    assert verdict_text(["collisions 2 > 0", "stops 0 < 1"], "lot") == (
        "criteria: FAILED (2 of lot's [criteria])\n  - collisions 2 > 0\n  - stops 0 < 1")
