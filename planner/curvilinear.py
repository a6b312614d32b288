"""Curvilinear (p, q) frame of a polyline path.

``p`` [m] is arc length along the path, ``q`` [m] the signed lateral offset (left of the
direction of travel positive). The map is ``xy = c(p) + q * n(p)`` where ``c`` is the polyline
and ``n`` the unit normal, linearly blended between vertex normals (the bisectors) inside each
segment. Blending makes the frame continuous on the convex side of every vertex, and the inverse
is exact: on one segment the condition "``xy - c(u)`` is parallel to ``n(u)``" is a quadratic in
the segment parameter ``u``, solved in closed form for all candidate segments at once.
Beyond the two ends the end segments are extended straight.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from planner.errors import PlannerInputError

_DUPLICATE_TOL_M = 1e-6


def _as_points(a: np.ndarray, name: str) -> np.ndarray:
    """Validate an ``(M, 2)`` finite float array and return it as float64."""
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim == 1 and arr.shape[0] == 2:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise PlannerInputError(f"{name} must have shape (M, 2), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise PlannerInputError(f"{name} contains NaN or inf")
    return arr


def clean_path(path_xy: np.ndarray, name: str = "path_xy") -> np.ndarray:
    """Validate a path and drop consecutive repeated points.

    Args:
        path_xy: ``(N, 2)`` float, map frame [m].
        name: name used in error messages.

    Returns:
        ``(N', 2)`` float64 with no two consecutive points closer than 1 micrometre.

    Raises:
        PlannerInputError: wrong shape, NaN/inf, or fewer than 2 distinct points.
    """
    pts = _as_points(path_xy, name)
    if pts.shape[0] < 2:
        raise PlannerInputError(f"{name} needs at least 2 points, got {pts.shape[0]}")
    keep = np.ones(len(pts), dtype=bool)
    keep[1:] = np.linalg.norm(np.diff(pts, axis=0), axis=1) > _DUPLICATE_TOL_M
    pts = pts[keep]
    if pts.shape[0] < 2:
        raise PlannerInputError(f"{name} needs at least 2 distinct points (all points repeat)")
    return pts


def _rot90(v: np.ndarray) -> np.ndarray:
    """Rotate ``(..., 2)`` vectors by +90 degrees (left normal)."""
    return np.stack([-v[..., 1], v[..., 0]], axis=-1)


class CurvilinearFrame:
    """Arc-length / lateral-offset coordinates of a teach path.

    Args:
        path_xy: ``(N, 2)`` float, map frame [m], N >= 2. Consecutive repeated points are
            dropped (documented behaviour); fewer than 2 distinct points raise
            :class:`~planner.errors.PlannerInputError`.
    """

    def __init__(self, path_xy: np.ndarray) -> None:
        pts = clean_path(path_xy)
        self.points: np.ndarray = pts  # (N, 2) float64, map frame [m]
        seg = np.diff(pts, axis=0)
        self._seg_len = np.linalg.norm(seg, axis=1)  # (N-1,)
        self._seg_dir = seg / self._seg_len[:, None]  # (N-1, 2) unit tangents
        self.s: np.ndarray = np.concatenate([[0.0], np.cumsum(self._seg_len)])  # (N,) [m]
        self.length: float = float(self.s[-1])
        # vertex normals: bisector of the adjacent tangents (end vertices: own segment)
        t_prev = np.vstack([self._seg_dir[:1], self._seg_dir])
        t_next = np.vstack([self._seg_dir, self._seg_dir[-1:]])
        t_avg = t_prev + t_next
        norm = np.linalg.norm(t_avg, axis=1)
        hairpin = norm < 1e-6  # a 180 degree reversal: use the next segment's tangent
        t_avg[hairpin] = t_next[hairpin]
        norm[hairpin] = 1.0
        self._vnormal = _rot90(t_avg / norm[:, None])  # (N, 2) unit
        self._seg_normal = _rot90(self._seg_dir)  # (N-1, 2)
        # heading per vertex (interpolated for heading_at) and curvature per vertex
        self._vheading = np.unwrap(np.arctan2(t_avg[:, 1], t_avg[:, 0]))
        seg_heading = np.unwrap(np.arctan2(self._seg_dir[:, 1], self._seg_dir[:, 0]))
        kappa = np.zeros(len(pts))
        if len(pts) > 2:
            dtheta = np.diff(seg_heading)
            ds = 0.5 * (self._seg_len[:-1] + self._seg_len[1:])
            kappa[1:-1] = dtheta / ds
        self._vkappa = kappa  # (N,) [1/m]

    # -- forward map ------------------------------------------------------------------------
    def _segment_of(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Segment index and (unclipped at the path ends) parameter u for arc lengths p."""
        i = np.clip(np.searchsorted(self.s, p, side="right") - 1, 0, len(self._seg_len) - 1)
        u = (p - self.s[i]) / self._seg_len[i]
        return i, u

    def _normal(self, i: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Blended unit normal ``(M, 2)`` on segment i at parameter u (clipped to [0, 1])."""
        uc = np.clip(u, 0.0, 1.0)[:, None]
        m = (1.0 - uc) * self._vnormal[i] + uc * self._vnormal[i + 1]
        return m / np.linalg.norm(m, axis=1, keepdims=True)

    def to_xy(self, pq: np.ndarray) -> np.ndarray:
        """Map ``(M, 2)`` (p, q) [m] to ``(M, 2)`` float64 map-frame xy [m]."""
        arr = _as_points(pq, "pq")
        i, u = self._segment_of(arr[:, 0])
        c = self.points[i] + u[:, None] * (self.points[i + 1] - self.points[i])
        return c + arr[:, 1:2] * self._normal(i, u)

    def heading_at(self, p: float | np.ndarray) -> float | np.ndarray:
        """Path heading [rad] (map frame, from +x, counter-clockwise) at arc length(s) p [m]."""
        pa = np.atleast_1d(np.asarray(p, dtype=np.float64))
        i, u = self._segment_of(pa)
        uc = np.clip(u, 0.0, 1.0)
        h = (1.0 - uc) * self._vheading[i] + uc * self._vheading[i + 1]
        h = np.arctan2(np.sin(h), np.cos(h))
        return float(h[0]) if np.ndim(p) == 0 else h

    def curvature_at(self, p: float | np.ndarray) -> float | np.ndarray:
        """Path curvature [1/m] (positive turning left) at arc length(s) p [m]."""
        pa = np.atleast_1d(np.asarray(p, dtype=np.float64))
        k = np.interp(pa, self.s, self._vkappa)
        return float(k[0]) if np.ndim(p) == 0 else k

    # -- inverse map ------------------------------------------------------------------------
    def to_pq(
        self,
        xy: np.ndarray,
        p_hint: float | None = None,
        search_back_m: float = 5.0,
        search_ahead_m: float = 30.0,
    ) -> np.ndarray:
        """Project map-frame points onto the path.

        Args:
            xy: ``(M, 2)`` float, map frame [m].
            p_hint: if given, only the part of the path with p in
                ``[p_hint - search_back_m, p_hint + search_ahead_m]`` is searched, so a route
                that passes near itself projects onto the right pass. Points with no solution
                there fall back to a search over the whole path.
            search_back_m: search window behind ``p_hint`` [m].
            search_ahead_m: search window ahead of ``p_hint`` [m].

        Returns:
            ``(M, 2)`` float64 (p, q) [m]; of several solutions the one with smallest ``|q|``.
        """
        pts = _as_points(xy, "xy")
        out = np.empty_like(pts)
        if p_hint is not None:
            if not np.isfinite(p_hint):
                raise PlannerInputError("p_hint must be finite")
            lo = np.searchsorted(self.s, p_hint - search_back_m, side="right") - 1
            hi = np.searchsorted(self.s, p_hint + search_ahead_m, side="left")
            segs = np.arange(max(lo, 0), min(max(hi, lo + 1), len(self._seg_len)))
            if segs.size == 0:
                segs = np.array([len(self._seg_len) - 1 if p_hint > 0 else 0])
        else:
            segs = np.arange(len(self._seg_len))
        pq, ok = self._solve(pts, segs)
        out[ok] = pq[ok]
        if not np.all(ok):
            rest = ~ok
            pq2, ok2 = self._solve(pts[rest], np.arange(len(self._seg_len)))
            if not np.all(ok2):  # no exact solution anywhere: fall back to nearest vertex
                bad = np.flatnonzero(~ok2)
                d = np.linalg.norm(pts[rest][bad][:, None, :] - self.points[None], axis=2)
                j = np.argmin(d, axis=1)
                pq2[bad, 0] = self.s[j]
                pq2[bad, 1] = np.einsum(
                    "ij,ij->i", pts[rest][bad] - self.points[j], self._vnormal[j]
                )
            out[rest] = pq2
        return out

    def _solve(self, pts: np.ndarray, segs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Closed-form projection of ``pts`` (M, 2) onto segments ``segs``; (pq, found).

        One compiled pass (:func:`_solve_kernel`): per point and segment the float64 operations
        of the numpy expressions it replaced, in their order, so the same (p, q) bit for bit
        (the whole-array version cost ~0.3 ms per call, most of it numpy's per-call overhead
        on (1, S) arrays, and it ran several times per step).
        """
        pq = np.empty((len(pts), 2))
        found = np.empty(len(pts), np.bool_)
        _solve_kernel(np.ascontiguousarray(pts, np.float64), np.asarray(segs, np.int64),
                      self.points, self._vnormal, self.s, self._seg_len, pq, found)
        return pq, found


@numba.njit(cache=True, nogil=True, error_model="numpy")  # x / 0 is inf or nan, as numpy's
def _solve_kernel(pts, segs, points, vnormal, s, seg_len, pq, found):  # pragma: no cover
    """:meth:`CurvilinearFrame._solve` into ``pq`` (M, 2) and ``found`` (M,).

    On segment k (from vertex a to b = a + d, normals na to na + e) the quadratic
    ``qa u^2 + qb u + qc = 0`` of "xy - (a + u d) parallel to the blended normal", its two
    roots in the numerically stable form; per root, over the segments in order, the valid
    solution with the smallest ``|q|`` (the first of equals), the second root's replacing the
    first's only when strictly smaller. Dot products are summed from +0 (as ``einsum``).
    """
    n_seg = len(seg_len)
    S = len(segs)
    u1 = np.empty(S)
    u2 = np.empty(S)
    nan, inf = np.nan, np.inf
    for i in range(pts.shape[0]):
        x, y = pts[i, 0], pts[i, 1]
        for k in range(S):
            g = segs[k]
            a0, a1 = points[g, 0], points[g, 1]
            d0, d1 = points[g + 1, 0] - a0, points[g + 1, 1] - a1
            n0, n1 = vnormal[g, 0], vnormal[g, 1]
            e0, e1 = vnormal[g + 1, 0] - n0, vnormal[g + 1, 1] - n1
            r0, r1 = x - a0, y - a1
            qa = -(d0 * e1 - d1 * e0)
            qb = (r0 * e1 - r1 * e0) - (d0 * n1 - d1 * n0)
            qc = r0 * n1 - r1 * n0
            lin = abs(qa) < 1e-12 * max(abs(qb), 1e-12)
            disc = qb * qb - 4.0 * qa * qc
            sq = math.sqrt(max(disc, 0.0))
            qq = -0.5 * (qb + math.copysign(sq, qb))
            v1 = -qc / qb if lin else qq / qa
            v2 = nan if lin else qc / qq
            if disc < 0 and not lin:
                v1 = nan
            if disc < 0:
                v2 = nan
            u1[k], u2[k] = v1, v2
        best_q, best_p = inf, 0.0
        for pass_ in range(2):
            j, aq_j, q_j, uu_j = 0, inf, 0.0, 0.0
            for k in range(S):
                u = u1[k] if pass_ == 0 else u2[k]
                g = segs[k]
                lo_u = -inf if g == 0 else -1e-9
                hi_u = inf if g == n_seg - 1 else 1.0 + 1e-9
                valid = np.isfinite(u) and u >= lo_u and u <= hi_u
                uc = min(max(u if valid else 0.0, 0.0), 1.0)
                m0 = (1.0 - uc) * vnormal[g, 0] + uc * vnormal[g + 1, 0]
                m1 = (1.0 - uc) * vnormal[g, 1] + uc * vnormal[g + 1, 1]
                nm = math.sqrt(m0 * m0 + m1 * m1)
                m0, m1 = m0 / nm, m1 / nm
                uu = u if valid else 0.0
                c0 = points[g, 0] + uu * (points[g + 1, 0] - points[g, 0])
                c1 = points[g, 1] + uu * (points[g + 1, 1] - points[g, 1])
                w0, w1 = x - c0, y - c1
                q = (0.0 + w0 * m0) + w1 * m1
                f0, f1 = w0 - q * m0, w1 - q * m1
                resid = math.sqrt(f0 * f0 + f1 * f1)
                valid = valid and resid < 1e-6 + 1e-9 * abs(q)
                aq = abs(q) if valid else inf
                if k == 0 or aq < aq_j:  # argmin: the first of the smallest
                    j, aq_j, q_j, uu_j = k, aq, q, uu
            if aq_j < abs(best_q):
                best_q = q_j
                best_p = s[segs[j]] + uu_j * seg_len[segs[j]]
        pq[i, 0] = best_p
        pq[i, 1] = best_q if np.isfinite(best_q) else 0.0
        found[i] = np.isfinite(best_q)
