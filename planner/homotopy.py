"""Detour commitment: which side of each obstacle cluster a plan passes, kept between replans.

Obstacle clusters are the 8-connected components of the occupied nodes of a replan's
:class:`~planner.collision.ClearanceGrid` (obstacle points inflated by the footprint radius and
margin): two obstacles closer than the vehicle can pass between are one cluster. A path in
(p, q) passes cluster ``c`` on the side

    side_c = sign(q_path(p_c) - q_mid_c)

where ``p_c`` is the cluster's mean arc length and ``q_mid_c`` the middle of its occupied
``q`` span in the grid row at ``p_c``: +1 = left (the obstacle on the robot's right), -1 = right.
The vector of sides over the clusters the path spans is its homotopy class in the window.

:class:`DetourCommitment` remembers the sides of the last plan at the clusters' positions
(teach-frame (p, q), so they survive the window moving). On the next replan each new cluster
inherits the side of a remembered cluster whose position lies inside it (or, failing that,
whose centre is within ``match_m``). :func:`constrain` closes the other side of every committed
cluster (the grid nodes between the cluster and the corridor edge, in the cluster's rows), so a
plan on the constrained grid keeps every committed side.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from planner.collision import ClearanceGrid, lateral_cost


@dataclass(frozen=True)
class Cluster:
    """One connected occupied region of a clearance grid.

    Attributes:
        label: component label in the grid (>= 1).
        p: mean arc length of its nodes [m].
        q_mid: middle of its ``q`` span in the row at ``p`` [m].
        rows: ``(R,)`` int grid rows (along p) it occupies, ascending.
        j_lo: ``(R,)`` int lowest occupied column (along q) per row.
        j_hi: ``(R,)`` int highest occupied column per row.
    """

    label: int
    p: float
    q_mid: float
    rows: np.ndarray
    j_lo: np.ndarray
    j_hi: np.ndarray


def obstacle_clusters(grid: ClearanceGrid) -> tuple[list[Cluster], np.ndarray]:
    """Clusters of the grid's occupied nodes and the ``(n_p, n_q)`` int label image."""
    labels, n = ndimage.label(~grid.free, structure=np.ones((3, 3), bool))
    clusters = []
    for k, sl in enumerate(ndimage.find_objects(labels), start=1):
        if sl is None:
            continue
        sub = labels[sl] == k
        rows = np.flatnonzero(sub.any(axis=1))
        j_lo = sub[rows].argmax(axis=1)
        j_hi = sub.shape[1] - 1 - sub[rows, ::-1].argmax(axis=1)
        ii, _ = np.nonzero(sub)
        i_mean = float(np.mean(ii))
        r = int(np.argmin(np.abs(rows - i_mean)))
        off_i, off_j = sl[0].start, sl[1].start
        q_mid = 0.5 * (grid.qs[j_lo[r] + off_j] + grid.qs[j_hi[r] + off_j])
        clusters.append(Cluster(k, float(grid.ps[0] + (i_mean + off_i) * grid.res), float(q_mid),
                                rows + off_i, j_lo + off_j, j_hi + off_j))
    return clusters, labels


def path_sides(pq: np.ndarray, clusters: list[Cluster]) -> dict[int, int]:
    """Side (+1 left, -1 right) the ``(L, 2)`` (p, q) path passes each cluster it spans."""
    out: dict[int, int] = {}
    if pq.shape[0] < 2:
        return out
    for c in clusters:
        if pq[0, 0] <= c.p <= pq[-1, 0]:
            q = float(np.interp(c.p, pq[:, 0], pq[:, 1]))
            out[c.label] = 1 if q >= c.q_mid else -1
    return out


def constrain(grid: ClearanceGrid, clusters: list[Cluster], sides: dict[int, int]) -> ClearanceGrid:
    """A copy of ``grid`` where each cluster in ``sides`` can only be passed on that side."""
    free = grid.free.copy()
    for c in clusters:
        side = sides.get(c.label)
        if side is None:
            continue
        for i, lo, hi in zip(c.rows, c.j_lo, c.j_hi, strict=True):
            if i >= grid.n_p:
                break  # a cropped grid: the cluster's rows beyond its end
            if side > 0:
                free[i, :lo] = False  # pass left: close the right side
            else:
                free[i, hi + 1:] = False
    return grid.with_free(free)


