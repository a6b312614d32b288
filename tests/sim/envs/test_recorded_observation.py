"""RepeatEnv: a short seeded episode observes the values recorded before the speed work.

The speed work of issue 37 (perception kernels, LiDAR ray generation and hit finishing, mover
poses, path projection, the observation path) changed no bit of what the env observes; these
values were recorded from the code before it.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from sim.config import parse_scenario


@pytest.fixture(scope="module")
def make_env(tmp_path_factory):
    from scenario_factories import tiny_scenario_dict

    from sim.teach.cache import load_or_teach

    d = tiny_scenario_dict()
    d["changes"][0]["jitter_m"] = 0.2  # as test_repeat_env's env_scenario
    scenario = parse_scenario(d, "<tiny-env>")
    cache = str(tmp_path_factory.mktemp("teach_cache"))
    load_or_teach(scenario, cache_dir=cache)
    made: list[gym.Env] = []

    def make():
        env = gym.make("lasersam/Repeat-v0", scenario=scenario, cache_dir=cache)
        made.append(env)
        return env

    yield make
    for e in made:
        e.close()


def test_a_seeded_episode_observes_what_it_observed_before_the_speed_work(make_env):
    # 12 seeded steps on the tiny scenario; any change in what the env observes shows here
    # (floats to 1e-6 relative: the last bits of a sum may differ between machines; the same
    # machine gives the same bits, as test_repeat_env's same-seed test checks)
    env = make_env()
    env.reset(seed=11)
    actions = np.random.default_rng(0).uniform(-0.3, 1.0, (12, 2)).astype(np.float32)
    for a in actions:
        obs, reward, _, _, info = env.step(a)
    np.testing.assert_allclose(obs["state"], [0.6809545159339905, 0.07271859049797058,
                                              0.15745998919010162, 0.37502560019493103],
                               rtol=1e-6)
    rng = obs["lidar_range"].astype(np.float64)
    assert int(np.count_nonzero(rng)) == 413  # returns in the 16 x 64 image
    assert rng.sum() == pytest.approx(1800.2331275939941, rel=1e-6)
    assert obs["lidar_intensity"].astype(np.float64).sum() == pytest.approx(28049.97030687332,
                                                                           rel=1e-6)
    np.testing.assert_allclose(obs["path_ahead"][[0, -1]], [[-0.011403012089431286,
                                                             -0.07181897759437561],
                                                            [5.241839408874512,
                                                             -0.905899167060852]], rtol=1e-6)
    assert int(obs["changes"][:, 2].sum()) == 36  # changed points reported, nearest first
    np.testing.assert_allclose(obs["changes"][0], [3.1241331100463867, -0.324398934841156, 1.0],
                               rtol=1e-6)
    assert reward == pytest.approx(0.02370930145727268, rel=1e-6)
    assert info["perception"]["frames"] == 7 and info["sim_time"] == pytest.approx(1.2)
