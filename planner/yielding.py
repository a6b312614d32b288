"""Yield to crossing traffic: moving obstacles from perception's tracks, slow down before them.

A pedestrian walking across the path ahead is neither an obstacle to drive around (when the
robot gets there it has gone, and the detour is a false evasion) nor one to brake hard for at
the last moment (a safety stop): a driver slows early, so that it has crossed when the robot
arrives.

Tracks (:class:`MovingObstacles`): perception tracks the changed instances
(:mod:`lasersam.tracking`: ids, filtered velocities); each frame's tracks, with the frame's
obstacle points, stamped with the scan's time, come here. This module keeps, per track id
seen within ``max_age_s``, the centroids and grid cells (``cell_m``) of its last ``window_s``.
A track is **moving** when it has ``min_observations`` hits there, a speed of at least
``min_speed_mps``, and its newest instance has left the cells of its oldest one in the window
(at most ``max_overlap`` of its cells, the neighbours counted, lie there): a static object's
centroid may drift while more of it comes into view, but its points stay where they were. A
moving track **crosses** when its velocity makes at least ``crossing_deg`` with the path at the
point nearest to it; traffic along the path (towards the robot, or ahead of it) stays the
planner's, which drives around it.

**A walker who stops stays a walker.** A track that perception says has moved (``moved``) and
that is not moving now is **standing** (:meth:`MovingObstacles.standing`): it may walk on at
any moment, in the direction it was heading. :func:`standing_hazard` gives the planner and the
safety monitor a keep-out around it: a disc ``clearance_m`` wider than the track, and the strip
in front of it along its heading for ``reach_m``, as wide as the disc. The robot does not pass
close to it nor in front of where it was heading; it passes behind it or waits (a blocked plan:
the robot stops until it has walked on).

Yield (:func:`yield_speed`): for each speed of a ladder from the commanded one down to 0, the
robot drives the path ahead at that speed (reached at ``decel_mps2`` from its measured speed),
each crossing track moves on at its velocity, and the robot's disc (the footprint's
half-diagonal) must stay ``clearance_m`` plus the track's radius from the track's centre over
``horizon_s``. The command is the largest speed that keeps clear; if none does, the one whose
closest approach is largest (usually 0: a crossing pedestrian passes a waiting robot).

The points of crossing tracks (the cells their instances covered in the last
``trail_s``) are left out of what the planner avoids (it would swerve for where the pedestrian
was); the safety monitor checks the tracks' newest points, moved on to the present, instead.
**Static cells never count as trail**: a cell that the frames' obstacle points kept occupied
for at least ``static_s`` (no gap longer than ``static_gap_s``, at least ``min_observations``
frames) holds something that stays, such as a cone that a pedestrian walked past (its
points then join the pedestrian's instance); it stays static for ``static_keep_s`` after it
was last seen (the LiDAR no longer sees a low object next to the vehicle, and the obstacle
memory keeps it that long). A walking pedestrian covers a cell for a fraction of a second.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from planner.errors import PlannerInputError

_NEIGHBOURS = np.array([(i, j) for i in (-1, 0, 1) for j in (-1, 0, 1)], np.int64)
_KEY = np.int64(1 << 31)  # cell (i, j) -> one int64 key


def _keys(cells: np.ndarray) -> np.ndarray:
    """``(M,)`` int64 keys of ``(M, 2)`` int64 cells."""
    return (cells[:, 0] + (_KEY >> 1)) * _KEY + (cells[:, 1] + (_KEY >> 1))


def _dilated_keys(cells: np.ndarray) -> np.ndarray:
    """Keys of ``cells`` and of their 8 neighbours (unique)."""
    if not len(cells):
        return np.zeros(0, np.int64)
    return np.unique(_keys((cells[:, None, :] + _NEIGHBOURS[None]).reshape(-1, 2)))


@dataclass
class Track:
    """One perception track as the planner keeps it: its centroid history and newest points.

    Attributes:
        times: capture time of each hit in the window [s].
        centroids: ``(2,)`` centroid of each hit's instance, map frame [m].
        cells: the grid cells of each hit's instance.
        points: the newest instance's points (P, 2) [m].
        radius_m: the newest instance's largest distance from its centroid [m].
        velocity: perception's filtered velocity [m/s].
        id: perception's track id (0: none).
        moved: perception says it has moved (see :mod:`lasersam.tracking`).
        heading: (2,) unit vector of its last velocity while it moved (zeros: none).
    """

    times: list[float] = field(default_factory=list)
    centroids: list[np.ndarray] = field(default_factory=list)
    cells: list[np.ndarray] = field(default_factory=list)
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    radius_m: float = 0.0
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(2))
    moving: bool = False
    trail: list[tuple[float, np.ndarray]] = field(default_factory=list)  # (time, cells)
    id: int = 0
    moved: bool = False
    heading: np.ndarray = field(default_factory=lambda: np.zeros(2))

    def predict(self, t: float) -> np.ndarray:
        """Centroid [m] at time ``t`` [s], constant velocity from the last observation."""
        return self.centroids[-1] + self.velocity * (t - self.times[-1])

    @property
    def speed(self) -> float:
        """|velocity| [m/s]."""
        return float(np.hypot(*self.velocity))


class MovingObstacles:
    """Perception's tracks as moving, crossing or standing obstacles (see the module).

    Args:
        cell_m: occupancy grid [m].
        min_points: smallest instance counted.
        max_extent_m: largest instance (bounding-box diagonal) counted [m].
        window_s: moving test's window [s].
        max_age_s: a track not seen for this long is dropped [s].
        min_observations: hits in the window before a track can be moving.
        min_speed_mps: slowest moving track [m/s].
        max_overlap: most of the newest instance's cells that may lie in (or next to) the
            oldest one's for the track to be moving, in [0, 1].
        trail_s: how long the cells a moving track covered are left out of the planner's
            obstacles [s] (all its cells, from its first observation on).
        static_s: a cell occupied this long [s] is static: never trail.
        static_gap_s: longest gap [s] between two observations of a cell that is not static
            yet (longer: it starts over).
        static_keep_s: how long [s] a static cell stays static after it was last seen.
    """

    def __init__(
        self,
        cell_m: float = 0.25,
        min_points: int = 10,
        max_extent_m: float = 2.5,
        window_s: float = 1.5,
        max_age_s: float = 1.0,
        min_observations: int = 3,
        min_speed_mps: float = 0.3,
        max_overlap: float = 0.2,
        trail_s: float = 3.5,
        static_s: float = 1.0,
        static_gap_s: float = 1.0,
        static_keep_s: float = 10.5,
    ) -> None:
        for name, val in (("cell_m", cell_m), ("max_extent_m", max_extent_m),
                          ("window_s", window_s),
                          ("max_age_s", max_age_s), ("trail_s", trail_s),
                          ("static_s", static_s), ("static_gap_s", static_gap_s),
                          ("static_keep_s", static_keep_s)):
            if not (math.isfinite(val) and val > 0):
                raise PlannerInputError(f"{name} must be a finite positive number, got {val}")
        if not 0.0 <= max_overlap <= 1.0:
            raise PlannerInputError(f"max_overlap must be in [0, 1], got {max_overlap}")
        if min_observations < 2:
            raise PlannerInputError(f"min_observations must be >= 2, got {min_observations}")
        self.cell_m = float(cell_m)
        self.min_points = int(min_points)
        self.max_extent_m = float(max_extent_m)
        self.window_s = float(window_s)
        self.max_age_s = float(max_age_s)
        self.min_observations = int(min_observations)
        self.min_speed_mps = float(min_speed_mps)
        self.max_overlap = float(max_overlap)
        self.trail_s = float(trail_s)
        self.static_s = float(static_s)
        self.static_gap_s = float(static_gap_s)
        self.static_keep_s = float(static_keep_s)
        self.tracks: list[Track] = []
        self._trail: list[tuple[float, np.ndarray]] = []  # (time, cells) of moving tracks
        self._t: float | None = None
        self._reset_cells()

    def _reset_cells(self) -> None:
        # every occupied cell (sorted keys): first and last observation [s], frames seen
        self._cell_keys = np.zeros(0, np.int64)
        self._cell_first = np.zeros(0)
        self._cell_last = np.zeros(0)
        self._cell_count = np.zeros(0, np.int64)

    def clear(self) -> None:
        """Forget every track and cell."""
        self.tracks.clear()
        self._trail.clear()
        self._t = None
        self._reset_cells()

    def _static(self) -> np.ndarray:
        """(C,) bool: which of the remembered cells are static."""
        return ((self._cell_last - self._cell_first >= self.static_s - 1e-9)
                & (self._cell_count >= self.min_observations))

    def _observe_cells(self, pts: np.ndarray, t: float) -> None:
        """Update the occupancy record of every cell with this frame's points."""
        static = self._static()
        age = t - self._cell_last
        keep = (age <= self.static_gap_s) | (static & (age <= self.static_keep_s))
        keys, first = self._cell_keys[keep], self._cell_first[keep]
        last, count, static = self._cell_last[keep], self._cell_count[keep], static[keep]
        seen = np.unique(_keys(np.floor(pts / self.cell_m).astype(np.int64)))
        pos = np.minimum(np.searchsorted(keys, seen), max(len(keys) - 1, 0))
        known = (keys[pos] == seen) if len(keys) else np.zeros(len(seen), bool)
        i = pos[known]
        restart = ~static[i] & (t - last[i] > self.static_gap_s)
        first[i[restart]] = t
        count[i[restart]] = 0
        last[i] = t
        count[i] += 1
        new = seen[~known]
        keys = np.concatenate([keys, new])
        order = np.argsort(keys, kind="stable")
        self._cell_keys = keys[order]
        self._cell_first = np.concatenate([first, np.full(len(new), t)])[order]
        self._cell_last = np.concatenate([last, np.full(len(new), t)])[order]
        self._cell_count = np.concatenate([count, np.ones(len(new), np.int64)])[order]

    def static_mask(self, points_xy: np.ndarray) -> np.ndarray:
        """``(K,)`` bool: points (K, 2) [m] in (or next to) a static cell."""
        pts = np.asarray(points_xy, np.float64).reshape(-1, 2)
        static = self._cell_keys[self._static()]
        if not len(static) or not len(pts):
            return np.zeros(len(pts), bool)
        cells = np.floor(pts / self.cell_m).astype(np.int64)
        near = _keys((cells[:, None, :] + _NEIGHBOURS[None]).reshape(-1, 2))
        return np.isin(near, static).reshape(len(pts), len(_NEIGHBOURS)).any(axis=1)

    def update(self, points_xy: np.ndarray, t: float, tracks: Sequence[object] = ()) -> None:
        """One frame: its obstacle points (M, 2) [m] and perception's tracks, captured at ``t``.

        ``tracks``: perception's tracks after this frame (:class:`lasersam.tracking.Track`:
        ``id``, ``points``, ``velocity``, ``last_t``, ``radius_m``, ``moved``, ``heading``); a
        track whose ``last_t`` is ``t`` was seen in this frame. Its instance must have at least
        ``min_points`` points and be at most ``max_extent_m`` across to count here.
        """
        pts = np.asarray(points_xy, np.float64).reshape(-1, 2)
        if not np.all(np.isfinite(pts)) or not math.isfinite(t):
            raise PlannerInputError("points_xy and t must be finite")
        if self._t is not None and t < self._t:
            raise PlannerInputError(f"t went backwards: {t} < {self._t}")
        self._t = float(t)
        self._observe_cells(pts, float(t))
        alive = {int(p.id) for p in tracks}
        # a moving track that is dropped leaves its trail behind for trail_s
        # one that stood when last seen stays (unseen: out of view beside the vehicle) while
        # perception keeps its track
        gone = [k for k in self.tracks if k.id not in alive or (
            t - k.times[-1] > self.max_age_s and not (k.moved and not k.moving))]
        self._trail += [c for k in gone if k.moving for c in k.trail]
        self.tracks = [k for k in self.tracks if all(k is not g for g in gone)]
        mine = {k.id: k for k in self.tracks}
        for p in tracks:
            if abs(float(p.last_t) - t) > 1e-9:
                continue  # not seen in this frame
            c = np.asarray(p.points, np.float64).reshape(-1, 2)
            if len(c) < self.min_points or float(np.hypot(*np.ptp(c, axis=0))) > \
                    self.max_extent_m:
                continue
            k = mine.get(int(p.id))
            if k is None:
                k = mine[int(p.id)] = Track(id=int(p.id))
                self.tracks.append(k)
            self._observe(k, c, c.mean(axis=0), float(t))
            k.velocity = np.asarray(p.velocity, np.float64).reshape(2).copy()
            k.moved = bool(p.moved)
            k.heading = np.asarray(p.heading, np.float64).reshape(2).copy()
        for k in self.tracks:
            if t - k.times[-1] > self.max_age_s:  # unseen: no longer moving, if it was
                continue
            self._fit(k)
            k.trail = [(tt, c) for tt, c in k.trail if t - tt <= self.trail_s]
        self._trail = [(tt, c) for tt, c in self._trail if t - tt <= self.trail_s]

    def _observe(self, k: Track, pts: np.ndarray, cent: np.ndarray, t: float) -> None:
        k.times.append(t)
        k.centroids.append(cent)
        k.cells.append(np.unique(np.floor(pts / self.cell_m).astype(np.int64), axis=0))
        k.trail.append((t, k.cells[-1]))
        k.points = pts
        k.radius_m = float(np.sqrt(((pts - cent) ** 2).sum(axis=1).max()))
        while t - k.times[0] > self.window_s:
            k.times.pop(0)
            k.centroids.pop(0)
            k.cells.pop(0)

    def _fit(self, k: Track) -> None:
        if len(k.times) < self.min_observations or k.speed < self.min_speed_mps:
            k.moving = False
            return
        old = _dilated_keys(k.cells[0])
        new = _keys(k.cells[-1])
        k.moving = bool(np.isin(new, old).mean() <= self.max_overlap)

    def standing(self) -> list[Track]:
        """The tracks that have moved and stand now: walkers who may walk on (see the module).

        One that stood when last seen stays standing, where it stood, while perception keeps
        its track (out of the camera's view beside the vehicle, or hidden).
        """
        return [k for k in self.tracks
                if k.moved and not k.moving and float(np.hypot(*k.heading)) > 0.0]

    def moving(self) -> list[Track]:
        """The tracks that are moving now."""
        return [k for k in self.tracks if k.moving]

    def trail_mask(self, points_xy: np.ndarray) -> np.ndarray:
        """``(K,)`` bool: points (K, 2) [m] that are a moving track's trail.

        In (or next to) a cell a moving track covered, and not in (or next to) a static cell.
        """
        pts = np.asarray(points_xy, np.float64).reshape(-1, 2)
        cells = [c for _, c in self._trail] + [c for k in self.moving() for _, c in k.trail]
        if not cells or not len(pts):
            return np.zeros(len(pts), bool)
        trail = _dilated_keys(np.unique(np.vstack(cells), axis=0))
        mask = np.isin(_keys(np.floor(pts / self.cell_m).astype(np.int64)), trail)
        if mask.any():
            mask[mask] = ~self.static_mask(pts[mask])
        return mask


