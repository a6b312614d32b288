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
        """Closed-form projection of ``pts`` (M, 2) onto segments ``segs``; (pq, found)."""
        n_seg = len(self._seg_len)
        a = self.points[segs]  # (S, 2)
        d = self.points[segs + 1] - a
        na = self._vnormal[segs]
        e = self._vnormal[segs + 1] - na
        r = pts[:, None, :] - a[None]  # (M, S, 2)

        def cross(x: np.ndarray, y: np.ndarray) -> np.ndarray:
            return x[..., 0] * y[..., 1] - x[..., 1] * y[..., 0]

        # cross(r - u d, na + u e) = 0  ->  A u^2 + B u + C = 0
        qa = np.broadcast_to(-cross(d, e)[None], r.shape[:2])
        qb = cross(r, e[None]) - cross(d, na)[None]
        qc = cross(r, na[None])
        with np.errstate(divide="ignore", invalid="ignore"):
            lin = np.abs(qa) < 1e-12 * np.maximum(np.abs(qb), 1e-12)
            disc = qb * qb - 4.0 * qa * qc
            sq = np.sqrt(np.maximum(disc, 0.0))
            # numerically stable roots
            qq = -0.5 * (qb + np.copysign(sq, qb))
            u1 = np.where(lin, -qc / qb, qq / qa)
            u2 = np.where(lin, np.nan, qc / qq)
            u1 = np.where((disc < 0) & ~lin, np.nan, u1)
            u2 = np.where(disc < 0, np.nan, u2)
        first = segs == 0
        last = segs == n_seg - 1
        lo_u = np.where(first, -np.inf, -1e-9)[None]
        hi_u = np.where(last, np.inf, 1.0 + 1e-9)[None]
        best_q = np.full(pts.shape[0], np.inf)
        best_p = np.zeros(pts.shape[0])
        for u in (u1, u2):
            valid = np.isfinite(u) & (u >= lo_u) & (u <= hi_u)
            uc = np.clip(np.where(valid, u, 0.0), 0.0, 1.0)
            m = (1.0 - uc)[..., None] * na[None] + uc[..., None] * self._vnormal[segs + 1][None]
            m /= np.linalg.norm(m, axis=2, keepdims=True)
            uu = np.where(valid, u, 0.0)
            c = a[None] + uu[..., None] * d[None]
            q = np.einsum("msk,msk->ms", pts[:, None, :] - c, m)
            # the root must be on the ray along +-n (not a spurious root of the squared form)
            resid = np.linalg.norm(pts[:, None, :] - c - q[..., None] * m, axis=2)
            valid &= resid < 1e-6 + 1e-9 * np.abs(q)
            aq = np.where(valid, np.abs(q), np.inf)
            j = np.argmin(aq, axis=1)
            rows = np.arange(pts.shape[0])
            better = aq[rows, j] < np.abs(best_q)
            best_q = np.where(better, q[rows, j], best_q)
            p = self.s[segs[j]] + uu[rows, j] * self._seg_len[segs[j]]
            best_p = np.where(better, p, best_p)
        found = np.isfinite(best_q)
        return np.stack([best_p, np.where(found, best_q, 0.0)], axis=1), found