class DetourCommitment:
    """Sides chosen around obstacle clusters, remembered between replans.

    Args:
        hysteresis: keep the committed class unless the other is cheaper by more than this
            fraction of its cost (see ``PlannerConfig.homotopy_hysteresis``).
        match_m: a remembered cluster centre within this distance [m] of a new cluster's
            centre (in (p, q)) matches it when its position is not inside the new cluster.
    """

    def __init__(self, hysteresis: float = 0.15, match_m: float = 1.0) -> None:
        self.hysteresis = float(hysteresis)
        self.match_m = float(match_m)
        self._memory: list[tuple[float, float, int]] = []  # (p, q_mid, side)

    def clear(self) -> None:
        """Forget every commitment."""
        self._memory = []

    @property
    def committed(self) -> list[tuple[float, float, int]]:
        """Remembered ``(p [m], q [m], side)`` of the last plan."""
        return list(self._memory)

    def sides_for(
        self, grid: ClearanceGrid, clusters: list[Cluster], labels: np.ndarray
    ) -> dict[int, int]:
        """Committed side per new cluster label (clusters with no or a contested match omitted)."""
        votes: dict[int, set[int]] = {}
        for p, q, side in self._memory:
            i, j = grid.node(p, q)
            inside = grid.ps[0] <= p <= grid.ps[-1] and abs(q) <= grid.q_max
            label = int(labels[i, j]) if inside else 0
            if label == 0 and clusters:
                d = [np.hypot(c.p - p, c.q_mid - q) for c in clusters]
                k = int(np.argmin(d))
                label = clusters[k].label if d[k] <= self.match_m else 0
            if label:
                votes.setdefault(label, set()).add(side)
        return {lab: s.pop() for lab, s in votes.items() if len(s) == 1}

    def keep(self, cost_committed: float, cost_other: float) -> bool:
        """True unless the other class is cheaper by more than the hysteresis fraction."""
        return cost_committed <= (1.0 + self.hysteresis) * cost_other

    def class_grid(
        self,
        grid: ClearanceGrid,
        clusters: list[Cluster],
        committed: dict[int, int],
        start: tuple[int, int],
        q_goal: float,
        alpha: float,
    ) -> tuple[ClearanceGrid, float, bool]:
        """The grid of the homotopy class to plan in, its goal ``q`` [m], and a kept flag.

        The classes are compared by their grid Dijkstra costs (deterministic, unlike a sampled
        path's): the committed class, unless the best path over all classes passes a committed
        cluster on the other side and is cheaper by more than the hysteresis, or the committed
        class has no passage. The grid returned is closed to every other class. The flag is
        True when the committed class was kept against a cheaper one.
        """
        gj = int(np.argmin(np.abs(grid.qs - q_goal)))
        best = grid.shortest_path(start, (grid.n_p - 1, gj), alpha)
        best_sides = {} if best is None else path_sides(best, clusters)
        cgrid = constrain(grid, clusters, committed)
        cq = cgrid.goal_q(cgrid.region(start)) if cgrid.free[start] else None
        if cq is not None:
            if best is None or not conflicts(best_sides, committed):
                return cgrid, cq, False
            cj = int(np.argmin(np.abs(cgrid.qs - cq)))
            alt = cgrid.shortest_path(start, (cgrid.n_p - 1, cj), alpha)
            if alt is not None and self.keep(lateral_cost(alt, alpha), lateral_cost(best, alpha)):
                return cgrid, cq, True
        return constrain(grid, clusters, best_sides), q_goal, False

    def update(self, clusters: list[Cluster], sides: dict[int, int]) -> None:
        """Remember the sides of the plan just made (clusters it does not span are dropped)."""
        self._memory = [(c.p, c.q_mid, sides[c.label]) for c in clusters if c.label in sides]


def conflicts(sides: dict[int, int], committed: dict[int, int]) -> bool:
    """True if a path's ``sides`` contradict a committed side of a cluster it spans."""
    return any(sides.get(lab, s) != s for lab, s in committed.items())
