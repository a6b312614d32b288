"""OMPL solve of one (p, q) planning problem on a clearance grid (BIT*, RRT*, Informed RRT*).

Cost: ``integral (1 + alpha q^2) ds`` in (p, q), the closed form per straight motion
``L (1 + alpha (q0^2 + q0 q1 + q1^2) / 3)``: OMPL's C++ path-length objective (the ``L`` part,
which also gives BIT* its admissible heuristics) plus a Python ``OptimizationObjective`` whose
``motionCost`` is the ``alpha`` part, combined in a ``MultiOptimizationObjective``. Measured on
this machine (2 loaded cores): ~35% faster than one Python objective with a Python heuristic;
a Python ``stateCost`` integral is ~4x slower (DESIGN).

Determinism: OMPL's global seed is reset before each solve (``seed`` plus a solve counter),
and the solve ends by a counted termination condition (``refine_iterations`` after the first
exact solution, at most ``max_iterations``), not by wall time, so the same inputs give the
same plan. ``time_budget_ms`` is only enforced when ``deterministic=False``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from planner.collision import ClearanceGrid

ALGORITHMS = ("bitstar", "rrtstar", "informed_rrtstar")


def _import_ompl() -> tuple[Any, Any, Any]:
    """Import OMPL lazily, with an install hint."""
    try:
        from ompl import base as ob
        from ompl import geometric as og
        from ompl import util as ou
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("the corridor planner needs OMPL: pip install ompl") from exc
    return ob, og, ou


def _make_objective_builder(ob: Any) -> Callable[[Any, float], tuple[Any, list[Any]]]:
    """Builder of the lateral-cost objective (needs the imported ``ompl.base``).

    The objective is OMPL's C++ path length (weight 1) plus a Python term with the closed-form
    ``alpha`` part of each motion. BIT*'s heuristics then come from the C++ path length (the
    Python term keeps the default zero heuristic, still admissible), which measured ~35%
    faster than one Python objective that also implements ``motionCostHeuristic``.
    """

    class LateralTermObjective(ob.OptimizationObjective):  # type: ignore[misc, name-defined]
        """``integral alpha q^2 ds`` over straight motions in (p, q), closed form."""

        def __init__(self, si: Any, alpha: float) -> None:
            super().__init__(si)
            self.alpha = alpha

        def stateCost(self, s: Any) -> Any:  # noqa: N802 - OMPL API name
            return ob.Cost(0.0)

        def motionCost(self, s1: Any, s2: Any) -> Any:  # noqa: N802
            p0, q0, p1, q1 = s1[0], s1[1], s2[0], s2[1]
            length = math.sqrt((p1 - p0) ** 2 + (q1 - q0) ** 2)
            return ob.Cost(length * self.alpha * (q0 * q0 + q0 * q1 + q1 * q1) / 3.0)

    def build(si: Any, alpha: float) -> tuple[Any, list[Any]]:
        length = ob.PathLengthOptimizationObjective(si)
        lateral = LateralTermObjective(si, alpha)
        total = ob.MultiOptimizationObjective(si)
        total.addObjective(length, 1.0)
        total.addObjective(lateral, 1.0)
        return total, [length, lateral]  # the parts are kept alive by the caller

    return build


class OmplSolver:
    """One OMPL planner configuration; :meth:`solve` plans on a given grid.

    Args:
        algorithm: ``"bitstar"``, ``"rrtstar"`` or ``"informed_rrtstar"``.
        q_max: corridor half-width [m] (the state space bounds in q).
        alpha: lateral cost weight [1/m^2].
        seed: OMPL seed (combined with a solve counter).
        refine_iterations: planner iterations after the first exact solution.
        max_iterations: planner iteration cap.
        deterministic: end solves by iteration counts only; else also by ``time_budget_ms``.
        time_budget_ms: wall-clock cap per solve [ms] when not deterministic.
        samples_per_batch: BIT* batch size.
    """

    def __init__(
        self,
        algorithm: str,
        q_max: float,
        alpha: float,
        seed: int,
        refine_iterations: int,
        max_iterations: int,
        deterministic: bool,
        time_budget_ms: float,
        samples_per_batch: int,
    ) -> None:
        self.algorithm = algorithm
        self.q_max = float(q_max)
        self.alpha = float(alpha)
        self.seed = int(seed)
        self.refine_iterations = int(refine_iterations)
        self.max_iterations = int(max_iterations)
        self.deterministic = bool(deterministic)
        self.time_budget_ms = float(time_budget_ms)
        self.samples_per_batch = int(samples_per_batch)
        self._ob, self._og, self._ou = _import_ompl()
        self._build_objective = _make_objective_builder(self._ob)
        self._objective_parts: list[Any] = []
        self._n_solves = 0

    def solve(
        self, grid: ClearanceGrid, p0: float, q0: float, p_hi: float, q_goal: float
    ) -> np.ndarray | None:
        """Run OMPL once from (p0, q0) to (p_hi, q_goal) [m]; ``(L, 2)`` raw (p, q) path or None."""
        ob, og, ou = self._ob, self._og, self._ou
        level = ou.getLogLevel()
        ou.setLogLevel(ou.LOG_NONE)
        try:
            ou.RNG.setSeed(int(self.seed * 100_003 + self._n_solves) % (2**31 - 1) + 1)
            self._n_solves += 1
            space = ob.RealVectorStateSpace(2)
            bounds = ob.RealVectorBounds(2)
            bounds.setLow(0, p0)
            bounds.setHigh(0, p_hi)
            bounds.setLow(1, -self.q_max)
            bounds.setHigh(1, self.q_max)
            space.setBounds(bounds)
            si = ob.SpaceInformation(space)
            si.setStateValidityChecker(grid.is_state_free)
            extent = math.hypot(p_hi - p0, 2.0 * self.q_max)
            si.setStateValidityCheckingResolution(grid.res / extent)
            si.setup()
            start = space.allocState()
            start[0], start[1] = p0, q0
            goal = space.allocState()
            goal[0], goal[1] = p_hi, q_goal
            pdef = ob.ProblemDefinition(si)
            pdef.setStartAndGoalStates(start, goal, 0.5 * grid.res)
            objective, self._objective_parts = self._build_objective(si, self.alpha)
            pdef.setOptimizationObjective(objective)
            planner = {
                "bitstar": og.BITstar,
                "rrtstar": og.RRTstar,
                "informed_rrtstar": og.InformedRRTstar,
            }[self.algorithm](si)
            if self.algorithm == "bitstar":
                planner.setSamplesPerBatch(self.samples_per_batch)
            planner.setProblemDefinition(pdef)
            planner.setup()

            count = [0, -1]  # iterations, iteration of the first exact solution
            t_end = time.perf_counter() + 1e-3 * self.time_budget_ms
            refine, cap, wall = self.refine_iterations, self.max_iterations, not self.deterministic

            # BIT* publishes its solution only when solve() returns: ask the planner
            best_cost = getattr(planner, "bestCost", None)

            def solved() -> bool:
                if best_cost is not None:
                    return math.isfinite(best_cost().value())
                return pdef.hasExactSolution()

            def terminate() -> bool:
                count[0] += 1
                if count[1] < 0 and solved():
                    count[1] = count[0]
                if count[1] >= 0 and count[0] - count[1] >= refine:
                    return True
                return count[0] >= cap or (wall and time.perf_counter() > t_end)

            planner.solve(ob.PlannerTerminationCondition(terminate))
            if not pdef.hasExactSolution():
                return None
            path = pdef.getSolutionPath()
            pq = np.array(
                [[path.getState(k)[0], path.getState(k)[1]] for k in range(path.getStateCount())]
            )
        finally:
            ou.setLogLevel(level)
        pq[0] = (p0, q0)
        pq[-1] = (p_hi, q_goal)
        return pq