def crossing(track: Track, path_xy: np.ndarray, min_angle_deg: float) -> bool:
    """True if ``track`` moves across ``path_xy`` (N, 2) at ``min_angle_deg`` or more."""
    path = np.asarray(path_xy, np.float64).reshape(-1, 2)
    if len(path) < 2 or track.speed <= 0.0:
        return False
    i = int(np.argmin(((path - track.centroids[-1]) ** 2).sum(axis=1)))
    i = min(max(i, 0), len(path) - 2)
    tan = path[i + 1] - path[i]
    norm = float(np.hypot(*tan))
    if norm <= 0.0:
        return False
    cos = abs(float(tan @ track.velocity)) / (norm * track.speed)
    return cos <= math.cos(math.radians(min_angle_deg))


def yield_speed(
    path_ahead_xy: np.ndarray,
    v_cmd: float,
    v_measured: float,
    tracks: list[Track],
    t: float,
    robot_radius_m: float,
    clearance_m: float,
    decel_mps2: float,
    horizon_s: float = 5.0,
    dt_s: float = 0.1,
    levels: int = 6,
) -> float:
    """The forward speed [m/s] to drive so that crossing ``tracks`` pass clear (see the module).

    Args:
        path_ahead_xy: ``(N, 2)`` the path from the robot on, map frame [m] (N >= 1).
        v_cmd: the tracker's speed [m/s] (returned when nothing conflicts, or it is <= 0).
        v_measured: the measured forward speed [m/s].
        tracks: the crossing tracks.
        t: now [s] (tracks are predicted from their last observation to ``t + tau``).
        robot_radius_m: the robot's disc [m].
        clearance_m: kept between the robot's disc and a track's [m].
        decel_mps2: speed change per second towards each candidate speed [m/s^2].
        horizon_s: how far ahead the motion is predicted [s].
        dt_s: prediction step [s].
        levels: candidate speeds ``v_cmd * k / (levels - 1)``, k = levels-1 .. 0.
    """
    if v_cmd <= 0.0 or not tracks:
        return v_cmd
    path = np.asarray(path_ahead_xy, np.float64).reshape(-1, 2)
    seg = np.hypot(*np.diff(path, axis=0).T) if len(path) > 1 else np.zeros(0)
    s_path = np.concatenate([[0.0], np.cumsum(seg)])
    tau = np.arange(0.0, horizon_s + 1e-9, dt_s)
    centres = np.stack([k.predict(t) for k in tracks])  # (T, 2) now
    vel = np.stack([k.velocity for k in tracks])
    reach = np.array([k.radius_m for k in tracks]) + robot_radius_m + clearance_m
    traffic = centres[None] + tau[:, None, None] * vel[None]  # (S, T, 2)
    v0 = max(float(v_measured), 0.0)
    best_v, best_gap = 0.0, -math.inf
    for k in range(levels - 1, -1, -1):
        v = v_cmd * k / (levels - 1)
        # speed from v0 to v at decel_mps2, then constant: distance driven by each tau
        t_ramp = abs(v - v0) / decel_mps2
        a = math.copysign(decel_mps2, v - v0)
        ramp = np.minimum(tau, t_ramp)
        s = v0 * ramp + 0.5 * a * ramp * ramp + v * np.maximum(tau - t_ramp, 0.0)
        s = np.clip(s, 0.0, s_path[-1])
        robot = np.stack([np.interp(s, s_path, path[:, 0]), np.interp(s, s_path, path[:, 1])],
                         axis=1)
        gap = (np.hypot(*(traffic - robot[:, None]).transpose(2, 0, 1)) - reach[None]).min()
        if gap >= 0.0:
            return max(v, 0.0) if k < levels - 1 else v_cmd
        if gap > best_gap + 1e-9:
            best_v, best_gap = v, gap
    return best_v


def standing_hazard(track: Track, clearance_m: float, reach_m: float, step_m: float = 0.15
                    ) -> np.ndarray:
    """(H, 2) keep-out points [m] of a standing walker (see the module).

    A disc of radius ``track.radius_m + clearance_m`` about its newest centroid, and the strip
    as wide in front of it along ``track.heading`` for ``reach_m``, on a ``step_m`` grid.
    """
    c = track.centroids[-1]
    r = track.radius_m + clearance_m
    h = np.asarray(track.heading, np.float64)
    n = float(np.hypot(*h))
    g = np.arange(-r, r + 1e-9, step_m)
    gx, gy = np.meshgrid(g, g)
    disc = np.c_[gx.ravel(), gy.ravel()]
    disc = c + disc[np.hypot(disc[:, 0], disc[:, 1]) <= r + 1e-9]
    if n <= 0.0 or reach_m <= 0.0:
        return disc
    h = h / n
    side = np.array([-h[1], h[0]])
    a, b = np.meshgrid(np.arange(0.0, reach_m + 1e-9, step_m), g)
    strip = c + a.ravel()[:, None] * h + b.ravel()[:, None] * side
    return np.vstack([disc, strip])
