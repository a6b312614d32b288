"""RepeatEnv: pure helpers with hand-computed answers, then the env on a tiny scenario."""

from __future__ import annotations

import math
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest

from sim.config import ChangeConfig, RouteConfig, Scenario, parse_scenario
from sim.envs.errors import EnvConfigError
from sim.envs.rewards import RewardWeights, reward_terms
from sim.envs.spaces import (
    MAX_OMEGA_RADPS,
    MAX_SPEED_MPS,
    changes_array,
    normalise_command,
    path_ahead,
    scale_action,
    world_to_robot,
)
from sim.scenarios import jitter_changes


# --------------------------------------------------------------------------- action scaling
def test_scale_action_maps_unit_box_to_limits():
    assert scale_action(np.array([1.0, -1.0], np.float32)) == pytest.approx((1.5, -0.85))
    assert scale_action([0.5, 0.2]) == pytest.approx((0.75, 0.17))
    assert (MAX_SPEED_MPS, MAX_OMEGA_RADPS) == (1.5, 0.85)


def test_scale_action_uses_the_scenario_limits():
    # a scenario commanding up to 1.9 rad/s (skid-steer slip compensation) scales omega by 1.9
    assert scale_action([0.5, -0.5], max_speed=2.0, max_omega=1.9) == pytest.approx((1.0, -0.95))
    np.testing.assert_allclose(normalise_command(1.0, -0.95, 2.0, 1.9), [0.5, -0.5])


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


def test_jitter_moves_a_route_relative_walk_point_for_point():
    walk = [(6.0, -3.0), (6.0, 3.0), (8.0, 3.0)]
    sc = _scenario([ChangeConfig(type="pedestrian", route_waypoints=walk, jitter_m=0.8)])
    out = jitter_changes(sc, np.random.default_rng(3)).changes[0]
    shifts = {(round(a[0] - b[0], 9), round(a[1] - b[1], 9))
              for a, b in zip(out.route_waypoints, walk, strict=True)}
    assert len(shifts) == 1  # one (ds, dq) for the whole walk
    (ds, dq), = shifts
    assert 0 < math.hypot(ds, dq) <= 0.8


def test_jitter_changes_fills_the_disc_uniformly():
    sc = _scenario([ChangeConfig(type="cone", position=(0.0, 0.0), jitter_m=2.0)])
    rng = np.random.default_rng(0)
    r = np.array([math.hypot(*jitter_changes(sc, rng).changes[0].position) for _ in range(2000)])
    assert r.max() <= 2.0
    # uniform in a disc: P(r < R/2) = 1/4
    assert abs(np.mean(r < 1.0) - 0.25) < 0.04


# --------------------------------------------------------------------------- the env, end to end
# These run the real runner (MuJoCo physics, Embree LiDAR, GICP, LaserSAM, OMPL) on the tiny
# scenario of tests/conftest.py with a jittered change; the teach is cached once per session.


@pytest.fixture(scope="module")
def env_scenario() -> Scenario:
    from scenario_factories import tiny_scenario_dict

    d = tiny_scenario_dict()
    d["changes"][0]["jitter_m"] = 0.2
    return parse_scenario(d, "<tiny-env>")


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory, env_scenario) -> str:
    from sim.teach.cache import load_or_teach

    d = str(tmp_path_factory.mktemp("teach_cache"))
    load_or_teach(env_scenario, cache_dir=d)  # teach once, before any env or subprocess needs it
    return d


@pytest.fixture
def make_env(env_scenario, cache_dir):
    made: list[gym.Env] = []

    def make(**kw):
        kw.setdefault("scenario", env_scenario)
        kw.setdefault("cache_dir", cache_dir)
        env = gym.make("lasersam/Repeat-v0", **kw)
        made.append(env)
        return env

    yield make
    for e in made:
        e.close()


def test_check_env_passes(make_env):
    from gymnasium.utils.env_checker import check_env

    env = make_env(render_mode="rgb_array", max_episode_steps=50)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    # check_env reports inexact determinism ("... not equal although similar") as a warning only
    inexact = [str(w.message) for w in caught if "not equal" in str(w.message)]
    assert not inexact, inexact


