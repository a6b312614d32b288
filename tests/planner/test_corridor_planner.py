from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from planner.collision import Footprint, densify, lateral_cost
from planner.corridor_planner import CorridorPlanner
from planner.curvilinear import CurvilinearFrame
from planner.errors import OutsideCorridorError, PlannerInputError
from tests.planner.conftest import disc

FP = Footprint()  # circumscribed radius 1.027 m + 0.2 m margin
GRID_TOL = 0.1 * np.sqrt(2) / 2  # validity is checked at the nearest 0.1 m grid node


def min_clearance(planner: CorridorPlanner, pq: np.ndarray, obstacles: np.ndarray) -> float:
    xy = planner.frame.to_xy(densify(pq, 0.02))
    return float(cKDTree(obstacles).query(xy)[0].min())


def test_lateral_cost_closed_form() -> None:
    # straight at q=1 for 10 m with alpha 0.5: 10 * (1 + 0.5) = 15
    assert lateral_cost(np.array([[0.0, 1.0], [10.0, 1.0]]), 0.5) == pytest.approx(15.0)
    # q from 0 to 3 over p 4: L = 5, mean q^2 = (0 + 0 + 9) / 3 = 3 -> 5 * (1 + 0.5 * 3)
    assert lateral_cost(np.array([[0.0, 0.0], [4.0, 3.0]]), 0.5) == pytest.approx(12.5)


