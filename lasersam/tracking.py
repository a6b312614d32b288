"""Tracks of changed instances across frames, in the world frame.

Each frame's changed instances (:func:`instances_from_points`: the 8-connected clusters of
the changed points on a ``cell_m`` grid, or a detector's own instances) are associated with
the tracks by :func:`scipy.optimize.linear_sum_assignment` on the distance between each
instance's centroid and each track's predicted one (pairs farther than ``gate_m`` are not
associated). A track's state is a constant-velocity Kalman filter (:class:`filterpy.kalman.
KalmanFilter`, state ``[x, vx, y, vy]``, white-noise acceleration ``accel_std_mps2``,
measurement noise ``meas_std_m``).

Life of a track: a new instance starts a **tentative** track; ``confirm_hits`` hits confirm it.
A tentative track that misses a frame is dropped (seen once: spurious). A track whose
instance's size jumps (its extent changes by more than ``max_size_ratio`` between two hits, or
the instance lies more than ``gate_m`` from the prediction) counts one inconsistency;
``max_inconsistent`` in a row drop it as spurious. An instance whose size jumps does not move
the filter (its centroid is another object's, or a mask merged over two: the filter's velocity
would take the jump for motion, and the track would then ride along a row of cones); it becomes
the size the next instance is compared with. A confirmed track that is not seen (its
object left the view, or hides behind another) is kept, predicted on, until ``ttl_s`` after its
last hit (``moved_ttl_s`` for one that has moved: a walker who stood beside the vehicle and
left the view may still be there).

A track has **moved** once, in ``moved_hits`` hits in a row, its centroid has been ``moved_m``
(and at least its extent) away from where it was first seen at ``min_speed_mps`` or more, and
where it was first seen is vacated: no instance of the frame has a point within the first
instance's radius plus ``vacated_margin_m`` of its first centroid, and, when the caller can
tell (``update``'s ``seen_empty``: e.g. the live rays passed through that place), the place is
seen empty (a place out of view, or not looked through, is not vacated). A static object's centroid
drifts while more of it comes into view, but by less than its own size; and an object that
stands where it stood has not moved, whatever track its neighbour's instance was taken for.
``heading`` is its last velocity direction at ``min_speed_mps`` or more: a walker who stops
keeps it.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter
from scipy import sparse
from scipy.optimize import linear_sum_assignment
from scipy.sparse import csgraph

_NEIGHBOURS = np.array([(i, j) for i in (-1, 0, 1) for j in (-1, 0, 1)], np.int64)
_KEY = np.int64(1 << 31)  # cell (i, j) -> one int64 key
_H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])


def _keys(cells: np.ndarray) -> np.ndarray:
    """``(M,)`` int64 keys of ``(M, 2)`` int64 cells."""
    return (cells[:, 0] + (_KEY >> 1)) * _KEY + (cells[:, 1] + (_KEY >> 1))


def cluster_points(points_xy: np.ndarray, cell_m: float) -> list[np.ndarray]:
    """Index arrays of the 8-connected clusters of ``points_xy`` (M, 2) on a ``cell_m`` grid."""
    pts = np.asarray(points_xy, np.float64).reshape(-1, 2)
    if not len(pts):
        return []
    cells, inverse = np.unique(np.floor(pts / cell_m).astype(np.int64), axis=0,
                               return_inverse=True)
    keys = _keys(cells)  # sorted, since the cells are (lexicographic order = key order)
    rows, cols = [], []
    for off in _NEIGHBOURS:
        nb = _keys(cells + off)
        j = np.minimum(np.searchsorted(keys, nb), len(keys) - 1)
        hit = keys[j] == nb
        rows.append(np.flatnonzero(hit))
        cols.append(j[hit])
    r, c = np.concatenate(rows), np.concatenate(cols)
    graph = sparse.coo_matrix((np.ones(len(r), bool), (r, c)), shape=(len(cells),) * 2)
    n, lab_cell = csgraph.connected_components(graph, directed=False)
    lab = lab_cell[inverse.reshape(-1)]
    order = np.argsort(lab, kind="stable")
    bounds = np.searchsorted(lab[order], np.arange(n + 1))
    return [order[bounds[k]:bounds[k + 1]] for k in range(n)]


def instances_from_points(points_xy: np.ndarray, cell_m: float = 0.25, min_points: int = 10,
                          max_extent_m: float = 2.5) -> list[np.ndarray]:
    """The frame's instances, each its (P, 2) points [m].

    The clusters (:func:`cluster_points`) of ``min_points`` or more points and at most
    ``max_extent_m`` across (bounding-box diagonal).
    """
    pts = np.asarray(points_xy, np.float64).reshape(-1, 2)
    out = []
    for idx in cluster_points(pts, cell_m):
        c = pts[idx]
        if len(idx) >= min_points and float(np.hypot(*np.ptp(c, axis=0))) <= max_extent_m:
            out.append(c)
    return out


@dataclass(frozen=True)
class TrackerConfig:
    """The tracker's settings (see the module)."""

    gate_m: float = 1.0
    confirm_hits: int = 2
    ttl_s: float = 2.0
    max_size_ratio: float = 3.0
    max_inconsistent: int = 3
    accel_std_mps2: float = 2.0
    meas_std_m: float = 0.1
    init_speed_std_mps: float = 1.5
    min_speed_mps: float = 0.3
    moved_m: float = 1.0
    moved_ttl_s: float = 8.0
    moved_hits: int = 2
    vacated_margin_m: float = 0.25

    def __post_init__(self) -> None:
        for name in ("gate_m", "ttl_s", "moved_ttl_s", "max_size_ratio", "accel_std_mps2",
                     "meas_std_m", "init_speed_std_mps", "moved_m"):
            val = getattr(self, name)
            if not (math.isfinite(val) and val > 0):
                raise ValueError(f"tracker {name} must be a finite positive number, got {val}")
        if self.confirm_hits < 1 or self.max_inconsistent < 1 or self.moved_hits < 1:
            raise ValueError("tracker confirm_hits, max_inconsistent and moved_hits must be >= 1")
        if not (math.isfinite(self.vacated_margin_m) and self.vacated_margin_m >= 0):
            raise ValueError("tracker vacated_margin_m must be a finite number >= 0, got "
                             f"{self.vacated_margin_m}")


