"""``lasersam bench env [--json] [--repeats N] [--seed S]``: speed and success of RepeatEnv.

Reports env steps per second (wall clock, reset time excluded) with uniformly random actions
and with the reference policy, on the default scenario. With ``--repeats N`` it also runs N full
episodes of the reference policy through ``env.step`` (seeds S .. S+N-1, change placement
randomised by each seed) and counts those that reach the goal with zero collisions.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

STEPS = 200  # timed steps per policy


def _time_steps(env: Any, policy: Any, steps: int, seed: int) -> tuple[float, float, float]:
    """Time ``steps`` env steps (resets on episode end are not timed).

    Returns (steps per second, median env step [ms], median of the runner's own step [ms]).
    """
    env.reset(seed=seed)
    elapsed, done_steps, episodes = 0.0, 0, 0
    step_ms: list[float] = []
    runner_ms: list[float] = []
    while done_steps < steps:
        action = policy()
        t0 = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        dt = time.perf_counter() - t0
        elapsed += dt
        step_ms.append(dt * 1e3)
        runner_ms.append(float(env.unwrapped.last_step_info.timings.get("step", np.nan)))
        done_steps += 1
        if terminated or truncated:
            episodes += 1
            env.reset(seed=seed + episodes)
    return done_steps / elapsed, float(np.median(step_ms)), float(np.nanmedian(runner_ms))


def run_episode_with(env: Any, policy: Any, seed: int) -> dict[str, Any]:
    """One full episode with ``policy``; returns its end reason, collisions, steps, return."""
    env.reset(seed=seed)
    total, steps = 0.0, 0
    while True:
        _, reward, terminated, truncated, info = env.step(policy())
        total += reward
        steps += 1
        if terminated or truncated:
            break
    return {
        "seed": seed,
        "end_reason": info["end_reason"] if info["end_reason"] else "truncated",
        "collisions": info["collisions"],
        "steps": steps,
        "return": round(total, 3),
        "success": info["end_reason"] == "goal" and info["collisions"] == 0,
    }


def run_benchmark(
    *, repeats: int | None = None, seed: int = 0, steps: int = STEPS
) -> dict[str, Any]:
    """Measure steps/s (random, reference) and, with ``repeats``, the goal count.

    Args:
        repeats: full reference-policy episodes to run after the timing (default none).
        seed: seed of the first reset (episode ``k`` uses ``seed + k``).
        steps: timed env steps per policy.
    """
    import gymnasium as gym

    import sim  # noqa: F401  (registers lasersam/Repeat-v0)
    from sim.envs.reference_policy import ReferencePolicy

    env = gym.make("lasersam/Repeat-v0")
    t0 = time.perf_counter()
    env.reset(seed=seed)  # the first reset may run the teach pass (then cached)
    first_reset_s = time.perf_counter() - t0
    env.action_space.seed(seed)
    random_sps, random_ms, random_runner_ms = _time_steps(env, env.action_space.sample, steps, seed)
    ref = ReferencePolicy(env)
    ref_sps, ref_ms, ref_runner_ms = _time_steps(env, ref, steps, seed)
    base = env.unwrapped
    out: dict[str, Any] = {
        "scenario": base.scenario.name,
        "lidar": f"{base.scenario.lidar.beams}x{base.scenario.lidar.columns}",
        "steps_timed": steps,
        "steps_per_s_random": round(random_sps, 2),
        "steps_per_s_reference": round(ref_sps, 2),
        "sim_seconds_per_wall_second_reference": round(ref_sps * base.dt, 2),
        "step_ms_median_random": round(random_ms, 2),
        "step_ms_median_reference": round(ref_ms, 2),
        # wall time the env adds around the runner's step (observation, reward, info, wrappers)
        "env_overhead_ms_median": round(
            float(np.median([random_ms - random_runner_ms, ref_ms - ref_runner_ms])), 2
        ),
        "first_reset_s": round(first_reset_s, 2),
    }
    if repeats:
        episodes = [run_episode_with(env, ref, seed + k) for k in range(repeats)]
        out["reference_episodes"] = len(episodes)
        out["reference_goal_no_collision"] = int(sum(e["success"] for e in episodes))
        out["reference_end_reasons"] = {
            r: sum(e["end_reason"] == r for e in episodes)
            for r in sorted({e["end_reason"] for e in episodes})
        }
        out["reference_mean_return"] = round(float(np.mean([e["return"] for e in episodes])), 3)
        out["reference_seeds_failed"] = [e["seed"] for e in episodes if not e["success"]]
    env.close()
    return out
