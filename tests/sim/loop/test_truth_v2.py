"""The observer's view of scenario v2: removed map points, drivable changes, pedestrian triggers."""

from __future__ import annotations

import numpy as np
import pytest
from scenario_factories import tiny_scenario_dict

from lasersam.metrics import Corridor
from lasersam.types import T_cam_vehicle
from planner.curvilinear import CurvilinearFrame
from sim.config import parse_scenario
from sim.loop.metrics import EpisodeMetrics
from sim.loop.truth import TruthObserver
from sim.teach.record import TeachRecord
from sim.world.build import build_world


def _observer(d: dict, teach: TeachRecord | None = None) -> TruthObserver:
    sc = parse_scenario(d)
    world = build_world(sc, "repeat")
    xy = world.route.xy
    return TruthObserver(sc, world, CurvilinearFrame(xy), Corridor(xy, 2.5, 15.0), 0, teach=teach)


def _removal_dict() -> dict:
    d = tiny_scenario_dict()
    d["world"]["objects"] = [{"id": "gone", "type": "barrel", "along": [3.0, 3.0]},
                             {"type": "box", "along": [1.0, -3.0]}]
    d["removals"] = [{"id": "gone"}]
    return d


def test_removed_map_mask_marks_the_removed_objects_points() -> None:
    probe = build_world(parse_scenario(_removal_dict()), "repeat")
    gone = next(i.id for i in probe.info.instances if i.removed)
    kept = next(i.id for i in probe.info.instances if i.cls == "box")
    pts = np.array([[5.0, 0.0, 0.0], [6.0, 0.0, 0.0], [7.0, 0.0, 0.0]])
    teach = TeachRecord.from_parts(np.eye(4)[None], np.eye(4), [(pts, np.ones(3))],
                                   np.zeros((1, 2)), np.zeros((2, 2)),
                                   {"submap_neighbours": 0, "submap_voxel_m": 0.05},
                                   [np.array([0, gone, kept])])
    obs = _observer(_removal_dict(), teach)
    xyz, _ = teach.submap(0)
    mask = obs.removed_map_mask(0)
    assert mask.shape == (3,) and mask.dtype == bool
    assert mask.tolist() == (np.abs(xyz[:, 0] - 6.0) < 1e-6).tolist()  # only the barrel's point
    # the removed barrel is no change to avoid
    assert gone not in obs.change_ids


def test_map_in_view_uses_the_virtual_camera() -> None:
    obs = _observer(tiny_scenario_dict())
    T_cam_map = T_cam_vehicle()  # map frame = vehicle frame at the camera's origin
    pts = np.array([[5.0, 0.0, 0.0],    # straight ahead: centre of the image
                    [-5.0, 0.0, 0.0],   # behind
                    [5.0, 6.0, 0.0],    # 50 deg left: outside the 90 deg field of view
                    [5.0, 0.0, 3.0]])   # 31 deg up: outside +-22.5 deg
    assert obs.map_in_view(pts, T_cam_map).tolist() == [True, False, False, False]


def test_removed_scores_appear_only_when_recorded() -> None:
    m = EpisodeMetrics("s", 0, [], np.zeros(0))
    assert "removed" not in m.result(complete=True, end_reason="goal", wall_time_s=1.0)[
        "perception"]
    m.record_removed(np.array([True, True, False, False]), np.array([True, False, True, False]),
                     np.array([True, True, True, False]))
    got = m.result(complete=True, end_reason="goal", wall_time_s=1.0)["perception"]["removed"]
    assert (got["tp"], got["fp"], got["fn"]) == (1, 1, 1)
    assert got["iou"] == pytest.approx(1 / 3) and got["precision"] == pytest.approx(0.5)