@dataclass(eq=False)
class Track:
    """One tracked instance, world frame.

    Attributes:
        id: unique within the tracker, from 1.
        centroid: (2,) the filter's position at ``t`` [m]; velocity: (2,) [m/s].
        extent: the newest instance's bounding-box diagonal [m]; radius_m: its largest
            distance from its centroid [m]; points: its (P, 2) points [m].
        first_t, last_t, t: first hit, last hit and the filter's time [s]; age: ``t - first_t``.
        hits, misses: frames associated / not since the last hit (misses reset on a hit).
        confirmed: ``confirm_hits`` reached; moved: see the module; heading: (2,) unit
            vector of the last velocity at ``min_speed_mps`` or more (zeros: none yet).
        z: the newest instance's mean height [m] ((P, 3) instances; 0 for (P, 2)).
        first_radius_m: the first instance's radius [m]; first_z: its (lowest, highest)
            point height [m] ((0, 0) for (P, 2)); away_hits: hits in a row that
            found it away from a vacated first place (see the module's **moved**).
    """

    id: int
    kf: KalmanFilter
    first_xy: np.ndarray
    extent: float
    radius_m: float
    points: np.ndarray
    first_t: float
    last_t: float
    t: float
    hits: int = 1
    misses: int = 0
    inconsistent: int = 0
    confirmed: bool = False
    moved: bool = False
    heading: np.ndarray = field(default_factory=lambda: np.zeros(2))
    last_xy: np.ndarray = field(default_factory=lambda: np.zeros(2))
    z: float = 0.0
    first_radius_m: float = 0.0
    first_z: tuple[float, float] = (0.0, 0.0)
    away_hits: int = 0
    _away: bool = False  # this frame's hit was away from its first place (not yet checked)

    @property
    def centroid(self) -> np.ndarray:
        """(2,) filtered position [m] at :attr:`t`."""
        return np.array([self.kf.x[0, 0], self.kf.x[2, 0]])

    @property
    def velocity(self) -> np.ndarray:
        """(2,) filtered velocity [m/s]."""
        return np.array([self.kf.x[1, 0], self.kf.x[3, 0]])

    @property
    def speed(self) -> float:
        """|velocity| [m/s]."""
        return float(np.hypot(*self.velocity))

    @property
    def age(self) -> float:
        """Seconds since the first hit, at the filter's time."""
        return self.t - self.first_t

    def predict(self, t: float) -> np.ndarray:
        """(2,) centroid [m] at time ``t`` [s], constant velocity from the filter's state."""
        return self.centroid + self.velocity * (t - self.t)


