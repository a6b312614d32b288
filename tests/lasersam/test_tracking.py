from __future__ import annotations

import numpy as np
import pytest

from lasersam.tracking import Tracker, TrackerConfig, cluster_points, instances_from_points


def blob(cx: float, cy: float, half: float = 0.2, step: float = 0.05) -> np.ndarray:
    """Points filling a square of side ``2 half`` centred on (cx, cy) [m]."""
    g = np.arange(-half, half + 1e-9, step)
    xs, ys = np.meshgrid(cx + g, cy + g)
    return np.stack([xs.ravel(), ys.ravel()], axis=1)


def test_clusters_are_8_connected_cells() -> None:
    # cells (0,0), (0,0), (1,0) and (2,1) (diagonal): one cluster; (20,20) and (-12,-12) alone
    pts = np.array([[0.0, 0.0], [0.1, 0.1], [0.3, 0.0], [0.55, 0.3], [5.0, 5.0], [-3.0, -3.0]])
    got = sorted(sorted(c.tolist()) for c in cluster_points(pts, 0.25))
    assert got == [[0, 1, 2, 3], [4], [5]]
    assert cluster_points(np.zeros((0, 2)), 0.25) == []
    # instances: >= min_points, <= max_extent_m across
    inst = instances_from_points(np.vstack([blob(0, 0), pts[4:5], blob(9, 9, half=2.0, step=0.2)]))
    assert len(inst) == 1 and np.allclose(inst[0].mean(axis=0), 0.0)


def test_kalman_prediction_hand_computed() -> None:
    # born at x = 0 (P: pos 0.1^2, vel 1.5^2); 1 s later seen at x = 1. Predict: Q (accel var 4,
    # dt 1) = [[1, 2], [2, 4]]; P' = F P F^T + Q = [[3.26, 4.25], [4.25, 6.25]]; gain = P'[:, 0]
    # / (3.26 + 0.01): position 3.26 / 3.27, velocity 4.25 / 3.27
    tr = Tracker(TrackerConfig(gate_m=2.0))
    tr.update([blob(0.0, 0.0)], 0.0)
    (k,) = tr.update([blob(1.0, 0.0)], 1.0)
    np.testing.assert_allclose(k.centroid, [3.26 / 3.27, 0.0], atol=1e-9)
    np.testing.assert_allclose(k.velocity, [4.25 / 3.27, 0.0], atol=1e-9)
    np.testing.assert_allclose(k.predict(2.0), [(3.26 + 4.25) / 3.27, 0.0], atol=1e-9)
    assert (k.id, k.hits, k.misses, k.confirmed, k.age) == (1, 2, 0, True, 1.0)


def test_association_is_the_best_assignment_not_greedy() -> None:
    # static tracks A at x = 0 and B at x = 1; instances at 0.55 and 1.5. Greedy (nearest pair
    # first) gives B the 0.55 (0.45 m) and leaves 1.5 to no one (1.5 m from A, gate 1 m); the
    # assignment pairs A-0.55 (0.55) and B-1.5 (0.5)
    tr = Tracker()
    for t in (0.0, 0.5):
        tr.update([blob(0.0, 0.0), blob(1.0, 0.0)], t)
    a, b = tr.tracks
    tr.update([blob(1.5, 0.0), blob(0.55, 0.0)], 1.0)
    assert [k.id for k in tr.tracks] == [a.id, b.id]
    assert np.allclose(a.last_xy, [0.55, 0.0]) and np.allclose(b.last_xy, [1.5, 0.0])


def test_ttl_keeps_a_confirmed_track_and_drops_a_tentative_one() -> None:
    tr = Tracker(TrackerConfig(ttl_s=1.0))
    tr.update([blob(0.0, 0.0)], 0.0)
    tr.update([blob(0.0, 0.0)], 0.5)  # confirmed (2 hits)
    tr.update([blob(5.0, 5.0)], 0.6)  # a tentative one elsewhere
    assert [k.confirmed for k in tr.tracks] == [True, False]
    tr.update([], 1.0)  # the tentative one missed: spurious; the confirmed one is kept
    assert len(tr.tracks) == 1 and tr.dropped_spurious == 1 and tr.tracks[0].misses == 2
    tr.update([], 1.5)  # 1.0 s after its last hit: still kept
    assert len(tr.tracks) == 1
    tr.update([], 1.6)  # 1.1 s: dropped
    assert tr.tracks == [] and tr.dropped_spurious == 1


