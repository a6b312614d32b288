from __future__ import annotations

import numpy as np
import pytest

from planner.curvilinear import CurvilinearFrame
from planner.errors import PlannerInputError
from tests.planner.conftest import s_curve


def test_straight_path_hand_computed() -> None:
    f = CurvilinearFrame(np.array([[0.0, 0.0], [10.0, 0.0]]))
    assert f.length == pytest.approx(10.0)
    pq = f.to_pq(np.array([[3.0, 1.5], [7.0, -2.0]]))
    np.testing.assert_allclose(pq, [[3.0, 1.5], [7.0, -2.0]], atol=1e-12)
    assert f.heading_at(5.0) == pytest.approx(0.0)


def test_circle_hand_computed() -> None:
    # counter-clockwise circle of radius 10 around the origin: q = 10 - r, p = 10 * angle
    th = np.linspace(0.0, np.pi, 721)
    f = CurvilinearFrame(np.c_[10 * np.cos(th), 10 * np.sin(th)])
    pq = f.to_pq(np.array([[0.0, 8.0]]))  # angle pi/2, radius 8 -> inside = left
    assert pq[0, 0] == pytest.approx(10 * np.pi / 2, abs=2e-3)
    assert pq[0, 1] == pytest.approx(2.0, abs=1e-3)
    h = f.heading_at(10 * np.pi / 2)
    assert abs(np.angle(np.exp(1j * (h - np.pi)))) < 1e-3
    assert f.curvature_at(10.0) == pytest.approx(0.1, rel=1e-3)


def test_round_trip_curved_within_1mm() -> None:
    f = CurvilinearFrame(s_curve())
    rng = np.random.default_rng(3)
    pq = np.c_[rng.uniform(0.0, f.length, 400), rng.uniform(-2.5, 2.5, 400)]
    xy = f.to_xy(pq)
    back = f.to_pq(xy)
    assert np.max(np.abs(back - pq)) < 1e-3
    assert np.max(np.abs(f.to_xy(back) - xy)) < 1e-3


def test_route_passing_near_itself_uses_hint() -> None:
    # out along y=0, U-turn, back along y=3: a point at y=1.5 is 1.5 m from both passes
    out = np.c_[np.linspace(0, 20, 81), np.zeros(81)]
    th = np.linspace(-np.pi / 2, np.pi / 2, 40)[1:-1]
    turn = np.c_[20 + 1.5 * np.cos(th), 1.5 + 1.5 * np.sin(th)]
    back = np.c_[np.linspace(20, 0, 81), np.full(81, 3.0)]
    f = CurvilinearFrame(np.vstack([out, turn, back]))
    first = f.to_pq(np.array([[10.0, 1.4]]), p_hint=10.0)[0]
    second_p = 20 + 1.5 * np.pi + 10.0
    second = f.to_pq(np.array([[10.0, 1.6]]), p_hint=second_p)[0]
    assert first[0] == pytest.approx(10.0, abs=1e-6) and first[1] == pytest.approx(1.4, abs=1e-6)
    assert second[0] == pytest.approx(second_p, abs=0.05)
    assert second[1] == pytest.approx(1.4, abs=1e-3)  # heading -x: left is -y


def test_bad_paths() -> None:
    with pytest.raises(PlannerInputError, match="at least 2"):
        CurvilinearFrame(np.array([[1.0, 2.0]]))
    with pytest.raises(PlannerInputError, match="distinct"):
        CurvilinearFrame(np.array([[1.0, 2.0], [1.0, 2.0], [1.0, 2.0]]))
    with pytest.raises(PlannerInputError, match="NaN"):
        CurvilinearFrame(np.array([[0.0, 0.0], [np.nan, 1.0]]))
    with pytest.raises(PlannerInputError, match="shape"):
        CurvilinearFrame(np.zeros((4, 3)))
    # consecutive repeats are dropped (documented), the path stays usable
    f = CurvilinearFrame(np.array([[0.0, 0.0], [0.0, 0.0], [5.0, 0.0], [5.0, 0.0]]))
    assert f.points.shape == (2, 2) and f.length == pytest.approx(5.0)
