"""Clearance grid: the coarse-to-fine distance query and the crop."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from planner.collision import ClearanceGrid
from planner.curvilinear import CurvilinearFrame
from tests.planner.conftest import disc


def test_coarse_to_fine_clearance_equals_the_full_query() -> None:
    # a 60 m radius arc (the lattice is not a square one in xy) with ten cones, some outside
    # the corridor: every node's capped distance is the one a query of every node gives
    th = np.linspace(0.0, 1.0, 301)
    frame = CurvilinearFrame(np.stack([60.0 * np.sin(th), 60.0 - 60.0 * np.cos(th)], axis=1))
    rng = np.random.default_rng(5)
    centres = frame.to_xy(np.c_[rng.uniform(0.0, 32.0, 10), rng.uniform(-3.5, 3.5, 10)])
    obs = np.vstack([disc(tuple(c), 0.15) for c in centres])
    grid = ClearanceGrid(frame, 1.0, 31.0, 2.5, obs, 1.23, 0.1)
    pp, qq = np.meshgrid(grid.ps, grid.qs, indexing="ij")
    xy = frame.to_xy(np.c_[pp.ravel(), qq.ravel()])
    cap = 1.23 + 0.5
    d, _ = cKDTree(obs).query(xy, distance_upper_bound=cap)
    np.testing.assert_allclose(grid.clearance, np.minimum(d, cap).reshape(grid.n_p, grid.n_q),
                               atol=1e-9)
    # a crop keeps the first rows, values and free mask alike
    crop = grid.crop(15.0)
    assert crop.n_p == 141 and crop.p_hi == 15.0 and crop.ps[-1] == 15.0
    np.testing.assert_array_equal(crop.free, grid.free[:141])
    assert crop.is_free(20.0, 0.0) is False  # beyond the crop: outside
