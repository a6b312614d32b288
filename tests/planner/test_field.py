"""Field pass (planner.field): hand-built rows of cones on a straight 60 m teach path (q = y)."""

from __future__ import annotations

import numpy as np
import pytest

from planner.collision import ClearanceGrid, Footprint
from planner.corridor_planner import CorridorPlanner
from planner.curvilinear import CurvilinearFrame
from planner.field import choose_class, field_path, q_at
from planner.homotopy import obstacle_clusters, path_sides
from tests.planner.conftest import disc

INFLATION = Footprint().inflation_m  # 1.227 m
R = 0.15  # cone body radius of the test discs [m]


@pytest.fixture
def long_frame() -> CurvilinearFrame:
    s = np.linspace(0.0, 60.0, 241)
    return CurvilinearFrame(np.stack([s, np.zeros_like(s)], axis=1))


def staggered(n: int = 8, p0: float = 8.0, dp: float = 4.0, q: float = 0.7) -> np.ndarray:
    """The issue's row: n cones at q = +q, -q, +q, ... one every dp from p0."""
    return np.vstack([disc((p0 + dp * k, q if k % 2 == 0 else -q), R) for k in range(n)])


def field_grid(frame: CurvilinearFrame, obs: np.ndarray, p0: float = 2.0,
               length: float = 36.0) -> ClearanceGrid:
    return ClearanceGrid(frame, p0, p0 + length, 2.5, obs, INFLATION, 0.1)


def sides_by_p(path_pq: np.ndarray, clusters: list) -> list[int]:
    sides = path_sides(path_pq, clusters)
    return [sides[c.label] for c in sorted(clusters, key=lambda c: c.p) if c.label in sides]


def test_staggered_row_side_sequence(long_frame: CurvilinearFrame) -> None:
    # cones 4 m apart at q = +-0.7: 4.06 m between centres > 2 (1.227 + 0.15): eight clusters.
    # Between two cones the free band leaves |q| <= 0.7 - 1.377 = -0.68 beside a + cone, so the
    # slalom passes right of each + cone and left of each - cone: sides -1, +1, -1, ... Its cost
    # (|q| ~ 0.7-0.9, alpha q^2 ~ 0.2 per m) is far below the one-side path's (|q| >= 2.08:
    # alpha q^2 = 1.3 per m)
    grid = field_grid(long_frame, staggered())
    clusters, _ = obstacle_clusters(grid)
    assert len(clusters) == 8
    fp = field_path(grid, grid.node(2.0, 0.0), 0.3)
    assert fp is not None and fp.reached_end
    assert sides_by_p(fp.pq, clusters) == [-1, 1, -1, 1, -1, 1, -1, 1]
    # every slice node of the path is free and the slope limit holds (0.8: dq <= 0.4 per 0.5 m)
    assert all(grid.is_free(p, q) for p, q in fp.pq)
    assert np.all(np.abs(np.diff(fp.pq[:, 1])) <= 0.4 + 1e-9)
    assert np.allclose(np.diff(fp.pq[:, 0]), 0.5)


def test_close_row_is_passed_on_one_side(long_frame: CurvilinearFrame) -> None:
    # cones 2 m apart at q = 0.5: their inflated discs overlap (2 m < 2.75 m): one obstacle.
    # Right of it q <= 0.5 - 1.377 = -0.88, left q >= 1.88: alpha q^2 = 0.23 vs 1.06 per m,
    # so the whole row is passed on the right
    obs = np.vstack([disc((8.0 + 2.0 * k, 0.5), R) for k in range(8)])
    grid = field_grid(long_frame, obs)
    clusters, _ = obstacle_clusters(grid)
    assert len(clusters) == 1
    fp = field_path(grid, grid.node(2.0, 0.0), 0.3)
    assert sides_by_p(fp.pq, clusters) == [-1]
    # beside the row the path hugs the boundary: q in [-0.88 - 0.1 (grid), -0.88]
    beside = fp.pq[(fp.pq[:, 0] >= 9.0) & (fp.pq[:, 0] <= 21.0), 1]
    assert np.all(beside <= 0.5 - 1.377) and np.all(beside >= -1.1)