def test_free_corridor_gives_teach_path(straight_frame: CurvilinearFrame) -> None:
    pl = CorridorPlanner(straight_frame)
    res = pl.plan((5.0, 0.0, 0.0), np.zeros((0, 2)))
    assert res.status == "free" and res.stop_p is None and not res.planner_called
    np.testing.assert_allclose(res.path_xy[:, 1], 0.0, atol=1e-9)
    np.testing.assert_allclose(res.path_xy[0], [5.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(res.path_xy[-1], [40.0, 0.0], atol=1e-9)
    assert res.cost == pytest.approx(14.0, abs=1e-6)  # window 14 m at q = 0


def test_obstacle_far_off_the_corridor_is_ignored(straight_frame: CurvilinearFrame) -> None:
    res = CorridorPlanner(straight_frame).plan((5.0, 0.0, 0.0), disc((12.0, 4.0)))
    assert res.status == "free"


@pytest.mark.parametrize("algorithm", ["bitstar", "rrtstar", "informed_rrtstar"])
def test_one_obstacle_is_avoided_and_path_returns(
    straight_frame: CurvilinearFrame, algorithm: str
) -> None:
    obstacles = disc((12.0, 0.0), radius=0.2)
    pl = CorridorPlanner(straight_frame, algorithm=algorithm, seed=1)
    res = pl.plan((5.0, 0.0, 0.0), obstacles)
    assert res.status == "avoid" and res.planner_called
    # clears the inflated footprint, stays in the corridor
    assert min_clearance(pl, res.path_pq, obstacles) >= FP.inflation_m - GRID_TOL
    assert np.max(np.abs(res.path_pq[:, 1])) <= 2.5
    # passing the obstacle needs |q| >= 0.2 + 1.227 (minus grid tolerance)
    assert np.max(np.abs(res.path_pq[:, 1])) >= 0.2 + FP.inflation_m - GRID_TOL
    # back on q = 0 at the window end (p = 19), then the teach path itself
    assert res.path_pq[-1, 0] == pytest.approx(19.0, abs=0.11)
    assert res.path_pq[-1, 1] == 0.0
    after = res.path_xy[res.path_xy[:, 0] > 19.5]
    np.testing.assert_allclose(after[:, 1], 0.0, atol=1e-9)
    assert res.cost > 14.0


def test_plan_is_deterministic(straight_frame: CurvilinearFrame) -> None:
    obstacles = np.vstack([disc((10.0, -1.0)), disc((15.0, 1.2))])
    a = CorridorPlanner(straight_frame, seed=7).plan((4.0, 0.1, 0.0), obstacles)
    b = CorridorPlanner(straight_frame, seed=7).plan((4.0, 0.1, 0.0), obstacles)
    assert a.status == b.status == "avoid"
    np.testing.assert_array_equal(a.path_pq, b.path_pq)


def test_previous_solution_is_reused(straight_frame: CurvilinearFrame) -> None:
    obstacles = disc((12.0, 0.0))
    pl = CorridorPlanner(straight_frame)
    first = pl.plan((5.0, 0.0, 0.0), obstacles)
    # the robot moved 1 m along the first plan
    p1 = 6.0
    q1 = float(np.interp(p1, first.path_pq[:, 0], first.path_pq[:, 1]))
    x, y = straight_frame.to_xy(np.array([[p1, q1]]))[0]
    second = pl.plan((x, y, 0.0), obstacles)
    assert second.status == "avoid" and second.reused and not second.planner_called
    assert min_clearance(pl, second.path_pq, obstacles) >= FP.inflation_m - GRID_TOL


def test_closed_corridor_is_blocked(straight_frame: CurvilinearFrame) -> None:
    wall = np.vstack([disc((12.0, q)) for q in (-2.0, 0.0, 2.0)])
    res = CorridorPlanner(straight_frame).plan((5.0, 0.0, 0.0), wall)
    assert res.status == "blocked" and not res.planner_called
    # first blocked node on q = 0: 12 - 0.2 - 1.227 = 10.57 -> 10.6; stop 0.5 m before
    assert res.stop_p == pytest.approx(10.1, abs=0.11)
    np.testing.assert_allclose(res.path_xy[-1], [res.stop_p, 0.0], atol=1e-9)
    assert res.path_xy[-1, 0] <= 12.0 - 0.2 - FP.radius_m


def test_robot_inside_inflated_obstacle_stops_now(straight_frame: CurvilinearFrame) -> None:
    res = CorridorPlanner(straight_frame).plan((5.0, 0.0, 0.0), disc((6.0, 0.0)))
    assert res.status == "blocked" and res.stop_p == pytest.approx(5.0)


def test_bad_input(straight_frame: CurvilinearFrame) -> None:
    pl = CorridorPlanner(straight_frame)
    with pytest.raises(PlannerInputError, match="NaN"):
        pl.plan((5.0, 0.0, 0.0), np.array([[8.0, np.nan]]))
    with pytest.raises(PlannerInputError, match="shape"):
        pl.plan((5.0, 0.0, 0.0), np.zeros((3, 3)))
    with pytest.raises(PlannerInputError, match="finite"):
        pl.plan((np.nan, 0.0, 0.0), np.zeros((0, 2)))
    with pytest.raises(OutsideCorridorError, match="corridor"):
        pl.plan((5.0, 3.5, 0.0), np.zeros((0, 2)))
    with pytest.raises(PlannerInputError, match="algorithm"):
        CorridorPlanner(straight_frame, algorithm="prmstar")
    # slightly outside (within the 0.5 m tolerance): clamped into the corridor, then rejoins
    res = pl.plan((5.0, 2.8, 0.0), np.zeros((0, 2)))
    assert res.status == "free" and np.max(np.abs(res.path_pq[:, 1])) <= 2.5


def test_grid_fallback_when_sampler_runs_out(straight_frame: CurvilinearFrame) -> None:
    obstacles = disc((12.0, 0.0))
    pl = CorridorPlanner(straight_frame, max_iterations=1)  # OMPL cannot finish in 1 iteration
    res = pl.plan((5.0, 0.0, 0.0), obstacles)
    assert res.status == "avoid" and res.fallback and res.planner_called
    assert min_clearance(pl, res.path_pq, obstacles) >= FP.inflation_m - GRID_TOL
    assert res.path_pq[-1, 1] == 0.0


def test_planner_package_does_not_import_mujoco() -> None:
    import subprocess
    import sys

    code = (
        "import sys, planner.factory, planner.bench, planner.unicycle; "
        "assert 'mujoco' not in sys.modules and 'sim' not in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_robot_inside_the_margin_is_not_frozen(straight_frame: CurvilinearFrame) -> None:
    # clearance 1.4 - 0.2 = 1.2 m: inside the inflation (1.227 m), outside the footprint (1.027)
    obstacles = disc((5.0, 1.4))
    res = CorridorPlanner(straight_frame).plan((5.0, 0.0, 0.0), obstacles)
    assert res.status in ("free", "avoid")
    # outside the relaxed start neighbourhood (margin + 1 cell) the full inflation holds again
    xy = densify(res.path_pq, 0.02)
    xy = straight_frame.to_xy(xy)
    away = np.linalg.norm(xy - [5.0, 0.0], axis=1) > FP.margin_m + 0.1 + GRID_TOL
    assert away.any()
    assert cKDTree(obstacles).query(xy[away])[0].min() >= FP.inflation_m - GRID_TOL


def test_plans_leave_the_robot_along_its_heading(straight_frame: CurvilinearFrame) -> None:
    # a detour (cone ahead) with the robot turned 0.2 rad left: the first 1 m lead-in is
    # straight along the heading, so the path has no corner at the robot
    pl = CorridorPlanner(straight_frame)
    res = pl.plan((2.0, 0.0, 0.2), disc((9.0, 0.0)))
    assert res.status == "avoid"
    d = res.path_pq[1] - res.path_pq[0]
    assert np.arctan2(d[1], d[0]) == pytest.approx(0.2, abs=1e-6)
    # the free rejoin from q = 1 with the robot heading 0.1 rad right starts along it too
    free = CorridorPlanner(straight_frame).plan((5.0, 1.0, -0.1), np.zeros((0, 2)))
    assert free.status == "free"
    d = free.path_pq[1] - free.path_pq[0]
    # Hermite start slope: dq/dp = tan(-0.1) at p0 (first 0.25 m chord: within 1 cm)
    assert d[1] / d[0] == pytest.approx(np.tan(-0.1), abs=0.04)
    assert free.path_pq[-1, 1] == pytest.approx(0.0, abs=1e-9)


def test_robot_deep_in_the_margin_can_leave_it(straight_frame: CurvilinearFrame) -> None:
    # a cone 1.1 m ahead and 0.2 m left of a robot that turned towards the path (flat_lot seed
    # 13): clearance 1.12 - 0.05 = 1.07 m, inside the inflation (1.227) but outside the bare
    # footprint (1.027). Leaving the margin sideways takes more than the start's relaxed
    # neighbourhood (margin + 1 cell = 0.3 m): q <= -0.37 at p = 12.5. It was "blocked" for good.
    cone = disc((13.6, 0.23), radius=0.05)
    pose = (12.5, 0.02, np.radians(-55.0))
    res = CorridorPlanner(straight_frame).plan(pose, cone)
    assert res.status == "avoid"
    xy = straight_frame.to_xy(densify(res.path_pq, 0.02))
    d = cKDTree(cone).query(xy)[0]
    # never closer than the robot is now, and clear of the full inflation once away
    assert d.min() >= 1.07 - GRID_TOL
    assert d[np.hypot(*(xy - pose[:2]).T) > FP.radius_m + GRID_TOL].min() >= (
        FP.inflation_m - GRID_TOL)
    assert res.path_pq[-1, 1] == 0.0  # and back on the teach path
