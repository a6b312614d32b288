"""Coarse global pass over a field of obstacles: one side sequence for the whole look-ahead.

The corridor planner's window (14 m) sees three or four cones of a row at a time; choosing the
side of each as it comes into view can leave the robot beside a later one on the wrong side.
:func:`field_path` looks at the whole look-ahead grid (``PlannerConfig.lookahead_m``, 30 m by
default) at once: a dynamic programme over p-slices ``stride`` rows apart (0.5 m at the default
0.1 m grid), whose states are the grid's free q nodes of each slice. A transition from node
``j`` of slice ``k`` to node ``j + dj`` of slice ``k + 1`` is allowed when

* ``|dj| res <= max_slope * dp`` (a heading the vehicle can hold: 0.8 = 39 degrees), and
* every grid node on the straight segment between them (one per row, nearest in q) is free,

and costs the lateral cost of the segment, ``L (1 + alpha (q0^2 + q0 q1 + q1^2) / 3)``
(:func:`planner.collision.lateral_cost`), plus ``turn_weight * (dq/dp)^2 * dp`` (a weaving
path costs more than the straight one of the same length). The programme ends at the farthest
slice it reaches, with ``alpha q^2 rejoin_m`` added at the end for the way back to ``q = 0``.

The optimal node sequence is a path through every obstacle of the field together; its sides
(:func:`planner.homotopy.path_sides`) are the homotopy class the window plan is held to
(:func:`planner.homotopy.constrain`), and its ``q`` at the window's end is the window plan's
goal. A row or a wall of obstacles is thereby seen as one thing: e.g. a staggered row whose
slalom needs a heading steeper than ``max_slope`` is passed entirely on one side.

Cost: one vectorised pass per slice, ``(2 D + 1)`` shifted copies of the free rows (``D`` the
largest ``dj``): ~1-2 ms for a 30 m x 5 m field at 0.1 m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planner.collision import ClearanceGrid
from planner.homotopy import Cluster, conflicts, constrain, path_sides

DEFAULT_STRIDE_M = 0.5
DEFAULT_MAX_SLOPE = 0.8
DEFAULT_TURN_WEIGHT = 1.0


@dataclass(frozen=True)
class FieldPath:
    """Result of :func:`field_path`.

    Attributes:
        pq: ``(K, 2)`` (p, q) [m] of the slice nodes from the start to the farthest slice reached.
        cost: its cost [m] (lateral cost, turn term and the rejoin term at its end).
        reached_end: the path reaches the grid's last row.
    """

    pq: np.ndarray
    cost: float
    reached_end: bool

    @property
    def p_end(self) -> float:
        """Arc length [m] of the path's last node."""
        return float(self.pq[-1, 0])


