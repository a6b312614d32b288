"""The taught world's obstacles in the corridor, from a hand-made teach record."""

import numpy as np

from sim.robot.free_space import GroundGrid, free_cells
from sim.robot.taught_obstacles import taught_obstacles
from sim.teach.record import TeachRecord

H = 1.0  # sensor height above the ground [m]


def _record(points_world: np.ndarray) -> TeachRecord:
    """One vertex at the origin, the sensor 1 m up, the given world points as its keyframe."""
    T_vs = np.eye(4)
    T_vs[2, 3] = H
    pts = points_world - [0.0, 0.0, H]  # sensor frame (the vertex pose is the identity)
    return TeachRecord.from_parts(np.eye(4)[None], T_vs, [(pts, np.ones(len(pts)))],
                                  np.array([[0.0, 0.0], [10.0, 0.0]]),
                                  np.array([[0.0, 0.0], [10.0, 0.0]]),
                                  {"submap_neighbours": 0, "submap_voxel_m": 0.05})


def _ground(x0: float, x1: float, y0: float, y1: float) -> np.ndarray:
    xs, ys = np.meshgrid(np.arange(x0, x1, 0.05), np.arange(y0, y1, 0.05))
    return np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], 1)


def _column(x: float, y: float, top: float) -> np.ndarray:
    """The sides of a 0.2 m square post from the ground to ``top`` [m]."""
    zs = np.arange(0.0, top, 0.05)
    side = np.arange(-0.1, 0.1, 0.05)
    pts = [(x + a, y + b, z) for z in zs for a, b in
           [(s, -0.1) for s in side] + [(s, 0.1) for s in side]]
    return np.array(pts)


def test_posts_in_the_corridor_between_drivable_and_overhead_are_obstacles() -> None:
    ground = _ground(0.0, 10.0, -4.0, 4.0)
    rock = _column(5.0, 2.0, 0.35)       # 2 m beside the path, 0.35 m tall: an obstacle
    low = _column(3.0, -1.0, 0.15)       # 0.15 m: drivable
    far = _column(6.0, 3.8, 1.0)         # 3.8 m beside the path: outside a 3 m half-width
    canopy = np.array([[7.0, 0.0, z] for z in np.arange(2.6, 3.0, 0.05)])  # above the vehicle
    rec = _record(np.vstack([ground, rock, low, far, canopy]))
    obs = taught_obstacles(rec, rec.route_xy, half_width_m=3.0, min_height_m=0.2,
                           max_height_m=2.3)
    assert len(obs) > 0
    # only the rock's points higher than 0.2 m: within 0.15 m of (5, 2)
    assert np.all(np.abs(obs - [5.0, 2.0]).max(axis=1) <= 0.15)
    # nothing at all without it
    plain = taught_obstacles(_record(np.vstack([ground, low, far, canopy])), rec.route_xy,
                             3.0, 0.2, 2.3)
    assert plain.shape == (0, 2)


def test_ground_grid_and_free_cells_hand_computed() -> None:
    grid = GroundGrid(np.array([[0.1, 0.1, 0.0], [0.2, 0.2, -0.1], [0.6, 0.1, 0.3]]), 0.25)
    # cell (0, 0) holds z 0 and -0.1: ground -0.1; cell (2, 0) holds only 0.3
    np.testing.assert_allclose(grid.ground_z(np.array([[0.05, 0.05], [0.55, 0.2], [5, 5]])),
                               [-0.1, 0.3, np.nan])
    live = np.array([[0.1, 0.15, -0.05],   # 0.05 above the ground: free
                     [0.6, 0.2, 0.32],     # 0.02 above: free
                     [0.62, 0.22, 0.5],    # same cell, 0.2 above: the cell stands
                     [3.0, 3.0, 0.0]])     # no taught ground there: unknown
    free = free_cells(live, grid, np.zeros(2))
    np.testing.assert_allclose(free, [[0.125, 0.125, -0.1]])