def test_a_track_whose_size_keeps_jumping_is_dropped_as_spurious() -> None:
    # extent 0.57 m <-> 2.83 m (ratio 5 > 3): three jumps in a row drop it
    tr = Tracker(TrackerConfig(max_inconsistent=3))
    sizes = [0.2, 1.0, 0.2, 1.0]
    for i, half in enumerate(sizes):
        tr.update([blob(0.0, 0.0, half=half, step=0.1)], i * 0.3)
    assert tr.tracks == [] and tr.dropped_spurious == 1
    # a steady one stays
    tr2 = Tracker()
    for i in range(4):
        tr2.update([blob(0.0, 0.0)], i * 0.3)
    assert len(tr2.tracks) == 1 and tr2.tracks[0].inconsistent == 0


def test_a_walker_who_stops_has_moved_and_keeps_its_heading() -> None:
    tr = Tracker()
    t = 0.0
    for i in range(7):  # 1 m/s along +y for 2 s, at 3 Hz
        t = i / 3
        tr.update([blob(0.0, t)], t)
    (k,) = tr.tracks
    assert k.moved and np.allclose(k.heading, [0.0, 1.0], atol=0.05)
    for i in range(1, 13):  # stands for 4 s
        tr.update([blob(0.0, 2.0)], 2.0 + i / 3)
    assert k.moved and k.speed < 0.3 and np.allclose(k.heading, [0.0, 1.0], atol=0.2)
    # an object growing into view drifts less than its own size: not moved
    tr2 = Tracker()
    for i in range(6):
        tr2.update([np.vstack([blob(0.2 * j, 0.0) for j in range(i + 1)])], i / 3)
    assert not tr2.tracks[0].moved


def test_bad_input() -> None:
    tr = Tracker()
    tr.update([], 1.0)
    with pytest.raises(ValueError, match="backwards"):
        tr.update([], 0.5)
    with pytest.raises(ValueError, match="gate_m"):
        TrackerConfig(gate_m=0.0)


def test_a_track_that_moved_lives_longer_unseen() -> None:
    tr = Tracker(TrackerConfig(ttl_s=1.0, moved_ttl_s=5.0))
    for i in range(7):  # walks 2 m at 1 m/s: moved
        tr.update([blob(0.0, i / 3)], i / 3)
    assert tr.tracks[0].moved
    tr.update([], 2.0 + 4.9)  # 4.9 s after its last hit at 2 s: kept
    assert len(tr.tracks) == 1
    tr.update([], 2.0 + 5.1)
    assert tr.tracks == []


def cones(ys: list[float]) -> list[np.ndarray]:
    """Cones (0.3 m squares) at x = 0 and each y [m]."""
    return [blob(0.0, y, half=0.15) for y in ys]


def test_a_merged_mask_does_not_move_a_cone_along_its_row() -> None:
    # cones 1.1 m apart in a row along y. At t = 1 the first two come as one instance (a mask
    # merged over both: centroid y = 0.55, extent 1.52 m against 0.42 m: a jump, ratio 3.6 > 3);
    # the filter ignores the jump, so the cone's track stays at y = 0, still, and rides nowhere
    tr = Tracker()
    row = [0.0, 1.1, 2.2]
    for i in range(3):
        tr.update(cones(row), i / 3)
    first = tr.tracks[0]
    tr.update([np.vstack(cones(row[:2])), *cones(row[2:])], 1.0)
    assert tr.assignment[first.id] == 0 and first.inconsistent == 1
    for i in range(4, 10):
        tr.update(cones(row), i / 3)
    assert np.allclose(first.centroid, [0.0, 0.0], atol=0.02) and first.speed < 0.05
    assert not any(k.moved for k in tr.tracks) and len(tr.tracks) == 3


def test_moved_needs_the_first_place_vacated() -> None:
    # a track taken 1.1 m along to the next cone while the first cone still stands where its
    # track began: away 1.1 m >= moved_m and >= its extent, fast, but its first place is held
    # (a point of the frame within radius 0.21 + 0.25 m of it): not moved, in any number of hits
    cfg = TrackerConfig(gate_m=1.5)
    tr = Tracker(cfg)
    tr.update(cones([0.0]), 0.0)
    k = tr.tracks[0]
    tr.update(cones([0.55]), 1 / 3)  # half-way (a merge seen as one object)
    speeds = []
    for i, y in enumerate((1.1, 1.65, 2.2)):
        tr.update([blob(0.0, y, half=0.15), blob(0.0, 0.0, half=0.15)], (i + 2) / 3)
        assert tr.assignment[k.id] == 0 and not k.moved and k.away_hits == 0
        speeds.append(k.speed)
    assert min(speeds) >= cfg.min_speed_mps
    # the same walk with the first place empty: moved after moved_hits = 2 hits away
    tr2 = Tracker(cfg)
    for i, y in enumerate((0.0, 0.55, 1.1, 1.65)):
        tr2.update(cones([y]), i / 3)
        assert tr2.tracks[0].moved == (i == 3)
