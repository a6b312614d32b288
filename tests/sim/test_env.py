"""RepeatEnv: pure helpers with hand-computed answers, then the env on a tiny scenario."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.config import ChangeConfig, RouteConfig, Scenario
from sim.env import (
    MAX_OMEGA_RADPS,
    MAX_SPEED_MPS,
    EnvConfigError,
    RewardWeights,
    changes_array,
    jitter_changes,
    normalise_command,
    path_ahead,
    reward_terms,
    scale_action,
    world_to_robot,
)
from sim.render_topdown import ROBOT, TEACH_PATH, TopDownRenderer, ViewBox, footprint_corners


# --------------------------------------------------------------------------- action scaling
def test_scale_action_maps_unit_box_to_limits():
    assert scale_action(np.array([1.0, -1.0], np.float32)) == pytest.approx((1.5, -0.85))
    assert scale_action([0.5, 0.2]) == pytest.approx((0.75, 0.17))
    assert (MAX_SPEED_MPS, MAX_OMEGA_RADPS) == (1.5, 0.85)


def test_scale_action_clips_out_of_range():
    assert scale_action([3.0, -2.0]) == pytest.approx((1.5, -0.85))


@pytest.mark.parametrize(
    "bad", [[1.0], [0.0, 0.0, 0.0], [[0.0, 0.0]], [np.nan, 0.0], [0.0, np.inf]]
)
def test_scale_action_rejects_bad_actions(bad):
    with pytest.raises(EnvConfigError, match="action"):
        scale_action(bad)


def test_normalise_command_inverts_scale_action():
    a = normalise_command(0.75, -0.425)
    assert a.dtype == np.float32
    np.testing.assert_allclose(a, [0.5, -0.5])
    np.testing.assert_allclose(normalise_command(9.0, -9.0), [1.0, -1.0])  # clipped


# --------------------------------------------------------------------------- frames
def test_world_to_robot_hand_computed():
    # robot at (1, 2) facing +y: a point 1 m ahead (world (1, 3)) is x=1; world (0, 2) is left.
    rel = world_to_robot(np.array([[1.0, 3.0], [0.0, 2.0], [2.0, 2.0]]), (1.0, 2.0, math.pi / 2))
    np.testing.assert_allclose(rel, [[1.0, 0.0], [0.0, 1.0], [0.0, -1.0]], atol=1e-12)


def test_path_ahead_straight_path_with_lateral_offset_and_padding():
    path = np.stack([np.linspace(0, 10, 11), np.zeros(11)], 1)
    s = np.linspace(0, 10, 11)
    out = path_ahead(path, s, p=2.0, pose2d=(2.0, 0.5, 0.0), n_points=12, spacing_m=1.0)
    assert out.shape == (12, 2) and out.dtype == np.float32
    expect_x = np.minimum(np.arange(12), 8.0)  # s = 2 + k clamped at 10 -> last point repeats
    np.testing.assert_allclose(out[:, 0], expect_x, atol=1e-6)
    np.testing.assert_allclose(out[:, 1], -0.5, atol=1e-6)  # path is 0.5 m to the right


def test_path_ahead_rotated_robot():
    path = np.array([[0.0, 0.0], [10.0, 0.0]])
    out = path_ahead(path, np.array([0.0, 10.0]), 0.0, (0.0, 0.0, math.pi / 2), 4, 0.5)
    # robot faces +y, so the path along +x lies to its right (-y in the robot frame)
    np.testing.assert_allclose(out, [[0, 0], [0, -0.5], [0, -1.0], [0, -1.5]], atol=1e-6)


def test_changes_array_nearest_first_padded_and_range_limited():
    pts = np.array([[3.0, 0.0], [1.0, 0.0], [0.0, 2.0], [200.0, 0.0]])
    out = changes_array(pts, (0.0, 0.0, 0.0), n_points=5, max_range_m=120.0)
    assert out.shape == (5, 3) and out.dtype == np.float32
    np.testing.assert_allclose(out[:3], [[1, 0, 1], [0, 2, 1], [3, 0, 1]])
    np.testing.assert_array_equal(out[3:], 0.0)  # 200 m point dropped, rows padded invalid
    two = changes_array(pts, (0.0, 0.0, 0.0), n_points=2, max_range_m=120.0)
    np.testing.assert_allclose(two, [[1, 0, 1], [0, 2, 1]])
    empty = changes_array(np.zeros((0, 2)), (0.0, 0.0, 0.0), 3, 120.0)
    np.testing.assert_array_equal(empty, np.zeros((3, 3)))


def test_changes_array_robot_frame():
    # robot at (10, 0) facing -x: world (8, 0) is 2 m ahead; world (10, -1) is 1 m to its left
    out = changes_array(np.array([[8.0, 0.0], [10.0, -1.0]]), (10.0, 0.0, math.pi), 2, 50.0)
    np.testing.assert_allclose(out, [[0.0, 1.0, 1.0], [2.0, 0.0, 1.0]], atol=1e-6)


# --------------------------------------------------------------------------- reward
def test_reward_terms_hand_computed():
    w = RewardWeights(
        progress=2.0, collision=10.0, lateral=1.0, lateral_dead_band_m=0.5, corridor_exit=7.0
    )
    t = reward_terms(
        w, p_prev=10.0, p=10.25, q=-0.8, new_collision=True, left_corridor=True, dt=0.1
    )
    assert t["progress"] == pytest.approx(0.5)
    assert t["collision"] == -10.0
    assert t["lateral"] == pytest.approx(-0.03)  # (0.8 - 0.5) m * 1 * 0.1 s
    assert t["corridor_exit"] == -7.0
    quiet = reward_terms(w, 3.0, 3.0, 0.4, False, False, 0.1)
    assert quiet == {"progress": 0.0, "collision": 0.0, "lateral": 0.0, "corridor_exit": 0.0}


@pytest.mark.parametrize(
    "field,value",
    [("collision", -1.0), ("progress", math.nan), ("lateral", math.inf), ("corridor_exit", "a")],
)
def test_reward_weights_reject_bad_values(field, value):
    with pytest.raises(EnvConfigError, match=field):
        RewardWeights(**{field: value})


# --------------------------------------------------------------------------- jitter
def _scenario(changes: list[ChangeConfig]) -> Scenario:
    return Scenario(
        name="t", route=RouteConfig(waypoints=[(0.0, 0.0), (20.0, 0.0)]), changes=changes
    )


def test_jitter_changes_within_disc_and_seeded():
    sc = _scenario(
        [
            ChangeConfig(type="cone", position=(5.0, 1.0), jitter_m=1.0),
            ChangeConfig(type="cone", along=(10.0, 0.5), jitter_m=0.5),
            ChangeConfig(type="sign", position=(15.0, -2.0)),  # no jitter: never moves
        ]
    )
    a = jitter_changes(sc, np.random.default_rng(1))
    b = jitter_changes(sc, np.random.default_rng(1))
    c = jitter_changes(sc, np.random.default_rng(2))
    assert a.changes == b.changes and a.changes != c.changes
    assert sc.changes[0].position == (5.0, 1.0)  # the original is not modified
    d0 = math.dist(a.changes[0].position, (5.0, 1.0))
    d1 = math.dist(a.changes[1].along, (10.0, 0.5))
    assert 0 < d0 <= 1.0 and 0 < d1 <= 0.5
    assert a.changes[2].position == (15.0, -2.0)


def test_jitter_changes_fills_the_disc_uniformly():
    sc = _scenario([ChangeConfig(type="cone", position=(0.0, 0.0), jitter_m=2.0)])
    rng = np.random.default_rng(0)
    r = np.array([math.hypot(*jitter_changes(sc, rng).changes[0].position) for _ in range(2000)])
    assert r.max() <= 2.0
    # uniform in a disc: P(r < R/2) = 1/4
    assert abs(np.mean(r < 1.0) - 0.25) < 0.04


# --------------------------------------------------------------------------- rendering
def test_viewbox_maps_world_to_pixels():
    view = ViewBox.around(np.array([[0.0, 0.0], [10.0, 0.0]]), size=101, margin_m=5.0)
    # window x in [-5, 15], y in [-10, 10]: 20 m over 100 px -> 5 px/m
    assert view.scale == pytest.approx(5.0)
    np.testing.assert_allclose(
        view.to_pixels(np.array([[-5.0, -10.0], [5.0, 0.0], [15.0, 10.0]])),
        [[0, 100], [50, 50], [100, 0]],
    )


def test_footprint_corners_yawed():
    c = footprint_corners((1.0, 1.0, math.pi / 2), 2.0, 1.0)
    np.testing.assert_allclose(
        sorted(map(tuple, np.round(c, 9))), sorted([(0.5, 2.0), (0.5, 0.0), (1.5, 0.0), (1.5, 2.0)])
    )


def test_renderer_draws_robot_and_path_where_expected():
    r = TopDownRenderer(
        np.array([[0.0, 0.0], [10.0, 0.0]]),
        np.zeros((0, 2)),
        np.zeros(0),
        np.zeros(0, bool),
        np.zeros(0, bool),
        corridor_half_width_m=2.5,
        size=101,
    )
    img = r.draw((2.0, 0.0, 0.0), (1.5, 1.4), text="")
    assert img.shape == (101, 101, 3) and img.dtype == np.uint8
    u, v = r.view.to_pixels(np.array([[2.0, 0.0]]))[0].round().astype(int)
    assert tuple(img[v, u]) == ROBOT
    u, v = r.view.to_pixels(np.array([[8.0, 0.0]]))[0].round().astype(int)
    assert tuple(img[v, u]) == TEACH_PATH
    assert img is not r.draw((2.0, 0.0, 0.0), (1.5, 1.4))  # fresh arrays


def test_renderer_rejects_mismatched_objects():
    with pytest.raises(ValueError, match="equal lengths"):
        TopDownRenderer(
            np.array([[0.0, 0.0], [1.0, 0.0]]),
            np.zeros((2, 2)),
            np.zeros(1),
            np.zeros(2, bool),
            np.zeros(2, bool),
            2.5,
        )