def test_drivable_change_is_no_change_and_no_collision(monkeypatch) -> None:
    d = tiny_scenario_dict()
    d["changes"] = [{"type": "box", "along": [4.0, 0.3], "size_m": [0.3, 0.3, 0.15]},
                    {"type": "cone", "along": [5.0, 0.3]}]
    world = build_world(parse_scenario(d), "repeat")
    low, cone = (i for i in world.info.instances if i.changed)
    obs = _observer(d)
    assert obs.change_ids == [cone.id]  # the drivable box is no change to avoid
    labels = world.info.labels.instance
    g_low, g_cone = (int(np.flatnonzero(labels == i.id)[0]) for i in (low, cone))
    monkeypatch.setattr(obs.vehicle, "contact_geoms", lambda: {g_low})
    assert obs.record_contacts() is False and obs.metrics.collisions == 0
    monkeypatch.setattr(obs.vehicle, "contact_geoms", lambda: {g_low, g_cone})
    assert obs.record_contacts() is True and obs.metrics.collisions == 1


def test_sample_fires_a_trigger_once_when_it_holds() -> None:
    d = tiny_scenario_dict()
    d["changes"] = [{"type": "pedestrian", "route_waypoints": [[5.0, -4.0], [5.0, 4.0]],
                     "trigger_distance_m": 7.0, "dwell_s": 1.0},
                    {"type": "pedestrian", "route_waypoints": [[5.0, -4.0], [5.0, 4.0]],
                     "trigger_s_m": 5.5}]
    obs = _observer(d)
    near, far = obs._triggered
    # the robot starts at s = 0: 5 m along and 4 m beside -> 6.4 m from the first start
    obs.sample(0.2)
    assert near.triggered_at == 0.2 and far.waits_for_trigger
    assert near.path.start_time == pytest.approx(1.2)
    obs.sample(0.4)
    assert near.triggered_at == 0.2


def test_score_perception_scores_detection_removed_when_present() -> None:
    from lasersam import Detection, PointCloud
    from sim.robot.perception import ChangeFrame
    from sim.sensors.scan import Scan

    probe = build_world(parse_scenario(_removal_dict()), "repeat")
    gone = next(i.id for i in probe.info.instances if i.removed)
    pts = np.array([[5.0, 0.0, 0.0], [6.0, 0.0, 0.0], [7.0, 0.0, 0.0]])
    teach = TeachRecord.from_parts(np.eye(4)[None], np.eye(4), [(pts, np.ones(3))],
                                   np.zeros((1, 2)), np.zeros((2, 2)),
                                   {"submap_neighbours": 0, "submap_voxel_m": 0.05},
                                   [np.array([gone, gone, 0])])
    obs = _observer(_removal_dict(), teach)
    n = 2
    scan = Scan(xyz=np.zeros((n, 3), np.float32), range=np.ones(n, np.float32),
                intensity=np.ones(n, np.float32), ambient=np.zeros(n, np.float32),
                ring=np.zeros(n, np.int16), column=np.arange(n, dtype=np.int16),
                time=np.zeros(n), instance=np.zeros(n, np.int32), cls=np.zeros(n, np.int16),
                changed=np.zeros(n, bool), stamp=0.0, T_world_sensor_start=np.eye(4),
                T_world_sensor_end=np.eye(4), beams=1, columns=n)
    det = Detection("lasersam", np.zeros(n, bool), np.ones(n, bool))
    xyz, inten = teach.submap(0)
    order = np.argsort(xyz[:, 0])  # the submap's point order is the voxel order
    frame = ChangeFrame(det, np.arange(n), scan.xyz, np.eye(4), T_cam_vehicle(),
                        PointCloud(xyz.astype(np.float64), inten), 0)
    obs.score_perception(frame, scan, np.eye(4))
    assert "removed" not in obs.metrics.result(complete=True, end_reason=None,
                                               wall_time_s=1.0)["perception"]
    removed = np.zeros(3, bool)
    removed[order[[1, 2]]] = True  # the 6 m point (truly removed) and the 7 m one (not)
    det.removed = removed  # type: ignore[attr-defined]
    obs.score_perception(frame, scan, np.eye(4))
    got = obs.metrics.result(complete=True, end_reason=None, wall_time_s=1.0)["perception"]
    assert {k: got["removed"][k] for k in ("tp", "fp", "fn")} == {"tp": 1, "fp": 1, "fn": 1}


