"""Detour commitment: hand-built obstacle layouts on a straight 40 m teach path (q = y)."""

from __future__ import annotations

import numpy as np
import pytest

from planner.collision import ClearanceGrid, Footprint, lateral_cost
from planner.corridor_planner import CorridorPlanner
from planner.curvilinear import CurvilinearFrame
from planner.homotopy import DetourCommitment, constrain, obstacle_clusters, path_sides
from tests.planner.conftest import disc

START = (2.0, 0.0, 0.0)
INFLATION = Footprint().inflation_m  # 1.227 m


def grid_for(frame: CurvilinearFrame, obstacles: np.ndarray) -> ClearanceGrid:
    return ClearanceGrid(frame, 2.0, 16.0, 2.5, obstacles, INFLATION, 0.1)


def class_cost(frame: CurvilinearFrame, obstacles: np.ndarray, side: int) -> float:
    """Grid Dijkstra cost of the cheapest path passing the (single) cluster on ``side``."""
    grid = grid_for(frame, obstacles)
    clusters, _ = obstacle_clusters(grid)
    cgrid = constrain(grid, clusters, {c.label: side for c in clusters})
    path = cgrid.shortest_path(cgrid.node(2.0, 0.0), cgrid.node(16.0, 0.0), 0.3)
    assert path is not None
    return lateral_cost(path, 0.3)


def test_clusters_and_sides_hand_computed(straight_frame: CurvilinearFrame) -> None:
    # two cones 1.5 m apart across the path merge (their inflated discs overlap): one cluster;
    # a third one 5 m further on is another
    obs = np.vstack([disc((8.0, -0.5)), disc((8.0, 1.0)), disc((13.0, 0.0))])
    clusters, labels = obstacle_clusters(grid_for(straight_frame, obs))
    assert len(clusters) == 2
    a, b = sorted(clusters, key=lambda c: c.p)
    assert a.p == pytest.approx(8.0, abs=0.05) and a.q_mid == pytest.approx(0.25, abs=0.05)
    assert b.p == pytest.approx(13.0, abs=0.05) and b.q_mid == pytest.approx(0.0, abs=0.05)
    # the cluster spans q in [-0.5 - 0.2 - 1.227, 1.0 + 0.2 + 1.227] at p = 8 (node-rounded)
    assert a.q_mid - 0.5 * (a.j_hi - a.j_lo).max() * 0.1 == pytest.approx(-1.9, abs=0.1)
    left_then_right = np.array([[2.0, 0.0], [7.0, 2.45], [9.0, 2.45], [13.0, -1.5], [16.0, 0.0]])
    assert path_sides(left_then_right, clusters) == {a.label: 1, b.label: -1}
    # a cluster beyond the path's end is not spanned
    assert path_sides(np.array([[2.0, 0.0], [10.0, 2.45]]), clusters) == {a.label: 1}
    assert labels[60, 25] == a.label  # row (8 - 2) / 0.1, column (0 + 2.5) / 0.1


def test_keeps_left_when_right_is_only_slightly_cheaper(straight_frame: CurvilinearFrame) -> None:
    pl = CorridorPlanner(straight_frame, homotopy_hysteresis=0.15)
    first = pl.plan(START, disc((8.0, -0.6)))  # left needs q >= 0.83, right q <= -2.03
    assert first.status == "avoid" and list(first.sides.values()) == [1]
    moved = disc((8.0, 0.2))  # now left needs q >= 1.63, right q <= -1.23
    right, left = class_cost(straight_frame, moved, -1), class_cost(straight_frame, moved, 1)
    assert right < left <= 1.15 * right  # right is cheaper, by less than the hysteresis
    fresh = CorridorPlanner(straight_frame).plan(START, moved)
    assert list(fresh.sides.values()) == [-1]  # without a commitment: the cheaper right side
    second = pl.plan(START, moved)
    assert second.status == "avoid" and list(second.sides.values()) == [1] and second.kept_side
    np.testing.assert_allclose(second.path_xy[0], START[:2], atol=1e-9)  # from the robot
    assert pl.commitment.committed[0][2] == 1


def test_flips_when_the_other_side_is_clearly_cheaper(straight_frame: CurvilinearFrame) -> None:
    pl = CorridorPlanner(straight_frame, homotopy_hysteresis=0.15)
    assert list(pl.plan(START, disc((8.0, -0.6))).sides.values()) == [1]
    moved = disc((8.0, 0.8))  # left needs q >= 2.23, right q <= -0.63
    assert class_cost(straight_frame, moved, 1) > 1.15 * class_cost(straight_frame, moved, -1)
    res = pl.plan(START, moved)
    assert list(res.sides.values()) == [-1] and not res.kept_side


def test_flips_when_the_committed_side_is_blocked(straight_frame: CurvilinearFrame) -> None:
    pl = CorridorPlanner(straight_frame, homotopy_hysteresis=10.0)  # never for cost alone
    assert list(pl.plan(START, disc((8.0, -0.6))).sides.values()) == [1]
    # a second cone at q = 1.4 closes the left side: one cluster from q -1.1 to the edge
    res = pl.plan(START, np.vstack([disc((8.0, 0.1)), disc((8.0, 1.4))]))
    assert res.status == "avoid" and list(res.sides.values()) == [-1]
    q = straight_frame.to_pq(res.path_xy)[:, 1]
    # past the right of the cone at q = 0.1 (radius 0.2): q <= 0.1 - 0.2 - 1.227 = -1.33
    assert q.min() <= (0.1 - 0.2 - INFLATION) + 0.05


def test_commitment_rules() -> None:
    c = DetourCommitment(hysteresis=0.2)
    assert c.keep(12.0, 10.0) and not c.keep(12.1, 10.0)
    assert DetourCommitment(hysteresis=0.0).keep(10.0, 10.0)