def test_too_steep_a_slalom_is_passed_on_one_side(long_frame: CurvilinearFrame) -> None:
    # two cones 2.8 m apart at q = +0.2, -0.2 (2.83 m between centres > 2.75 m: two clusters).
    # A slalom passes right of the first (q <= 0.2 - 1.377 = -1.18 at p = 8) and left of the
    # second (q >= 1.18 at p = 10.8): it rises 2.35 m within 2.8 m, a mean slope of 0.84 > 0.8.
    # With the default slope limit the field path passes both on one side (|q| >= 1.58: the
    # same side of both)
    obs = np.vstack([disc((8.0, 0.2), R), disc((10.8, -0.2), R)])
    grid = field_grid(long_frame, obs)
    clusters, _ = obstacle_clusters(grid)
    assert len(clusters) == 2
    start = grid.node(2.0, 0.0)
    sides = sides_by_p(field_path(grid, start, 0.3).pq, clusters)
    assert sides in ([1, 1], [-1, -1])


def test_field_path_stops_where_the_field_closes(long_frame: CurvilinearFrame) -> None:
    # a wall of cones across the corridor at p = 20 (0.8 m apart): the path reaches the last
    # slice before the wall's inflated band (20 - 0.15 - 1.227 = 18.6 m) and no further
    obs = np.vstack([disc((20.0, q), R) for q in np.arange(-2.8, 2.81, 0.8)])
    fp = field_path(field_grid(long_frame, obs), (0, 25), 0.3)
    assert not fp.reached_end
    assert 18.0 <= fp.p_end <= 18.65
    assert q_at(fp, 100.0) == fp.pq[-1, 1]


def test_hysteresis_keeps_then_gives_up_the_committed_class(long_frame: CurvilinearFrame) -> None:
    obs = staggered(n=4)
    grid = field_grid(long_frame, obs)
    clusters, _ = obstacle_clusters(grid)
    first = min(clusters, key=lambda c: c.p)  # the + cone at p = 8
    start = grid.node(2.0, 0.0)
    best = choose_class(grid, clusters, {}, start, 0.3, 0.15)
    assert best.sides[first.label] == -1 and not best.kept
    # committed to its left (q >= 2.08 beside it, then the slalom): costlier than the best
    wrong = {first.label: 1}
    far = choose_class(grid, clusters, wrong, start, 0.3, 10.0)
    assert far.kept and far.sides[first.label] == 1
    assert far.path.cost > best.path.cost
    ratio = far.path.cost / best.path.cost
    near = choose_class(grid, clusters, wrong, start, 0.3, 0.5 * (ratio - 1.0))
    assert near.switched and near.sides[first.label] == -1
    # a second cone at q = 2.0 beside the first closes its left: the commitment is infeasible
    blocked = field_grid(long_frame, np.vstack([obs, disc((8.0, 2.0), R)]))
    bcl, _ = obstacle_clusters(blocked)
    lab = min(bcl, key=lambda c: c.p).label
    out = choose_class(blocked, bcl, {lab: 1}, start, 0.3, 10.0)
    assert out.switched and out.sides[lab] == -1


def test_planner_drives_the_whole_row_in_one_class(long_frame: CurvilinearFrame) -> None:
    # replanning every metre along its own plan, the planner never flips a cone's side and
    # every window plan keeps the planner's clearance from every cone
    obs = staggered()
    pl = CorridorPlanner(long_frame)
    pose = (2.0, 0.0, 0.0)
    seen: dict[tuple[float, float], int] = {}
    for _ in range(30):
        res = pl.plan(pose, obs)
        assert res.status == "avoid"
        for key, side in res.sides.items():
            p_key = key[0]
            for (p, q), s in seen.items():
                if abs(p - p_key) < 1.0 and abs(q - key[1]) < 1.0:
                    assert s == side, f"cone at {key} flipped"
            seen[key] = side
        pts = densify_pq(res.path_pq)
        d = np.min(np.hypot(pts[:, None, 0] - obs[None, :, 0], pts[:, None, 1] - obs[None, :, 1]))
        assert d >= INFLATION - 0.08  # the grid's rounding (half a cell diagonal)
        p_next = pose[0] + 1.0
        q_next = float(np.interp(p_next, res.path_pq[:, 0], res.path_pq[:, 1]))
        pose = (p_next, q_next, 0.0)
        if p_next > 36.0:
            break
    assert sorted(seen.values()).count(-1) >= 4 and sorted(seen.values()).count(1) >= 4


def densify_pq(pq: np.ndarray) -> np.ndarray:
    from planner.collision import densify

    return densify(pq, 0.02)
