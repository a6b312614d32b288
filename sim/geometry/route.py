"""The taught route: waypoints with rounded corners, resampled at a fixed arc-length spacing.

All coordinates are world-frame metres; arc length ``s`` runs from 0 at the first waypoint;
the lateral offset ``q`` is positive to the left of the direction of travel.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import numpy as np

_DISTANCE_CHUNK = 1 << 20  # entries of one points x segments table (distance_to)


class RouteSpec(Protocol):
    """What a route is built from (:class:`sim.config.RouteConfig` is one)."""

    @property
    def waypoints(self) -> Sequence[Sequence[float]]:
        """Waypoints (N >= 2) in world xy [m]."""

    @property
    def spacing_m(self) -> float:
        """Resampling step [m]."""

    @property
    def smoothing_radius_m(self) -> float:
        """Corner rounding radius [m]."""


class RouteError(ValueError):
    """A route or a placement on it is invalid (e.g. ``s`` beyond the route's end)."""


def _fillet_polyline(wp: np.ndarray, radius: float, step: float) -> np.ndarray:
    """Replace each interior corner of ``wp`` (N,2) by a circular arc; return a dense (M,2)."""
    out = [wp[0]]
    for i in range(1, len(wp) - 1):
        a, b, c = wp[i - 1], wp[i], wp[i + 1]
        d1, d2 = b - a, c - b
        l1, l2 = np.linalg.norm(d1), np.linalg.norm(d2)
        u1, u2 = d1 / l1, d2 / l2
        turn = np.arctan2(u1[0] * u2[1] - u1[1] * u2[0], float(u1 @ u2))
        if radius <= 0 or abs(turn) < 1e-6:
            out.append(b)
            continue
        # tangent length for radius r is r*tan(|turn|/2); keep it within half of each segment
        t = min(radius * np.tan(abs(turn) / 2), 0.5 * l1, 0.5 * l2)
        r = t / np.tan(abs(turn) / 2)
        p1 = b - u1 * t
        left = np.array([-u1[1], u1[0]]) * np.sign(turn)
        centre = p1 + left * r
        a0 = np.arctan2(p1[1] - centre[1], p1[0] - centre[0])
        n = max(2, int(np.ceil(abs(turn) * r / step)) + 1)
        ang = a0 + np.sign(turn) * np.linspace(0.0, abs(turn), n)
        out.extend(np.stack([centre[0] + r * np.cos(ang), centre[1] + r * np.sin(ang)], 1))
    out.append(wp[-1])
    return np.asarray(out, dtype=np.float64)


class Route:
    """Smoothed, uniformly resampled route.

    Attributes: ``xy`` (N,2) float64 world [m]; ``s`` (N,) arc length [m]; ``yaw`` (N,) heading
    [rad], unwrapped; ``length`` [m].
    """

    def __init__(self, waypoints: np.ndarray, spacing_m: float = 0.25, radius_m: float = 3.0):
        wp = np.asarray(waypoints, dtype=np.float64)
        if wp.ndim != 2 or wp.shape[1] != 2 or len(wp) < 2:
            raise RouteError(f"waypoints must be (N>=2, 2), got shape {wp.shape}")
        if not np.all(np.isfinite(wp)):
            raise RouteError("waypoints contain NaN or inf")
        if np.any(np.linalg.norm(np.diff(wp, axis=0), axis=1) < 1e-6):
            raise RouteError("repeated consecutive waypoint")
        if spacing_m <= 0:
            raise RouteError(f"spacing_m must be > 0, got {spacing_m}")
        dense = _fillet_polyline(wp, radius_m, min(spacing_m, 0.1))
        seg = np.linalg.norm(np.diff(dense, axis=0), axis=1)
        keep = np.concatenate([[True], seg > 1e-9])
        dense = dense[keep]
        s_dense = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(dense, axis=0), axis=1))])
        self.length = float(s_dense[-1])
        n = max(2, int(np.ceil(self.length / spacing_m)) + 1)
        self.s = np.linspace(0.0, self.length, n)
        self.xy = np.stack(
            [np.interp(self.s, s_dense, dense[:, 0]), np.interp(self.s, s_dense, dense[:, 1])], 1
        )
        d = np.gradient(self.xy, self.s, axis=0)
        self.yaw = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
        self._s_dense, self._dense = s_dense, dense
        self.waypoints = wp

    @classmethod
    def from_config(cls, cfg: RouteSpec) -> Route:
        """Build from a :class:`~sim.config.RouteConfig` (or any :class:`RouteSpec`)."""
        return cls(np.asarray(cfg.waypoints), cfg.spacing_m, cfg.smoothing_radius_m)

    def _check_s(self, s: np.ndarray) -> None:
        if not np.all(np.isfinite(s)):
            raise RouteError("arc length s is NaN or inf")
        if np.any(s < -1e-9) or np.any(s > self.length + 1e-9):
            raise RouteError(f"arc length s outside [0, {self.length:.2f}] m: {np.ravel(s)[:3]}")

    def heading_at(self, s: float | np.ndarray) -> float | np.ndarray:
        """Route heading [rad] at arc length ``s`` [m] (scalar or (n,))."""
        sa = np.asarray(s, dtype=np.float64)
        self._check_s(sa)
        out = np.interp(sa, self.s, self.yaw)
        return float(out) if out.ndim == 0 else out

    def point_at(self, s: float | np.ndarray, q: float | np.ndarray = 0.0) -> np.ndarray:
        """World xy [m] at arc length ``s`` and lateral offset ``q`` (left positive).

        Scalars give a (2,) array, (n,) inputs give (n, 2).
        """
        sa = np.asarray(s, dtype=np.float64)
        self._check_s(sa)
        qa = np.asarray(q, dtype=np.float64)
        x = np.interp(sa, self._s_dense, self._dense[:, 0])
        y = np.interp(sa, self._s_dense, self._dense[:, 1])
        yaw = np.interp(sa, self.s, self.yaw)
        return np.stack([x - qa * np.sin(yaw), y + qa * np.cos(yaw)], axis=-1)

    def project(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nearest route sample for world points ``xy`` (n,2): (s (n,), distance (n,)) [m]."""
        p = np.atleast_2d(np.asarray(xy, dtype=np.float64))
        d2 = ((p[:, None, :] - self.xy[None, :, :]) ** 2).sum(-1)
        i = np.argmin(d2, axis=1)
        return self.s[i], np.sqrt(d2[np.arange(len(p)), i])

    def distance_to(self, xy: np.ndarray) -> np.ndarray:
        """Distance [m] from world points ``xy`` (n,2) to the route polyline (n,)."""
        p = np.atleast_2d(np.asarray(xy, dtype=np.float64))
        a, b = self.xy[:-1], self.xy[1:]
        ab = b - a
        ab2 = np.maximum((ab**2).sum(-1), 1e-12)
        # points x segments tables in chunks of ~1M entries: a long route's world (thousands
        # of trees x thousands of segments) would otherwise take GBs; rows are independent,
        # so the chunking changes no value
        step = max(1, _DISTANCE_CHUNK // max(1, len(a)))
        out = np.empty(len(p))
        for i in range(0, len(p), step):
            q = p[i:i + step]
            t = np.clip(((q[:, None, :] - a[None]) * ab[None]).sum(-1) / ab2, 0.0, 1.0)
            closest = a[None] + t[..., None] * ab[None]
            out[i:i + step] = np.sqrt(((q[:, None, :] - closest) ** 2).sum(-1)).min(axis=1)
        return out