def test_observation_layout_and_reward_terms(make_env, env_scenario):
    env = make_env()
    obs, info = env.reset(seed=1)
    assert obs["lidar_range"].shape == (16, 64) and obs["lidar_range"].dtype == np.float32
    assert obs["path_ahead"].shape == (20, 2) and obs["changes"].shape == (64, 3)
    assert obs in env.observation_space
    # at the start the robot sits on the path facing along it: the path ahead runs along +x
    np.testing.assert_allclose(obs["path_ahead"][:, 1], 0.0, atol=0.2)
    np.testing.assert_allclose(np.diff(obs["path_ahead"][:8, 0]), 0.5, atol=0.05)
    p0 = float(obs["state"][0])
    total = 0.0
    for _ in range(10):
        obs, reward, terminated, truncated, info = env.step(np.array([0.6, 0.0], np.float32))
        assert reward == pytest.approx(sum(info["reward_terms"].values()))
        total += info["reward_terms"]["progress"]
        assert not (terminated or truncated)
    # progress terms sum to the arc length gained (weight 1)
    assert total == pytest.approx(float(obs["state"][0]) - p0, abs=1e-5)
    assert float(obs["state"][0]) - p0 > 0.3  # 1 s at 0.9 m/s command, after spin-up
    assert obs["lidar_range"].max() > 0 and obs["lidar_intensity"].max() > 0
    assert info["sim_time"] == pytest.approx(1.0)
    assert set(info) >= {
        "reward_terms",
        "collisions",
        "changes_passed",
        "perception",
        "end_reason",
        "sim_time",
    }
    assert set(info["perception"]) == {"frames", "iou", "precision", "recall"}
    assert info["perception"]["frames"] >= 4  # perception at 5 Hz over 1 s


def test_same_seed_same_actions_same_observations_and_rewards(make_env):
    env_a, env_b = make_env(), make_env()
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.3, 1.0, (25, 2)).astype(np.float32)
    runs = []
    for env in (env_a, env_b):
        obs, _ = env.reset(seed=11)
        traj = [obs]
        rewards = []
        for a in actions:
            obs, r, term, trunc, _ = env.step(a)
            traj.append(obs)
            rewards.append(r)
            if term or trunc:
                break
        runs.append((traj, rewards))
    (ta, ra), (tb, rb) = runs
    assert ra == rb and len(ta) == len(tb)
    for oa, ob in zip(ta, tb, strict=True):
        for k in oa:
            np.testing.assert_array_equal(oa[k], ob[k], err_msg=k)
    # a different seed moves the jittered change and changes the noise
    obs_c, _ = env_a.reset(seed=12)
    assert not np.array_equal(obs_c["lidar_range"], ta[0]["lidar_range"])


def test_reset_jitters_the_change_within_its_disc(make_env, env_scenario):
    env = make_env()
    base = env.unwrapped
    from sim.geometry.route import Route

    route = Route.from_config(env_scenario.route)
    nominal = route.point_at(*env_scenario.changes[0].along)
    seen = []
    for seed in (0, 1, 2):
        base.reset(seed=seed)
        (cone,) = [i for i in base.session.world.info.instances if i.changed]
        seen.append(cone.xy)
        placed = route.point_at(*base.episode_scenario.changes[0].along)
        np.testing.assert_allclose(cone.xy, placed, atol=1e-6)
        assert math.dist(cone.xy, nominal) <= 0.2 + 1e-6
    assert len({tuple(np.round(s, 6)) for s in seen}) == 3


def small_scenario_dict() -> dict:
    """10 m straight in a walled lot, a cone 0.2 m off the path, a 32 x 512 LiDAR.

    The tracker settings are the suite's skid-steer ones (commanded yaw rate up to 3.4 rad/s,
    a quarter of it realised), as in tests/sim/test_episode.py.
    """
    return {
        "name": "small_env",
        "seed": 5,
        "world": {
            "extent_m": [40.0, 24.0],
            "buildings": [
                {"center": [0.0, 7.0], "size_m": [24.0, 4.0, 4.0]},
                {"center": [2.0, -7.5], "size_m": [16.0, 4.0, 5.0]},
            ],
            "walls": [{"start": [13.0, -5.0], "end": [13.0, 5.0]}],
        },
        "route": {"waypoints": [[-6.0, 0.0], [4.0, 0.0]]},
        "lidar": {"beams": 32, "columns": 512},
        "changes": [{"type": "cone", "along": [6.5, 0.2], "jitter_m": 0.15}],
        "repeat": {"timeout_s": 40.0, "perception_hz": 3.0},
        "planner": {"yaw_rate_ratio": 0.25, "adapt_slip": False, "max_omega_radps": 3.4},
        "vehicle": {"wheel_torque_limit_nm": 120.0},  # the 0.25 ratio's torque
    }