def test_collisions_are_classified(monkeypatch) -> None:
    d = tiny_scenario_dict()
    d["world"]["objects"] = [{"type": "box", "along": [2.0, -3.0]}]
    d["changes"] = [{"type": "cone", "along": [4.0, 0.3]},
                    {"type": "cone", "along": [5.0, -0.3]},
                    {"type": "pedestrian", "route_waypoints": [[5.0, -4.0], [5.0, 4.0]]}]
    world = build_world(parse_scenario(d), "repeat")
    labels = world.info.labels.instance
    seen, unseen, ped = (i for i in world.info.instances if i.changed)
    box = next(i for i in world.info.instances if i.cls == "box")
    geom = {i.id: int(np.flatnonzero(labels == i.id)[0]) for i in (seen, unseen, ped, box)}
    obs = _observer(d)
    monkeypatch.setattr(obs.vehicle, "velocity", lambda: np.array([0.0, 0.0, 0.0]))
    # the memory holds the first cone from t = 1 s (a point 0.1 m from its centre), not the
    # second; standing still the stopping time is safety_latency_s (0.15 s)
    obs.observe_obstacles(1.0, np.array([[seen.xy[0] + 0.1, seen.xy[1]], [50.0, 50.0]]))
    for t, g in ((2.0, seen), (2.0, unseen), (2.0, box), (2.0, ped)):
        monkeypatch.setattr(obs.vehicle, "contact_geoms", lambda g=g: {geom[g.id]})
        assert obs.record_contacts(t) is True
        monkeypatch.setattr(obs.vehicle, "contact_geoms", lambda: set())
        obs.record_contacts(t)
    kinds = [(e["instance"], e["kind"], e["held_s"]) for e in obs.metrics.collision_events]
    assert kinds == [(seen.id, "detected_object", pytest.approx(1.0)),
                     (unseen.id, "undetected_object", None),
                     (box.id, "other", None),
                     (ped.id, "pedestrian_into_stopped_robot", None)]
    r = obs.metrics.result(complete=True, end_reason="collision", wall_time_s=1.0)
    assert r["collisions"] == 4
    assert r["collisions_by_kind"] == {"detected_object": 1, "undetected_object": 1,
                                       "pedestrian_into_stopped_robot": 1, "other": 1}
    # held for less than the stopping time at 1.5 m/s (0.15 + 1.5 / 1.0 = 1.65 s): undetected
    obs2 = _observer(d)
    monkeypatch.setattr(obs2.vehicle, "velocity", lambda: np.array([1.5, 0.0, 0.0]))
    obs2.observe_obstacles(1.0, np.array([seen.xy]))
    assert obs2.classify_collision(seen.id, 2.0) == ("undetected_object", pytest.approx(1.0))
    assert obs2.classify_collision(seen.id, 2.7)[0] == "detected_object"
    obs2.observe_obstacles(2.8, np.zeros((0, 2)))  # the memory lost it
    assert obs2.classify_collision(seen.id, 3.0) == ("undetected_object", None)


def test_standstill_counts_creeping_as_standing() -> None:
    from sim.loop.truth import Standstill

    st = Standstill(window_s=10.0, radius_m=0.25)
    for i in range(101):  # 10 s at 10 Hz, creeping 2 cm every second: 0.2 m in all
        t = 0.1 * i
        st.add(t, 0.02 * int(t), 0.0)
        if t < 10.0 - 1e-9:
            assert not st.held(t)  # not 10 s of history yet
    assert st.held(10.0)
    st.add(10.1, 0.35, 0.0)  # 0.35 m from the sample at 0.1 s: moving
    assert not st.held(10.1)
    for i in range(102, 203):  # standing at 0.35 for 10 s more
        st.add(0.1 * i, 0.35, 0.0)
    assert st.held(20.2)