class Tracker:
    """Associate each frame's instances with tracks and filter them (see the module)."""

    def __init__(self, config: TrackerConfig | None = None) -> None:
        self.config = config or TrackerConfig()
        self.tracks: list[Track] = []
        self.dropped_spurious = 0  # tracks dropped as spurious so far
        self.assignment: dict[int, int] = {}  # the last update's track id -> instance index
        self._ids = itertools.count(1)
        self._t: float | None = None
        self._models: dict[float, tuple[np.ndarray, np.ndarray]] = {}  # dt -> (F, Q)

    def clear(self) -> None:
        """Forget every track (ids go on counting)."""
        self.tracks.clear()
        self._t = None

    def confirmed(self) -> list[Track]:
        """The confirmed tracks."""
        return [k for k in self.tracks if k.confirmed]

    def _new(self, pts3: np.ndarray, t: float) -> Track:
        cfg = self.config
        pts = pts3[:, :2]
        c = pts.mean(axis=0)
        kf = KalmanFilter(dim_x=4, dim_z=2)
        kf.x = np.array([[c[0]], [0.0], [c[1]], [0.0]])
        kf.H = _H.copy()
        kf.R = np.eye(2) * cfg.meas_std_m ** 2
        kf.P = np.diag([cfg.meas_std_m ** 2, cfg.init_speed_std_mps ** 2] * 2)
        ext, rad = _size(pts, c)
        return Track(next(self._ids), kf, c.copy(), ext, rad, pts, t, t, t, last_xy=c.copy(),
                     z=_mean_z(pts3), first_radius_m=rad,
                     first_z=(float(pts3[:, 2].min()), float(pts3[:, 2].max()))
                     if pts3.shape[1] > 2 else (0.0, 0.0))

    def _predict(self, k: Track, t: float) -> None:
        dt = t - k.t
        if dt <= 0:
            return
        key = round(dt, 9)
        if key not in self._models:  # frames at a fixed rate: one (F, Q) per period
            F = np.array([[1.0, dt, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0],
                          [0.0, 0.0, 1.0, dt], [0.0, 0.0, 0.0, 1.0]])
            Q = Q_discrete_white_noise(dim=2, dt=dt, var=self.config.accel_std_mps2 ** 2,
                                       block_size=2)
            self._models = {**dict(list(self._models.items())[-7:]), key: (F, Q)}
        F, Q = self._models[key]
        k.kf.predict(F=F, Q=Q)
        k.t = t

    def update(self, instances: list[np.ndarray], t: float,
               seen_empty: Callable[[Track], bool] | None = None) -> list[Track]:
        """One frame's instances (each (P, 2) or (P, 3) world points [m]) seen at ``t`` [s].

        ``seen_empty(track)``: whether this frame sees the place where ``track`` was first
        seen empty (see the module's **moved**); None: the frame's instances alone tell.

        Returns the tracks (tentative ones included); :attr:`assignment` maps the id of each
        track seen in this frame to its instance's index in ``instances`` (empty ones left out
        of the count: give none).
        """
        t = float(t)
        if not math.isfinite(t):
            raise ValueError("tracker time must be finite")
        if self._t is not None and t < self._t:
            raise ValueError(f"tracker time went backwards: {t} < {self._t}")
        self._t = t
        cfg = self.config
        insts = [np.asarray(p, np.float64) for p in instances]
        insts = [p.reshape(len(p), -1) for p in insts if len(p)]
        if any(p.shape[1] not in (2, 3) for p in insts):
            raise ValueError("tracker instances must be (P, 2) or (P, 3) points")
        for k in self.tracks:
            self._predict(k, t)
        cents = np.array([p[:, :2].mean(axis=0) for p in insts]).reshape(-1, 2)
        pred = np.array([k.centroid for k in self.tracks]).reshape(-1, 2)
        cost = np.linalg.norm(cents[:, None] - pred[None], axis=2)
        rows, cols = linear_sum_assignment(np.where(cost <= cfg.gate_m, cost, 1e6))
        matched_i, matched_k, assigned = set(), set(), {}
        for i, j in zip(rows, cols, strict=True):
            if cost[i, j] <= cfg.gate_m:
                matched_i.add(int(i))
                matched_k.add(int(j))
                self._hit(self.tracks[j], insts[i], cents[i], t)
                assigned[self.tracks[j].id] = int(i)
        self._moved(insts, seen_empty)
        keep = []
        for j, k in enumerate(self.tracks):
            if j not in matched_k:
                k.misses += 1
                ttl = cfg.moved_ttl_s if k.moved else cfg.ttl_s
                if not k.confirmed or t - k.last_t > ttl + 1e-9:
                    self.dropped_spurious += int(not k.confirmed)
                    continue
            if k.inconsistent >= cfg.max_inconsistent:
                self.dropped_spurious += 1
                continue
            keep.append(k)
        new = {i: self._new(insts[i], t) for i in range(len(insts)) if i not in matched_i}
        self.tracks = keep + list(new.values())
        self.assignment = assigned | {k.id: i for i, k in new.items()}
        return self.tracks

    def _hit(self, k: Track, pts3: np.ndarray, c: np.ndarray, t: float) -> None:
        cfg = self.config
        pts, k.z = pts3[:, :2], _mean_z(pts3)
        ext, rad = _size(pts, c)
        lo, hi = sorted((max(ext, 0.05), max(k.extent, 0.05)))
        jump = hi / lo > cfg.max_size_ratio
        k.inconsistent = k.inconsistent + 1 if jump else 0
        if not jump:  # a jump's centroid is another object's (or two merged): not motion
            k.kf.update(c.reshape(2, 1))
        k.extent, k.radius_m, k.points = ext, rad, pts
        k.last_t, k.hits, k.misses, k.last_xy = t, k.hits + 1, 0, c.copy()
        k.confirmed = k.confirmed or k.hits >= cfg.confirm_hits
        k._away = False
        if k.speed >= cfg.min_speed_mps and not jump:
            k.heading = self.velocity_direction(k)
            away = float(np.hypot(*(c - k.first_xy)))
            k._away = away >= cfg.moved_m and away >= ext
        if not k._away:
            k.away_hits = 0

    def _moved(self, insts: list[np.ndarray],
               seen_empty: Callable[[Track], bool] | None) -> None:
        """Count the hits away from a vacated first place; ``moved_hits`` in a row: moved."""
        away = [k for k in self.tracks if k._away]
        if not away:
            return
        pts = np.vstack([p[:, :2] for p in insts])
        for k in away:
            k._away = False
            reach = k.first_radius_m + self.config.vacated_margin_m
            vacated = float(((pts - k.first_xy) ** 2).sum(axis=1).min()) > reach ** 2 \
                and (seen_empty is None or bool(seen_empty(k)))
            k.away_hits = k.away_hits + 1 if vacated else 0
            k.moved = k.moved or k.away_hits >= self.config.moved_hits

    @staticmethod
    def velocity_direction(k: Track) -> np.ndarray:
        """(2,) unit vector of ``k``'s velocity (zeros when it has none)."""
        s = k.speed
        return k.velocity / s if s > 0 else np.zeros(2)


def _size(pts: np.ndarray, c: np.ndarray) -> tuple[float, float]:
    """(bounding-box diagonal, largest distance from ``c``) of points (P, 2) [m]."""
    ext = float(np.hypot(*np.ptp(pts, axis=0)))
    rad = float(np.sqrt(((pts - c) ** 2).sum(axis=1).max()))
    return ext, rad


def _mean_z(pts: np.ndarray) -> float:
    """Mean height of (P, 3) points [m]; 0 for (P, 2)."""
    return float(pts[:, 2].mean()) if pts.shape[1] > 2 else 0.0