def test_reset_option_switches_scenario_and_keeps_it(make_env, env_scenario):
    env = make_env()
    env.reset(seed=0)
    assert env.unwrapped.session.frame.length == pytest.approx(6.0, abs=0.01)
    longer = env_scenario.model_copy(
        update={
            "name": "tiny_long",
            "route": env_scenario.route.model_copy(
                update={"waypoints": [(-4.0, 0.0), (2.0, 0.0), (2.0, 5.0)]}
            ),
        }
    )
    obs, info = env.reset(seed=0, options={"scenario": longer})
    assert info["scenario"] == "tiny_long" and obs in env.observation_space
    assert env.unwrapped.session.frame.length > 9.0
    _, info = env.reset(seed=1)  # later resets stay on the new scenario
    assert info["scenario"] == "tiny_long"


def test_reference_policy_reaches_goal_without_collision(cache_dir):
    from sim.envs.reference_policy import ReferencePolicy

    sc = parse_scenario(small_scenario_dict(), "<small-env>")
    env = gym.make("lasersam/Repeat-v0", scenario=sc, cache_dir=cache_dir)
    policy = ReferencePolicy(env)
    obs, info = env.reset(seed=0)
    for _ in range(400):
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        if terminated or truncated:
            break
    assert info["end_reason"] == "goal", info
    assert info["collisions"] == 0
    assert info["changes_passed"] == 1


def test_render_rgb_array_shows_robot(make_env):
    from sim.viz.topdown import ROBOT

    env = make_env(render_mode="rgb_array", render_size=256)
    env.reset(seed=0)
    img = env.render()
    assert img.shape == (256, 256, 3) and img.dtype == np.uint8
    base = env.unwrapped
    x, y, _ = base.last_step_info.pose2d
    u, v = base._renderer[1].view.to_pixels(np.array([[x, y]]))[0].round().astype(int)
    assert tuple(img[v, u]) == ROBOT


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_make_vec_steps(mode, env_scenario, cache_dir):
    envs = gym.make_vec(
        "lasersam/Repeat-v0",
        num_envs=2,
        vectorization_mode=mode,
        scenario=env_scenario,
        cache_dir=cache_dir,
    )
    try:
        obs, infos = envs.reset(seed=[3, 4])
        assert obs["lidar_range"].shape == (2, 16, 64)
        for _ in range(3):
            obs, rewards, term, trunc, infos = envs.step(
                np.array([[0.5, 0.0], [0.5, 0.1]], np.float32)
            )
        assert rewards.shape == (2,) and np.all(np.isfinite(rewards))
        assert obs["state"].shape == (2, 4) and np.all(obs["state"][:, 0] > 0)
        assert not np.array_equal(obs["lidar_range"][0], obs["lidar_range"][1])
    finally:
        envs.close()


def test_bad_input_errors(make_env, env_scenario):
    env = make_env()
    with pytest.raises(gym.error.ResetNeeded):
        env.unwrapped.step(np.zeros(2, np.float32))
    env.reset(seed=0)
    with pytest.raises(EnvConfigError, match="shape"):
        env.unwrapped.step(np.zeros(3, np.float32))
    with pytest.raises(EnvConfigError, match="reset option"):
        env.reset(options={"scenari": "flat_lot"})
    bigger = env_scenario.model_copy(
        update={"lidar": env_scenario.lidar.model_copy(update={"beams": 32})}
    )
    with pytest.raises(EnvConfigError, match="observation space"):
        env.reset(options={"scenario": bigger})
    with pytest.raises(EnvConfigError, match="reward weight"):
        make_env(reward_weights={"colision": 1.0})
    with pytest.raises(EnvConfigError, match="render_mode"), pytest.warns(UserWarning):
        make_env(render_mode="human_video")  # gymnasium warns first, the env then refuses
    with pytest.raises(EnvConfigError, match="path_points"):
        make_env(path_points=0)
    from sim.config import ScenarioError

    with pytest.raises(ScenarioError, match="no such scenario"):
        make_env(scenario="no_such_scenario_name")


