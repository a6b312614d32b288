"""Collision model: the vehicle footprint, obstacle inflation and a (p, q) clearance grid.

The footprint is the Warthog's 1.52 x 1.38 m rectangle. The planner state is a point (p, q)
without heading, so the rectangle is covered by its circumscribed disc (radius
``hypot(L, W) / 2`` = 1.03 m) plus a safety margin: any heading is then safe. The corridor bound
``|q| <= q_max`` applies to the vehicle's reference point (its centre), as in vtr3's CBIT.

:class:`ClearanceGrid` samples the planning window on a regular (p, q) lattice, maps every node
to the map frame with the curvilinear frame and stores its Euclidean (map-frame) distance to
the nearest obstacle point (a ``cKDTree`` query), so curves cause no distortion. A state is
valid when the clearance of its nearest node exceeds the inflation radius: the OMPL validity
checker is one array lookup. The same grid answers "is there any passage through the
corridor?" with a connected-component labelling of its free nodes.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import ndimage
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from planner.curvilinear import CurvilinearFrame

WARTHOG_LENGTH_M = 1.52
WARTHOG_WIDTH_M = 1.38
COARSE_STRIDE = 4  # the clearance's coarse pass: every 4th node in p and q


@dataclass(frozen=True)
class Footprint:
    """Rectangular vehicle footprint [m] and safety margin [m]."""

    length_m: float = WARTHOG_LENGTH_M
    width_m: float = WARTHOG_WIDTH_M
    margin_m: float = 0.2

    @property
    def radius_m(self) -> float:
        """Circumscribed disc radius of the rectangle [m] (no margin)."""
        return 0.5 * math.hypot(self.length_m, self.width_m)

    @property
    def inflation_m(self) -> float:
        """Obstacle inflation radius [m]: circumscribed radius plus margin."""
        return self.radius_m + self.margin_m


class ClearanceGrid:
    """Clearance of a (p, q) window of the corridor.

    Args:
        frame: curvilinear frame of the teach path.
        p_lo: window start [m] (arc length).
        p_hi: window end [m].
        q_max: corridor half-width [m]; nodes span ``q`` in ``[-q_max, q_max]``.
        obstacles_xy: ``(K, 2)`` float, map frame [m] (may be empty).
        inflation_m: a node is free when its clearance exceeds this [m].
        resolution_m: node spacing in p and q [m].

    Attributes:
        clearance: ``(n_p, n_q)`` float64 distance [m] to the nearest obstacle (capped).
        free: ``(n_p, n_q)`` bool, ``clearance > inflation_m``.
    """

    def __init__(
        self,
        frame: CurvilinearFrame,
        p_lo: float,
        p_hi: float,
        q_max: float,
        obstacles_xy: np.ndarray,
        inflation_m: float,
        resolution_m: float = 0.1,
    ) -> None:
        self.p_lo = float(p_lo)
        self.q_max = float(q_max)
        self.res = float(resolution_m)
        self.inv_res = 1.0 / self.res
        self.n_p = max(int(math.ceil((p_hi - p_lo) / self.res)) + 1, 2)
        self.n_q = int(round(2.0 * q_max / self.res)) + 1
        self.p_hi = self.p_lo + (self.n_p - 1) * self.res
        self.inflation_m = float(inflation_m)
        ps = self.p_lo + self.res * np.arange(self.n_p)
        qs = -self.q_max + self.res * np.arange(self.n_q)
        self.ps, self.qs = ps, qs
        cap = self.inflation_m + 0.5  # only clearances up to the inflation are ever read
        obs = np.asarray(obstacles_xy, dtype=np.float64).reshape(-1, 2)
        if obs.shape[0] == 0:
            self.clearance = np.full((self.n_p, self.n_q), cap)
        else:
            # to_xy is affine in q at a given p: one centre and one normal per row
            base = frame.to_xy(np.stack([ps, np.zeros_like(ps)], axis=1))
            normal = frame.to_xy(np.stack([ps, np.ones_like(ps)], axis=1)) - base
            xy = (base[:, None, :] + qs[None, :, None] * normal[:, None, :]).reshape(-1, 2)
            # only obstacles near the window matter
            reach = self.q_max * np.abs(normal)  # (the nodes' box, from the rows' ends)
            lo = (base - reach).min(axis=0) - cap
            hi = (base + reach).max(axis=0) + cap
            near = np.all((obs >= lo) & (obs <= hi), axis=1)
            obs = obs[near]
            if obs.shape[0] == 0:
                self.clearance = np.full((self.n_p, self.n_q), cap)
            else:
                self.clearance = _capped_distances(cKDTree(obs), xy, self.n_p, self.n_q, cap)
        self.free = self.clearance > self.inflation_m
        self._free_list = self.free.tolist()  # nested lists: fastest scalar lookup from Python

    def with_free(self, free: np.ndarray) -> ClearanceGrid:
        """A shallow copy of this grid with another ``(n_p, n_q)`` bool free mask."""
        if free.shape != self.free.shape:
            raise ValueError(f"free mask must have shape {self.free.shape}, got {free.shape}")
        out = copy.copy(self)
        out.free = free
        out._free_list = free.tolist()
        return out

    def crop(self, p_hi: float) -> ClearanceGrid:
        """A copy of this grid cut to its rows up to ``p_hi`` [m] (same lattice, same p_lo)."""
        n = min(max(int(math.ceil((p_hi - self.p_lo) * self.inv_res - 1e-9)) + 1, 2), self.n_p)
        out = copy.copy(self)
        out.n_p = n
        out.p_hi = self.p_lo + (n - 1) * self.res
        out.ps = self.ps[:n]
        out.clearance = self.clearance[:n]
        out.free = self.free[:n].copy()
        out._free_list = out.free.tolist()
        return out

    # -- lookups ----------------------------------------------------------------------------
    def node(self, p: float, q: float) -> tuple[int, int]:
        """Nearest node index (i along p, j along q), clipped to the grid."""
        i = min(max(int(round((p - self.p_lo) * self.inv_res)), 0), self.n_p - 1)
        j = min(max(int(round((q + self.q_max) * self.inv_res)), 0), self.n_q - 1)
        return i, j

    def is_free(self, p: float, q: float) -> bool:
        """True if (p, q) [m] is inside the corridor and its nearest node is free."""
        if q > self.q_max or q < -self.q_max:
            return False
        i = int((p - self.p_lo) * self.inv_res + 0.5)
        j = int((q + self.q_max) * self.inv_res + 0.5)
        if i < 0 or i >= self.n_p:
            return False
        return self._free_list[i][j]

    def is_state_free(self, state: Any) -> bool:
        """:meth:`is_free` for an OMPL state ``(p, q)`` (the validity checker, one call deep)."""
        p, q = state[0], state[1]
        if q > self.q_max or q < -self.q_max:
            return False
        i = int((p - self.p_lo) * self.inv_res + 0.5)
        if i < 0 or i >= self.n_p:
            return False
        return self._free_list[i][int((q + self.q_max) * self.inv_res + 0.5)]

    def polyline_free(self, pq: np.ndarray, step_m: float | None = None) -> bool:
        """True if every point of the ``(L, 2)`` (p, q) polyline, sampled at ``step_m``, is free."""
        pts = densify(np.asarray(pq, dtype=np.float64), step_m or 0.5 * self.res)
        if np.any(np.abs(pts[:, 1]) > self.q_max + 1e-9):
            return False
        i = np.rint((pts[:, 0] - self.p_lo) * self.inv_res).astype(np.int64)
        j = np.rint((pts[:, 1] + self.q_max) * self.inv_res).astype(np.int64)
        if np.any(i < 0) or np.any(i >= self.n_p):
            return False
        return bool(np.all(self.free[i, np.clip(j, 0, self.n_q - 1)]))

    def relax_around(self, p: float, q: float, radius_m: float, hard_clearance_m: float) -> None:
        """Mark nodes within ``radius_m`` of (p, q) free if their clearance > ``hard_clearance_m``.

        Used at the robot's position: a tracking error that puts the robot a few centimetres
        into the margin must not freeze it; only the bare footprint is a hard limit there.
        """
        i0, j0 = self.node(p, q)
        n = int(math.ceil(radius_m * self.inv_res))
        i_lo, i_hi = max(i0 - n, 0), min(i0 + n + 1, self.n_p)
        j_lo, j_hi = max(j0 - n, 0), min(j0 + n + 1, self.n_q)
        pp = self.ps[i_lo:i_hi, None] - p
        qq = self.qs[None, j_lo:j_hi] - q
        near = pp * pp + qq * qq <= radius_m * radius_m
        ok = near & (self.clearance[i_lo:i_hi, j_lo:j_hi] > hard_clearance_m)
        if np.any(ok & ~self.free[i_lo:i_hi, j_lo:j_hi]):
            self.free[i_lo:i_hi, j_lo:j_hi] |= ok
            self._free_list = self.free.tolist()

    def components(self, connectivity: int = 8) -> np.ndarray:
        """``(n_p, n_q)`` int labels of 8- (or 4-) connected free regions (0 = occupied)."""
        structure = np.ones((3, 3), bool) if connectivity == 8 else None
        labels, _ = ndimage.label(self.free, structure=structure)
        return labels

    def region(self, start: tuple[int, int]) -> np.ndarray:
        """``(n_p, n_q)`` bool: the free nodes 8-connected to node ``start`` (i, j)."""
        labels = self.components(connectivity=8)
        return labels == labels[start]

    def goal_q(self, region: np.ndarray) -> float | None:
        """The ``q`` [m] of ``region`` at the window's end nearest to 0 (None: not reached)."""
        goal_js = np.flatnonzero(region[-1])
        if goal_js.size == 0:
            return None
        return float(self.qs[goal_js[np.argmin(np.abs(self.qs[goal_js]))]])

    def goal_q_near(self, region: np.ndarray, q_want: float) -> float | None:
        """The ``q`` [m] of ``region`` at the window's end nearest to ``q_want`` (None: none)."""
        goal_js = np.flatnonzero(region[-1])
        if goal_js.size == 0:
            return None
        return float(self.qs[goal_js[np.argmin(np.abs(self.qs[goal_js] - q_want))]])

    def shortest_path(
        self, start: tuple[int, int], goal: tuple[int, int], alpha: float
    ) -> np.ndarray | None:
        """Lowest ``integral (1 + alpha q^2) ds`` path over free nodes (8-neighbour Dijkstra).

        Args:
            start: start node (i, j).
            goal: goal node (i, j).
            alpha: lateral cost weight [1/m^2].

        Returns:
            ``(L, 2)`` (p, q) [m] node positions from start to goal, or None if unreachable.
        """
        n_p, n_q = self.n_p, self.n_q
        idx = np.arange(n_p * n_q).reshape(n_p, n_q)
        rows, cols, vals = [], [], []
        for di, dj in ((1, 0), (0, 1), (1, 1), (1, -1)):
            j0, j1 = max(-dj, 0), n_q - max(dj, 0)
            a = idx[0 : n_p - di, j0:j1]
            b = idx[di:n_p, j0 + dj : j1 + dj]
            fa = self.free.ravel()[a]
            fb = self.free.ravel()[b]
            ok = fa & fb
            a, b = a[ok], b[ok]
            qa = self.qs[a % n_q]
            qb = self.qs[b % n_q]
            length = self.res * math.hypot(di, dj)
            w = length * (1.0 + alpha * (qa * qa + qa * qb + qb * qb) / 3.0)
            rows += [a, b]
            cols += [b, a]
            vals += [w, w]
        graph = csr_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
            shape=(n_p * n_q, n_p * n_q),
        )
        s, g = int(idx[start]), int(idx[goal])
        dist, pred = dijkstra(graph, indices=s, return_predecessors=True)
        if not np.isfinite(dist[g]):
            return None
        chain = [g]
        while chain[-1] != s:
            chain.append(int(pred[chain[-1]]))
        nodes = np.asarray(chain[::-1])
        return np.stack([self.ps[nodes // n_q], self.qs[nodes % n_q]], axis=1)


def _capped_distances(tree: cKDTree, xy: np.ndarray, n_p: int, n_q: int, cap: float,
                      stride: int = COARSE_STRIDE) -> np.ndarray:
    """``(n_p, n_q)`` distance [m] from each lattice node ``xy`` to the tree's points, capped.

    Coarse to fine (the distance is 1-Lipschitz): the nodes every ``stride`` rows and columns
    are queried first; a node whose coarse representative's distance minus the two nodes'
    map-frame distance is at least ``cap`` is at least ``cap`` away itself and is not queried.
    Exact: the same values as querying every node.
    """
    xy3 = xy.reshape(n_p, n_q, 2)
    ci, cj = np.arange(0, n_p, stride), np.arange(0, n_q, stride)
    dc, _ = tree.query(xy3[ci][:, cj].reshape(-1, 2), k=1, distance_upper_bound=cap + 1.0)
    dc = dc.reshape(ci.size, cj.size)
    ri = np.minimum(np.rint(np.arange(n_p) / stride).astype(np.int64), ci.size - 1)
    rj = np.minimum(np.rint(np.arange(n_q) / stride).astype(np.int64), cj.size - 1)
    gap = np.linalg.norm(xy3 - xy3[ci[ri]][:, cj[rj]], axis=2)
    need = (dc[ri][:, rj] - gap < cap).ravel()
    out = np.full(n_p * n_q, cap)
    if np.any(need):
        d, _ = tree.query(xy[need], k=1, distance_upper_bound=cap)
        out[need] = np.minimum(d, cap)
    return out.reshape(n_p, n_q)


def densify(pq: np.ndarray, step_m: float) -> np.ndarray:
    """Resample an ``(L, 2)`` polyline so that consecutive points are at most ``step_m`` apart."""
    if pq.shape[0] < 2:
        return pq
    seg = np.diff(pq, axis=0)
    lens = np.linalg.norm(seg, axis=1)
    n = np.maximum(np.ceil(lens / step_m).astype(np.int64), 1)
    # segment k gives pq[k] + (j / n_k) seg[k], j = 1 .. n_k: all segments at once, the same
    # operations per point as one segment at a time
    k = np.repeat(np.arange(len(seg)), n)
    j = np.arange(1, len(k) + 1) - np.repeat(np.cumsum(n) - n, n)
    t = (j / n[k])[:, None]
    return np.concatenate([pq[:1], pq[k] + t * seg[k]], axis=0)


def resample(pq: np.ndarray, step_m: float) -> np.ndarray:
    """Resample an ``(L, 2)`` polyline at uniform arc length ``<= step_m`` (end points kept)."""
    if pq.shape[0] < 2:
        return pq
    seg = np.linalg.norm(np.diff(pq, axis=0), axis=1)
    keep = np.concatenate([[True], seg > 1e-9])
    pq = pq[keep]
    if pq.shape[0] < 2:
        return pq
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pq, axis=0), axis=1))])
    n = max(int(np.ceil(s[-1] / step_m)), 1)
    t = np.linspace(0.0, s[-1], n + 1)
    return np.stack([np.interp(t, s, pq[:, 0]), np.interp(t, s, pq[:, 1])], axis=1)


def lateral_cost(pq: np.ndarray, alpha: float) -> float:
    """Closed-form ``integral (1 + alpha q^2) ds`` [m] along an ``(L, 2)`` (p, q) polyline.

    On a straight segment from (p0, q0) to (p1, q1) of length L, q is linear in the segment
    parameter, so the integral is ``L (1 + alpha (q0^2 + q0 q1 + q1^2) / 3)``.
    """
    if pq.shape[0] < 2:
        return 0.0
    q0, q1 = pq[:-1, 1], pq[1:, 1]
    seg_len = np.linalg.norm(np.diff(pq, axis=0), axis=1)
    return float(np.sum(seg_len * (1.0 + alpha * (q0 * q0 + q0 * q1 + q1 * q1) / 3.0)))
