"""Corridor-constrained sampling planner in curvilinear (p, q) coordinates (vtr3 CBIT style).

One replan, in order (the cheap answers first, OMPL only when a detour is needed and exists):

1. Project the robot onto the teach path; ``|q| > q_max + outside_tol_m`` raises
   :class:`~planner.errors.OutsideCorridorError`, a smaller excess is clamped into the corridor.
2. Build a :class:`~planner.collision.ClearanceGrid` over the look-ahead
   ``[p0, p0 + lookahead_m]`` (the window ``[p0, p0 + window_m]`` is its first rows).
   Near the robot (within margin + one cell) only the bare footprint counts, so a tracking
   error into the safety margin does not freeze the robot; inside the bare footprint's
   radius of an obstacle the result is "blocked" with ``stop_p = p0`` (stop now). A robot
   already inside an obstacle's margin may leave it: within one footprint radius every node
   at least as clear as the robot's own is free too (no island of a bubble around it).
3. "free": if the smooth rejoin curve from the robot back to ``q = 0`` (then the teach path)
   is collision-free over the window, and over the look-ahead too or the look-ahead has no
   passage to its end (a wall beyond the window: stop there when the window reaches it).
4. "blocked": if no free node of the robot's 4-connected free region reaches the window's end
   (``scipy.ndimage.label``), no path exists inside the corridor. The plan is a straight stop
   path to ``stop_p``, ``stop_buffer_m`` before the first blocked node ahead; no planning time.
5. Reuse: the previous avoidance path, trimmed ahead of the robot (far enough to rejoin it
   smoothly from the robot's actual pose) and extended to the new goal, is kept if it is
   still collision-free and keeps the committed sides.
6. Otherwise the field pass (:mod:`planner.field`) picks the side of every obstacle cluster
   of the look-ahead together (a DP over p-slices), held to the committed class with
   hysteresis; OMPL (BIT* by default; RRT* and Informed RRT* selectable, see
   :mod:`planner.ompl_solver`) plans from the robot to the goal at the window's end on
   the field path's ``q`` (else the reachable free ``q`` nearest to 0), on the window grid
   closed to every other class.

Detour commitment (:mod:`planner.homotopy`): every plan's side of each obstacle cluster of
the look-ahead is remembered; the class is kept unless another is cheaper by more than
``homotopy_hysteresis`` (a fraction of the cost), or the committed one has no passage any more.

The raw OMPL path is shortcut (a chord replaces a stretch when free and no more costly), then
smoothed by Chaikin corner cutting in (p, q), re-checked on the grid
(falling back to fewer smoothing passes, then the raw path), mapped to the map frame and
spliced into the teach path after the window.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from planner.collision import ClearanceGrid, Footprint, densify, lateral_cost, resample
from planner.curvilinear import CurvilinearFrame
from planner.errors import OutsideCorridorError, PlannerInputError
from planner.field import FieldChoice, choose_class, q_at
from planner.homotopy import (
    DetourCommitment,
    conflicts,
    constrain,
    obstacle_clusters,
    path_sides,
)
from planner.ompl_solver import ALGORITHMS, OmplSolver
from planner.plan_result import PlanResult, Status
from planner.smoothing import chaikin, shortcut

ESCAPE_TOL_M = 1e-6  # leaving the margin: nodes at the robot's clearance minus this are free
LEAD_M = 1.0  # a detour leaves the robot straight along its heading for this long [m]
MAX_START_SLOPE = 0.5  # |dq/dp| of the robot's heading used for a plan's start, at most


def _wrap(a: float) -> float:
    """Angle wrapped to [-pi, pi) [rad]."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class CorridorPlanner:
    """Replan a collision-free path inside the corridor of a teach path.

    Args:
        frame: curvilinear frame of the teach path (or the ``(N, 2)`` teach path itself).
        q_max: corridor half-width [m]; the robot centre stays within ``|q| <= q_max``.
        window_m: planning window length ahead of the robot [m].
        alpha: lateral cost weight [1/m^2].
        algorithm: ``"bitstar"``, ``"rrtstar"`` or ``"informed_rrtstar"``.
        footprint: vehicle footprint and margin (sets the obstacle inflation).
        resolution_m: clearance grid spacing [m].
        stop_buffer_m: stop this far before the first blocked grid node [m].
        rejoin_m: minimum length [m] of the smooth rejoin onto ``q = 0``.
        outside_tol_m: a robot up to this far outside ``q_max`` is clamped; farther raises.
        seed: OMPL seed (combined with a solve counter).
        refine_iterations: planner iterations after the first exact solution.
        max_iterations: planner iteration cap.
        deterministic: end solves by iteration counts only (default); else also by
            ``time_budget_ms``.
        time_budget_ms: wall-clock cap per solve [ms] when not deterministic.
        splice_step_m: spacing of the output path points [m].
        samples_per_batch: BIT* batch size.
        homotopy_hysteresis: keep a committed detour side unless the other is cheaper by more
            than this fraction of the cost (0: no commitment).
        lookahead_m: length [m] of the field pass (at least ``window_m``).
    """

    def __init__(
        self,
        frame: CurvilinearFrame | np.ndarray,
        q_max: float = 2.5,
        window_m: float = 14.0,
        alpha: float = 0.3,
        algorithm: str = "bitstar",
        footprint: Footprint | None = None,
        resolution_m: float = 0.1,
        stop_buffer_m: float = 0.5,
        rejoin_m: float = 4.0,
        outside_tol_m: float = 0.5,
        seed: int = 0,
        refine_iterations: int = 50,
        max_iterations: int = 3000,
        deterministic: bool = True,
        time_budget_ms: float = 50.0,
        splice_step_m: float = 0.25,
        samples_per_batch: int = 50,
        homotopy_hysteresis: float = 0.15,
        lookahead_m: float = 30.0,
    ) -> None:
        if algorithm not in ALGORITHMS:
            raise PlannerInputError(f"algorithm must be one of {ALGORITHMS}, got {algorithm!r}")
        for name, val in (("q_max", q_max), ("window_m", window_m), ("resolution_m", resolution_m)):
            if not (math.isfinite(val) and val > 0):
                raise PlannerInputError(f"{name} must be a finite positive number, got {val}")
        if not isinstance(frame, CurvilinearFrame):
            frame = CurvilinearFrame(np.asarray(frame))  # a teach path (N, 2) is accepted too
        self.frame = frame
        self.q_max = float(q_max)
        self.window_m = float(window_m)
        self.lookahead_m = max(float(lookahead_m), self.window_m)
        self.alpha = float(alpha)
        self.algorithm = algorithm
        self.footprint = footprint or Footprint()
        self.resolution_m = float(resolution_m)
        self.stop_buffer_m = float(stop_buffer_m)
        self.rejoin_m = float(rejoin_m)
        self.outside_tol_m = float(outside_tol_m)
        self.seed = int(seed)
        self.refine_iterations = int(refine_iterations)
        self.max_iterations = int(max_iterations)
        self.deterministic = bool(deterministic)
        self.time_budget_ms = float(time_budget_ms)
        self.splice_step_m = float(splice_step_m)
        self.samples_per_batch = int(samples_per_batch)
        self._solver = OmplSolver(
            algorithm, self.q_max, self.alpha, self.seed, self.refine_iterations,
            self.max_iterations, self.deterministic, self.time_budget_ms, self.samples_per_batch,
        )
        self.commitment = DetourCommitment(homotopy_hysteresis)
        self._last_p: float | None = None
        self._prev_pq: np.ndarray | None = None
        self.last_grid: ClearanceGrid | None = None

    def reset(self) -> None:
        """Forget the previous solution, the committed sides and the projection hint."""
        self._last_p = None
        self._prev_pq = None
        self.commitment.clear()

    # -- main entry -------------------------------------------------------------------------
    def plan(
        self,
        robot_xy_yaw: tuple[float, float, float],
        obstacles_xy: np.ndarray,
        t: float = 0.0,
    ) -> PlanResult:
        """Replan from the robot pose.

        Args:
            robot_xy_yaw: ``(x [m], y [m], yaw [rad])``, map frame.
            obstacles_xy: ``(K, 2)`` float obstacle points, map frame [m] (K may be 0).
            t: time stamp [s] (informational).

        Returns:
            A :class:`PlanResult`.

        Raises:
            PlannerInputError: non-finite pose or obstacles, wrong shapes.
            OutsideCorridorError: the robot is farther than ``q_max + outside_tol_m`` from the
                teach path.
        """
        t_start = time.perf_counter()
        pose = np.asarray(robot_xy_yaw, dtype=np.float64).ravel()
        if pose.shape != (3,) or not np.all(np.isfinite(pose)):
            raise PlannerInputError(f"robot_xy_yaw must be 3 finite numbers, got {robot_xy_yaw}")
        obs = np.asarray(obstacles_xy, dtype=np.float64)
        if obs.size == 0:
            obs = np.zeros((0, 2))
        if obs.ndim != 2 or obs.shape[1] != 2:
            raise PlannerInputError(f"obstacles_xy must have shape (K, 2), got {obs.shape}")
        if not np.all(np.isfinite(obs)):
            raise PlannerInputError("obstacles_xy contains NaN or inf")

        p0, q0 = self.frame.to_pq(pose[None, :2], p_hint=self._last_p)[0]
        if abs(q0) > self.q_max + self.outside_tol_m:
            raise OutsideCorridorError(
                f"robot is {abs(q0):.2f} m from the teach path, corridor half-width is "
                f"{self.q_max:.2f} m (+{self.outside_tol_m:.2f} m tolerance)"
            )
        self._last_p = float(p0)
        p0 = float(min(max(p0, 0.0), self.frame.length))
        inner = self.q_max - 0.5 * self.resolution_m
        q0 = float(np.clip(q0, -inner, inner))
        p_hi = max(min(p0 + self.window_m, self.frame.length), p0 + 2.0 * self.resolution_m)
        p_far = max(min(p0 + self.lookahead_m, self.frame.length), p_hi)
        field = ClearanceGrid(
            self.frame, p0, p_far, self.q_max, obs, self.footprint.inflation_m, self.resolution_m
        )
        # inside the margin (a tracking error) is not a collision: relax the start's neighbourhood
        field.relax_around(p0, q0, self.footprint.margin_m + field.res, self.footprint.radius_m)
        # a robot already inside an obstacle's margin (it came close while the obstacle was
        # still unseen or moving) may leave it: within one footprint radius, every node no
        # closer to the obstacles than the robot is now is free (else a margin bubble around
        # the robot can be an island, and the plan is "blocked" for good)
        c0 = float(field.clearance[field.node(p0, q0)])
        if self.footprint.radius_m < c0 <= field.inflation_m:
            field.relax_around(p0, q0, self.footprint.radius_m, c0 - ESCAPE_TOL_M)
        grid = field.crop(p_hi)  # the window
        self.last_grid = grid
        p_hi = grid.p_hi

        clusters, cluster_labels = obstacle_clusters(field)
        committed = self.commitment.sides_for(field, clusters, cluster_labels)
        choice: list[FieldChoice | None] = []  # the field pass, once it has run

        def done(
            status: Status, pq: np.ndarray, stop_p: float | None = None, **kw: Any
        ) -> PlanResult:
            sides = {} if status == "blocked" else path_sides(pq, clusters)
            if status == "avoid" and choice and choice[0] is not None:
                sides = {**choice[0].sides, **sides}  # beyond the window: the field's class
            self.commitment.update(clusters, sides)
            self._prev_pq = pq if status == "avoid" else None
            if status == "blocked":
                path_xy = self.frame.to_xy(densify(pq, self.splice_step_m))
            else:
                path_xy = self._splice(pq)
            return PlanResult(
                status=status,
                path_xy=path_xy,
                stop_p=stop_p,
                solve_ms=1e3 * (time.perf_counter() - t_start),
                cost=lateral_cost(pq, self.alpha),
                path_pq=pq,
                sides={(round(c.p, 1), round(c.q_mid, 1)): sides[c.label]
                       for c in clusters if c.label in sides},
                **kw,
            )

        # 3. free window: rejoin the teach path (unless it passes an obstacle on the other side)
        # the robot's heading relative to the teach path: plans leave the robot along it
        slope = float(np.clip(math.tan(_wrap(pose[2] - float(self.frame.heading_at(p0)))),
                              -MAX_START_SLOPE, MAX_START_SLOPE))
        rejoin = self._rejoin_curve(p0, q0, p_hi, slope)
        si, sj = grid.node(p0, q0)
        if grid.polyline_free(rejoin) and not conflicts(path_sides(rejoin, clusters), committed):
            far = self._rejoin_curve(p0, q0, field.p_hi, slope)
            if field.polyline_free(far) or not field.free[si, sj]:
                return done("free", rejoin)
            choice.append(choose_class(field, clusters, committed, (si, sj), self.alpha,
                                       self.commitment.hysteresis, self.rejoin_m))
            if choice[0] is None or not choice[0].path.reached_end:
                return done("free", rejoin)  # no way through beyond the window: stop there

        # 4. any passage? connected free region from the robot to the window end
        if not grid.free[si, sj]:
            return done("blocked", self._stop_path(p0, q0, p0), stop_p=p0)
        region = grid.region((si, sj))
        q_goal = grid.goal_q(region)
        if q_goal is None:
            stop_p = self._stop_p(grid, region, p0, sj)
            return done("blocked", self._stop_path(p0, q0, stop_p), stop_p=stop_p)

        # 5. the class over the whole look-ahead (field pass), the committed one with hysteresis
        if not choice:
            choice.append(choose_class(field, clusters, committed, (si, sj), self.alpha,
                                       self.commitment.hysteresis, self.rejoin_m))
        fc = choice[0]
        want = committed if fc is None else fc.sides
        # reuse the previous detour if it still holds (and keeps the chosen sides)
        reused = self._reuse(grid, p0, q0, p_hi, q_goal)
        if reused is not None and not conflicts(path_sides(reused, clusters), want):
            return done("avoid", reused, reused=True)

        # 6. OMPL, in the chosen class (the field's; else the committed one, window Dijkstra)
        plan_grid, kept = grid, False
        if fc is not None and fc.sides:
            cgrid = constrain(grid, clusters, fc.sides)
            cq = cgrid.goal_q_near(cgrid.region((si, sj)), q_at(fc.path, p_hi)) \
                if cgrid.free[si, sj] else None
            if cq is not None:
                plan_grid, q_goal, kept = cgrid, cq, fc.kept
        if plan_grid is grid and committed:
            plan_grid, q_goal, kept = self.commitment.class_grid(
                grid, clusters, committed, (si, sj), q_goal, self.alpha
            )
        seed = fc.path.pq if fc is not None and plan_grid is not grid else None
        pq, fallback, seeded = self._detour(plan_grid, p0, q0, p_hi, q_goal, (si, sj), slope,
                                            seed)
        if pq is None:  # cannot happen when the labelling found a region; stay safe
            stop_p = self._stop_p(grid, region, p0, sj, first_blocked_only=True)
            return done(
                "blocked", self._stop_path(p0, q0, stop_p), stop_p=stop_p, planner_called=True
            )
        return done("avoid", pq, planner_called=not seeded, fallback=fallback, kept_side=kept,
                    field_seeded=seeded)

    # -- detours ----------------------------------------------------------------------------
    def _detour(
        self,
        grid: ClearanceGrid,
        p0: float,
        q0: float,
        p_hi: float,
        q_goal: float,
        start: tuple[int, int],
        slope: float = 0.0,
        seed: np.ndarray | None = None,
    ) -> tuple[np.ndarray | None, bool, bool]:
        """Field path ``seed`` if free on ``grid``, else OMPL's (or Dijkstra's), smoothed.

        The path leaves the robot along its heading (``slope`` = dq/dp): OMPL starts at a lead
        point ``LEAD_M`` ahead on that line when the segment to it is free, so the smoothed
        path has no corner at the robot that a skid steer could not follow.

        Returns ``(pq, fallback, seeded)``: ``(L, 2)`` (p, q) [m] or None, whether the Dijkstra
        fallback gave it, and whether the field path did (no OMPL run).
        """
        d = LEAD_M / math.hypot(1.0, slope)
        lead = np.array([[p0, q0], [p0 + d, q0 + slope * d]])
        if lead[1, 0] >= p_hi - 2.0 * grid.res or not grid.polyline_free(lead):
            lead = lead[:1]
        s_p, s_q = lead[-1]
        raw = None
        if seed is not None:  # the field path from the lead point to the window's end
            mid = seed[(seed[:, 0] > s_p + 0.25) & (seed[:, 0] < p_hi - 0.25)]
            raw = np.vstack([lead[-1:], mid, [[p_hi, q_goal]]])
            raw = raw if grid.polyline_free(raw) else None
        seeded = raw is not None
        if raw is None:
            raw = self._solver.solve(grid, s_p, s_q, p_hi, q_goal)
        fallback = raw is None
        if raw is None:
            # a passage exists (the grid says so) but the sampler found none within its
            # iterations (a narrow gap): take the grid's own lowest-cost path, shortcut
            gj = int(np.argmin(np.abs(grid.qs - q_goal)))
            raw = grid.shortest_path(grid.node(s_p, s_q), (grid.n_p - 1, gj), self.alpha)
            if raw is None and lead.shape[0] > 1:
                raw = grid.shortest_path(start, (grid.n_p - 1, gj), self.alpha)
                lead = lead[:1]
            if raw is None:
                return None, True, False
        raw[0] = lead[-1]
        if not seeded:  # (the field path is optimal on its slices already)
            raw = shortcut(grid, raw, self.alpha)
        raw = np.vstack([lead[:-1], raw])
        for passes in (3, 2, 1):
            cand = chaikin(raw, passes)
            if grid.polyline_free(cand):
                return cand, fallback, seeded
        return raw, fallback, seeded

    # -- helpers ----------------------------------------------------------------------------
    def _rejoin_curve(self, p0: float, q0: float, p_hi: float, slope: float = 0.0) -> np.ndarray:
        """(p, q) polyline from the robot smoothly back to q = 0, then along it to p_hi.

        A cubic Hermite curve over ``max(rejoin_m, 3 |q0|)``: it starts at ``q0`` with the
        robot's heading (``slope`` = dq/dp) and ends at ``q = 0`` parallel to the path.
        """
        length = max(self.rejoin_m, 3.0 * abs(q0))
        n = max(int(math.ceil((p_hi - p0) / self.splice_step_m)), 1)
        ps = np.linspace(p0, p_hi, n + 1)
        s = np.clip((ps - p0) / length, 0.0, 1.0)
        qs = q0 * (1.0 - s * s * (3.0 - 2.0 * s)) + slope * length * s * (1.0 - s) ** 2
        return np.stack([ps, qs], axis=1)

    def _stop_p(
        self,
        grid: ClearanceGrid,
        region: np.ndarray,
        p0: float,
        sj: int,
        first_blocked_only: bool = False,
    ) -> float:
        """Arc length [m] to stop at: before the first blocked node ahead on the robot's q."""
        col = grid.free[:, sj]
        blocked = np.flatnonzero(~col)
        i_stop = int(blocked[0]) if blocked.size else grid.n_p - 1
        if not first_blocked_only:
            reach = np.flatnonzero(region.any(axis=1))
            i_stop = min(i_stop, int(reach.max()) + 1 if reach.size else 0)
        return float(max(p0 + i_stop * grid.res - self.stop_buffer_m, p0))

    def _stop_path(self, p0: float, q0: float, stop_p: float) -> np.ndarray:
        """Straight (p, q) path along the robot's q to the stop point (>= 2 distinct points)."""
        return np.array([[p0, q0], [max(stop_p, p0 + 0.02), q0]])

    def _reuse(
        self, grid: ClearanceGrid, p0: float, q0: float, p_hi: float, q_goal: float
    ) -> np.ndarray | None:
        """The previous detour trimmed to the robot and extended to p_hi, if still valid."""
        prev = self._prev_pq
        if prev is None or prev.shape[0] < 2:
            return None
        q_prev = float(np.interp(p0, prev[:, 0], prev[:, 1]))
        if p0 < prev[0, 0] - 0.5 or abs(q_prev - q0) > 0.5:
            return None
        # rejoin the old path from where the robot actually is, not with a sideways jump
        dq = abs(q_prev - q0)
        join_m = 0.05 if dq < 0.1 else max(1.0, 4.0 * dq)
        ahead = prev[prev[:, 0] > p0 + join_m]
        if ahead.shape[0] == 0:
            return None
        cand = np.vstack([[p0, q0], ahead])
        if cand[-1, 0] < p_hi - 1e-6:
            cand = np.vstack([cand, [p_hi, q_goal]])
        return cand if grid.polyline_free(cand) else None

    def _splice(self, pq: np.ndarray) -> np.ndarray:
        """Window (p, q) path -> map frame, followed by the teach path after the window."""
        xy = self.frame.to_xy(resample(pq, self.splice_step_m))
        p_end = float(pq[-1, 0])
        rest = self.frame.points[self.frame.s > p_end + 0.5 * self.splice_step_m]
        if rest.shape[0] and abs(pq[-1, 1]) > 1e-6:
            # the window ended off the path: rejoin after a few metres of teach path
            rest = self.frame.points[self.frame.s > p_end + self.rejoin_m]
        return np.vstack([xy, rest]) if rest.shape[0] else xy
