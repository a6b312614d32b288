import json

import numpy as np
import pytest

from sim.config import CriteriaConfig
from sim.episode_metrics import EpisodeMetrics, check_criteria, footprint_clearance
from sim.results_io import JsonlWriter, read_jsonl, write_json_atomic


# ----------------------------------------------------------------- metrics, hand-computed
def test_footprint_clearance_hand_computed():
    # 2 x 1 m rectangle at the origin facing +x; disc r=0.5 at (3, 0): 3 - 1 - 0.5 = 1.5
    # disc at (0, 2): 2 - 0.5 - 0.5 = 1.0; rotated 90 deg the first becomes 3 - 0.5 - 0.5 = 2
    c = footprint_clearance((0, 0, 0), 2.0, 1.0, np.array([[3, 0], [0, 2]]), np.array([0.5, 0.5]))
    np.testing.assert_allclose(c, [1.5, 1.0])
    c = footprint_clearance((0, 0, np.pi / 2), 2.0, 1.0, np.array([[3, 0]]), np.array([0.5]))
    np.testing.assert_allclose(c, [2.0])
    # corner: disc at (2, 1.5) -> distance to corner (1, 0.5) = sqrt(2)
    c = footprint_clearance((0, 0, 0), 2.0, 1.0, np.array([[2, 1.5]]), np.array([0.0]))
    np.testing.assert_allclose(c, [np.sqrt(2)])
    # inside: negative
    assert footprint_clearance((0, 0, 0), 2.0, 1.0, np.array([[0.0, 0.0]]), np.array([0.1]))[0] < 0


def _drive(m: EpisodeMetrics, qs, contacts=None, speeds=None, change_xy=((10.0, 0.0),)):
    for i, q in enumerate(qs):
        p = float(i)
        m.record_step(float(i) * 0.1, (p, q, 0.0), p, q,
                      1.0 if speeds is None else speeds[i],
                      set() if contacts is None else contacts[i],
                      np.array(change_xy), np.array([c[0] for c in change_xy]))


def test_collisions_count_onsets_and_changes_avoided():
    m = EpisodeMetrics("t", 0, change_ids=[5], change_radii=np.array([0.3]))
    contacts = [set()] * 3 + [{7}] * 4 + [set()] + [{7}] + [set()] * 11
    _drive(m, [0.0] * 20, contacts=contacts)
    r = m.result(complete=True, end_reason="goal", wall_time_s=1.0)
    assert r["collisions"] == 2  # two onsets with instance 7 (a static object)
    assert r["changes"] == {"total": 1, "avoided": 1, "passed": 1}  # change 5 never touched
    m2 = EpisodeMetrics("t", 0, change_ids=[5], change_radii=np.array([0.3]))
    _drive(m2, [0.0] * 20, contacts=[set()] * 10 + [{5}] + [set()] * 9)
    assert m2.result(complete=True, end_reason="goal", wall_time_s=1.0)["changes"]["avoided"] == 0


def test_false_evasion_only_far_from_changes():
    m = EpisodeMetrics("t", 0, change_ids=[5], change_radii=np.array([0.3]))
    qs = [0.0] * 8 + [0.8] * 5 + [0.0] * 15 + [0.7] * 3 + [0.0] * 5
    _drive(m, qs)  # change at p=10: the first deviation (p 8-12) is near it, the second (28-30) not
    r = m.result(complete=True, end_reason="goal", wall_time_s=1.0)
    assert r["evasions"] == 2 and r["false_evasions"] == 1
    assert r["max_lateral_deviation_m"] == pytest.approx(0.8)


def test_stops_counted_once_per_interval():
    m = EpisodeMetrics("t", 0, change_ids=[], change_radii=np.zeros(0))
    speeds = [0.0] * 5 + [1.0] * 5 + [0.0] * 15 + [1.0] * 5 + [0.01] * 5
    _drive(m, [0.0] * len(speeds), speeds=speeds, change_xy=np.zeros((0, 2)))
    # initial standstill does not count, 1.5 s stop counts, final 0.5 s is too short
    assert m.result(complete=True, end_reason="goal", wall_time_s=1.0)["stops"] == 1


def test_perception_pooled_over_frames():
    m = EpisodeMetrics("t", 0, change_ids=[], change_radii=np.zeros(0))
    t = np.array([1, 1, 0, 0], bool)
    m.record_perception(np.array([1, 0, 1, 0], bool), t, np.ones(4, bool), np.ones(4, bool))
    m.record_perception(np.array([1, 1, 0, 0], bool), t, np.ones(4, bool),
                        np.array([1, 0, 0, 0], bool))
    r = m.result(complete=True, end_reason="goal", wall_time_s=1.0)["perception"]
    # pooled: tp 3, fp 1, fn 1 -> IoU 3/5, P 3/4, R 3/4; corridor: tp 2, fp 1, fn 1 (frame 1
    # all 4 points, frame 2 only point 0)
    assert (r["iou"], r["precision"], r["recall"]) == pytest.approx((0.6, 0.75, 0.75))
    assert r["corridor"]["tp"] == 2 and r["corridor"]["fp"] == 1 and r["corridor"]["fn"] == 1


def test_check_criteria_reports_each_failure():
    metrics = {"success": False, "reached_goal": False, "end_reason": "collision",
               "collisions": 1, "changes": {"total": 3, "avoided": 2},
               "perception": {"iou": 0.3, "recall": 0.5, "fp": 10}, "false_evasions": 0,
               "max_lateral_deviation_m": 1.0, "stops": 0}
    fails = check_criteria(metrics, CriteriaConfig(min_perception_iou=0.5))
    assert len(fails) == 5  # success, goal, collisions, avoided, IoU
    ok = dict(metrics, success=True, reached_goal=True, collisions=0, end_reason="goal",
              changes={"total": 3, "avoided": 3})
    assert check_criteria(ok, CriteriaConfig(min_perception_iou=0.3)) == []
    blocked = dict(metrics, collisions=0, end_reason="blocked", stops=1)
    crit = CriteriaConfig(success=False, min_changes_avoided=0, end_reason="blocked", min_stops=1)
    assert check_criteria(blocked, crit) == []


# ----------------------------------------------------------------- result files
def test_jsonl_and_atomic_json(tmp_path):
    with JsonlWriter(tmp_path / "f.jsonl") as w:
        w.write({"a": np.float32(1.5), "b": np.arange(3), "c": float("nan")})
        w.write({"a": 2})
    # a killed writer may leave a truncated last line: it is ignored
    with open(tmp_path / "f.jsonl", "a") as f:
        f.write('{"a": 3, "b"')
    rows = read_jsonl(tmp_path / "f.jsonl")
    assert rows == [{"a": 1.5, "b": [0, 1, 2], "c": None}, {"a": 2}]
    write_json_atomic(tmp_path / "m.json", {"x": np.int64(4), "ok": np.bool_(True)})
    assert json.loads((tmp_path / "m.json").read_text()) == {"x": 4, "ok": True}
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []
