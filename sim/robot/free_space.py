"""Free space a live scan observes, for clearing the obstacle memory (a moving object's trail).

A square cell of ``cell_m`` (teach-vertex frame) is *observed free* when the live scan has
returns in it and every one lies less than ``ground_tol_m`` above the taught ground there (the
lowest teach-map point of the cell): the ground is seen and nothing stands on it. A cone, a
box, a standing pedestrian or snow put returns above the ground (not free); a cell without
returns (occluded, or too close to the vehicle for the lowest beam: the blind spot) is
unknown, not free. Only cells within ``range_m`` of the sensor are tested (the obstacle
memory's trail is near the robot).

The obstacle memory forgets the points that fall in observed-free cells
(:meth:`planner.obstacles.ObstacleMemory.clear_free`).
"""

from __future__ import annotations

import numpy as np

FREE_CELL_M = 0.25  # cell edge [m]
GROUND_TOL_M = 0.1  # a return less than this above the taught ground is ground [m]
FREE_RANGE_M = 10.0  # cells farther than this from the sensor are not tested [m]
_OFFSET = 1 << 30  # cell index offset: keys fit int64 for |index| < 2^30


def _codes(keys: np.ndarray) -> np.ndarray:
    """One int64 per (kx, ky) cell index pair."""
    return (keys[:, 0] + _OFFSET) * (2 * _OFFSET) + (keys[:, 1] + _OFFSET)


class GroundGrid:
    """Lowest map point per ``cell_m`` cell of a map cloud (its frame): the taught ground.

    Args:
        map_xyz: (N, 3) float map points [m].
        cell_m: cell edge [m].
    """

    def __init__(self, map_xyz: np.ndarray, cell_m: float = FREE_CELL_M) -> None:
        if cell_m <= 0:
            raise ValueError(f"cell_m must be > 0, got {cell_m}")
        self.cell_m = float(cell_m)
        xyz = np.asarray(map_xyz, np.float64).reshape(-1, 3)
        codes = _codes(np.floor(xyz[:, :2] / self.cell_m).astype(np.int64))
        order = np.argsort(codes, kind="stable")
        codes = codes[order]
        starts = np.flatnonzero(np.r_[True, codes[1:] != codes[:-1]]) if len(codes) else \
            np.zeros(0, np.int64)
        self._codes = codes[starts]
        self._zmin = np.minimum.reduceat(xyz[order, 2], starts) if len(codes) else np.zeros(0)

    def ground_z(self, xy: np.ndarray) -> np.ndarray:
        """(N,) float64 taught ground height under points ``xy`` (N, 2) [m]; NaN: no map point."""
        xy = np.asarray(xy, np.float64).reshape(-1, 2)
        out = np.full(len(xy), np.nan)
        if not len(self._codes) or not len(xy):
            return out
        codes = _codes(np.floor(xy / self.cell_m).astype(np.int64))
        i = np.minimum(np.searchsorted(self._codes, codes), len(self._codes) - 1)
        hit = self._codes[i] == codes
        out[hit] = self._zmin[i[hit]]
        return out


def free_cells(
    live_xyz: np.ndarray,
    grid: GroundGrid,
    sensor_xy: np.ndarray,
    ground_tol_m: float = GROUND_TOL_M,
    range_m: float = FREE_RANGE_M,
) -> np.ndarray:
    """(F, 3) float64 centres of the cells observed free, at the taught ground height [m].

    In the grid's frame.

    Args:
        live_xyz: (N, 3) live returns in the grid's (map) frame [m].
        grid: the taught ground.
        sensor_xy: (2,) the sensor's position in that frame [m].
        ground_tol_m: returns less than this above the taught ground are ground [m].
        range_m: only cells whose returns lie within this of the sensor (horizontally) [m].
    """
    pts = np.asarray(live_xyz, np.float64).reshape(-1, 3)
    pts = pts[np.linalg.norm(pts[:, :2] - np.asarray(sensor_xy, np.float64)[:2], axis=1)
              <= range_m]
    if not len(pts):
        return np.zeros((0, 3))
    keys = np.floor(pts[:, :2] / grid.cell_m).astype(np.int64)
    height = pts[:, 2] - grid.ground_z(pts[:, :2])
    standing = ~(height < ground_tol_m)  # NaN (no taught ground) is not free either
    cells, inv = np.unique(_codes(keys), return_inverse=True)
    blocked = np.zeros(len(cells), bool)
    np.logical_or.at(blocked, inv.ravel(), standing)
    first = np.zeros(len(cells), np.int64)
    first[inv.ravel()[::-1]] = np.arange(len(pts))[::-1]  # one point of each cell
    free = ~blocked
    centres = (keys[first[free]] + 0.5) * grid.cell_m
    return np.column_stack([centres, grid.ground_z(centres)])
