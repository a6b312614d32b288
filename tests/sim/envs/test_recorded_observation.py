"""RepeatEnv: a short seeded episode observes the values recorded before the speed work.

The speed work of issue 37 (perception kernels, LiDAR ray generation and hit finishing, mover
poses, path projection, the observation path) changed no bit of what the env observes; these
values were recorded from the code before it, and recorded again when issue 33 changed what the
robot does: the repeat now settles 0.3 s before its clock starts, and LaserSAM's surface test
no longer reports the 16 x 64 LiDAR's ground rings near the cone (36 changed points before, the
cone's own 2-4 returns among them; none now).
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
    np.testing.assert_allclose(obs["state"], [0.7070298790931702, 0.06472130119800568,
                                              0.15499484539031982, 0.35438501834869385],
                               rtol=1e-6)
    rng = obs["lidar_range"].astype(np.float64)
    assert int(np.count_nonzero(rng)) == 411  # returns in the 16 x 64 image
    assert rng.sum() == pytest.approx(1783.3315727710724, rel=1e-6)
    assert obs["lidar_intensity"].astype(np.float64).sum() == pytest.approx(31326.69494986534,
                                                                           rel=1e-6)
    np.testing.assert_allclose(obs["path_ahead"][[0, -1]], [[-0.009991351515054703,
                                                             -0.06394544243812561],
                                                            [5.2195281982421875,
                                                             -0.881047785282135]], rtol=1e-6)
    assert int(obs["changes"][:, 2].sum()) == 0  # no changed point reported (see above)
    assert reward == pytest.approx(0.024836895559112282, rel=1e-6)
    assert info["perception"]["frames"] == 7 and info["sim_time"] == pytest.approx(1.2)