def field_path(
    grid: ClearanceGrid,
    start: tuple[int, int],
    alpha: float,
    stride_m: float = DEFAULT_STRIDE_M,
    max_slope: float = DEFAULT_MAX_SLOPE,
    turn_weight: float = DEFAULT_TURN_WEIGHT,
    rejoin_m: float = 4.0,
) -> FieldPath | None:
    """Lowest-cost slice path over the free nodes of ``grid`` from node ``start`` (see module).

    Args:
        grid: clearance grid of the look-ahead (row 0 is the robot's p).
        start: the robot's node (i, j); ``i`` must be 0.
        alpha: lateral cost weight [1/m^2].
        stride_m: p spacing of the slices [m].
        max_slope: largest ``|dq/dp|`` of a transition.
        turn_weight: weight of the ``(dq/dp)^2 dp`` term [m].
        rejoin_m: the end node's ``q`` costs ``alpha q^2 rejoin_m`` [m].

    Returns:
        A :class:`FieldPath`, or None when the start node is not free.
    """
    free = grid.free
    i0, j0 = start
    if i0 != 0:
        raise ValueError(f"the field path starts at row 0, got row {i0}")
    if not free[i0, j0]:
        return None
    stride = max(int(round(stride_m / grid.res)), 1)
    n_q, qs, res = grid.n_q, grid.qs, grid.res
    n_k = max(int(math.ceil((grid.n_p - 1) / stride)), 1)  # transitions
    d_max = int(math.floor(max_slope * stride + 1e-9))
    djs = np.arange(-d_max, d_max + 1)
    # rows padded to a whole number of slices (the last row repeated: no less free than it),
    # columns padded with occupied nodes on both sides
    fp = np.zeros((n_k * stride + 1, n_q + 2 * d_max), bool)
    fp[: grid.n_p, d_max:d_max + n_q] = free
    fp[grid.n_p:, d_max:d_max + n_q] = free[-1]
    starts = np.arange(n_k) * stride
    # valid[k, d, j]: the segment ending at node j of slice k + 1, from node j - djs[d] of slice
    # k, is free (one node per row, nearest in q)
    valid = np.ones((n_k, djs.size, n_q), bool)
    jj = np.arange(n_q)
    for d, dj in enumerate(djs):
        for t in range(stride + 1):
            off = int(round(dj * (t - stride) / stride))  # q offset of row t from the end node
            valid[:, d] &= fp[starts + t][:, d_max + off + jj]
    dp = stride * res
    q1 = qs[None, :]
    q0 = q1 - djs[:, None] * res
    step = np.hypot(dp, djs * res)[:, None] * (1.0 + alpha * (q0 * q0 + q0 * q1 + q1 * q1) / 3.0)
    step = step + turn_weight * (djs[:, None] * res / dp) ** 2 * dp
    src = jj[None, :] - djs[:, None]  # (D, n_q) start node of each transition
    inside = (src >= 0) & (src < n_q)
    src = np.clip(src, 0, n_q - 1)
    cost = np.full(n_q, np.inf)
    cost[j0] = 0.0
    back: list[np.ndarray] = []  # per transition: (n_q,) predecessor node of each node
    last_k = 0
    cols = np.arange(n_q)
    for k in range(n_k):
        new = np.where(valid[k] & inside, cost[src] + step, np.inf)
        best_d = np.argmin(new, axis=0)
        new_cost = new[best_d, cols]
        if not np.any(np.isfinite(new_cost)):
            break
        back.append(src[best_d, cols])
        cost = new_cost
        last_k = k + 1
    end_cost = cost + alpha * qs * qs * rejoin_m
    j_end = int(np.argmin(end_cost))
    chain = [j_end]
    for pred in reversed(back):
        chain.append(int(pred[chain[-1]]))
    js = np.asarray(chain[::-1])
    ps = np.minimum(grid.ps[0] + np.arange(last_k + 1) * dp, grid.ps[-1])
    pq = np.stack([ps, qs[js]], axis=1)
    return FieldPath(pq, float(end_cost[j_end]), last_k == n_k)


def q_at(path: FieldPath, p: float) -> float:
    """The field path's ``q`` [m] at arc length ``p`` [m] (clamped to its ends)."""
    return float(np.interp(p, path.pq[:, 0], path.pq[:, 1]))


@dataclass(frozen=True)
class FieldChoice:
    """The homotopy class chosen over the look-ahead (:func:`choose_class`).

    Attributes:
        path: the field path of the class.
        sides: side (+1 left, -1 right) of every cluster the path spans, by cluster label.
        kept: the committed class was kept against a cheaper one (hysteresis).
        switched: a committed class existed and was given up (infeasible, or costlier by more
            than the hysteresis).
    """

    path: FieldPath
    sides: dict[int, int]
    kept: bool
    switched: bool


def choose_class(
    grid: ClearanceGrid,
    clusters: list[Cluster],
    committed: dict[int, int],
    start: tuple[int, int],
    alpha: float,
    hysteresis: float,
    rejoin_m: float = 4.0,
) -> FieldChoice | None:
    """The class to plan in: the committed one unless it is worse (see below), else the best.

    Both are field paths over the whole look-ahead ``grid``: the best over every class, and the
    best in the committed class (the grid closed on the other side of each committed cluster).
    The committed class is kept unless it reaches less far than the best (it became
    infeasible), or its cost exceeds ``(1 + hysteresis)`` times the best's: a class is given up
    only for a clearly cheaper one, so the robot does not dither between two near-equal ones.
    None when no field path leaves the start.
    """
    best = field_path(grid, start, alpha, rejoin_m=rejoin_m)
    if best is None:
        return None
    best_sides = path_sides(best.pq, clusters)
    if not committed or not conflicts(best_sides, committed):
        return FieldChoice(best, best_sides, False, False)
    com = field_path(constrain(grid, clusters, committed), start, alpha, rejoin_m=rejoin_m)
    if com is not None and com.p_end >= best.p_end - 1e-9 \
            and com.cost <= (1.0 + hysteresis) * best.cost:
        return FieldChoice(com, path_sides(com.pq, clusters), True, False)
    return FieldChoice(best, best_sides, False, True)