@pytest.mark.parametrize(
    "kwargs,error,name",
    [
        ({"path_points": 2.5}, TypeError, "path_points"),
        ({"path_points": True}, TypeError, "path_points"),
        ({"change_points": -1}, ValueError, "change_points"),
        ({"render_size": "512"}, TypeError, "render_size"),
        ({"max_episode_steps": 0}, ValueError, "max_episode_steps"),
        ({"max_episode_steps": 1.0}, TypeError, "max_episode_steps"),
        ({"path_spacing_m": "0.5"}, TypeError, "path_spacing_m"),
        ({"path_spacing_m": math.nan}, ValueError, "path_spacing_m"),
        ({"cache_dir": 3}, TypeError, "cache_dir"),
        ({"reward_weights": [1.0]}, TypeError, "reward_weights"),
        ({"reward_weights": {"lateral": "a"}}, TypeError, "lateral"),
        ({"scenario": 42}, TypeError, "scenario"),
    ],
)
def test_constructor_rejects_bad_arguments_by_name(kwargs, error, name):
    from sim.envs.repeat import RepeatEnv

    # validated before any scenario is loaded or world built: no teach cache needed
    with pytest.raises(error, match=name) as caught:
        RepeatEnv(**kwargs)
    assert isinstance(caught.value, EnvConfigError)


def test_registration_is_cheap_and_module_prefixed_ids_work(tmp_path, cache_dir):
    code = (
        "import sys, gymnasium as gym\n"
        "import sim\n"
        "assert 'mujoco' not in sys.modules, 'import sim must not import mujoco'\n"
        "assert 'lasersam/Repeat-v0' in gym.registry\n"
        "print(gym.spec('lasersam/Repeat-v0').entry_point)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "sim.envs.repeat:RepeatEnv"
    # without `import sim`: gymnasium's "module:id" form imports the registering module
    code2 = (
        "import sys, gymnasium as gym\n"
        "env = gym.make('sim:lasersam/Repeat-v0')\n"
        "print(type(env.unwrapped).__name__, env.spec.max_episode_steps)\n"
    )
    out = subprocess.run([sys.executable, "-c", code2], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split()[-2:] == ["RepeatEnv", "1500"]


def _drive_straight_at_cone(cache_dir, safety: bool) -> tuple[dict, float]:
    """Full speed straight ahead at a cone on the path; returns the last info and the true p."""
    d = small_scenario_dict()
    d["changes"] = [{"type": "cone", "along": [6.5, 0.0]}]
    d["planner"]["safety_enabled"] = safety
    env = gym.make("lasersam/Repeat-v0", scenario=parse_scenario(d, "<straight>"),
                   cache_dir=cache_dir)
    env.reset(seed=0)
    info: dict = {}
    for _ in range(80):  # 8 s: the cone is reached after about 5 s without a stop
        _, _, terminated, truncated, info = env.step(np.array([1.0, 0.0], np.float32))
        if terminated or truncated:
            break
    env.close()
    return info, float(info["p"])


def test_an_agents_command_passes_the_safety_monitor(cache_dir):
    # the agent ignores the cone; the monitor stops it short (a cone of radius ~0.2 m at
    # p = 6.5 m, the footprint's front 0.76 m ahead of its centre)
    info, p = _drive_straight_at_cone(cache_dir, safety=True)
    assert info["collisions"] == 0 and info["end_reason"] != "collision", info
    assert info["safety_stops"] >= 1
    assert p < 6.5 - 0.76 - 0.2
    # without the monitor the same actions drive into it: the check can fail
    info, _ = _drive_straight_at_cone(cache_dir, safety=False)
    assert info["end_reason"] == "collision" and info["safety_stops"] == 0
