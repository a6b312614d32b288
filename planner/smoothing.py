"""Path post-processing in (p, q): greedy shortcutting and Chaikin corner cutting."""

from __future__ import annotations

import numpy as np

from planner.collision import ClearanceGrid, lateral_cost


def shortcut(grid: ClearanceGrid, pq: np.ndarray, alpha: float) -> np.ndarray:
    """Greedy, deterministic shortcutting of an ``(L, 2)`` (p, q) polyline.

    From each kept vertex, jump to the farthest later vertex whose chord is collision-free and
    no more costly (lateral cost) than the stretch of path it replaces.
    """
    n = pq.shape[0]
    if n < 3:
        return pq
    seg_cost = np.array([lateral_cost(pq[k : k + 2], alpha) for k in range(n - 1)])
    cum = np.concatenate([[0.0], np.cumsum(seg_cost)])
    out = [pq[0]]
    i = 0
    while i < n - 1:
        j = i + 1
        for k in range(n - 1, i + 1, -1):
            chord = pq[[i, k]]
            if lateral_cost(chord, alpha) <= cum[k] - cum[i] + 1e-9 and grid.polyline_free(chord):
                j = k
                break
        out.append(pq[j])
        i = j
    return np.asarray(out)


def chaikin(pq: np.ndarray, passes: int) -> np.ndarray:
    """Chaikin corner cutting of an ``(L, 2)`` polyline, end points kept."""
    out = pq
    for _ in range(passes):
        if out.shape[0] < 3:
            return out
        a, b = out[:-1], out[1:]
        mid = np.empty((2 * len(a), 2))
        mid[0::2] = 0.75 * a + 0.25 * b
        mid[1::2] = 0.25 * a + 0.75 * b
        out = np.vstack([out[:1], mid[1:-1], out[-1:]])
    return out
