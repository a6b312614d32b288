"""Union-find over a flat parent array, compiled (numba): the segmenters' and prompts' components.

``parent[i] == i`` marks a root. :func:`find` halves the path it walks; :func:`union` links the
larger root under the smaller, so that the smallest index of a component is its root.
"""

from __future__ import annotations

import numba


@numba.njit(cache=True, nogil=True, inline="always")
def find(parent, i):  # pragma: no cover (compiled)
    """The root of ``i`` (path halving)."""
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@numba.njit(cache=True, nogil=True, inline="always")
def union(parent, a, b):  # pragma: no cover (compiled)
    """Join the components of ``a`` and ``b`` (the larger root under the smaller)."""
    ra, rb = find(parent, a), find(parent, b)
    if ra != rb:
        parent[max(ra, rb)] = min(ra, rb)
