"""Sweep machinery: seeds, jobs, resume, backends, Ctrl-C, statistics (hand-computed)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scenario_factories import blocked_metrics, default_sigint

from sim.cli import main as cli_main
from sim.config import Scenario
from sim.experiments import sweep
from sim.experiments.sweep import (
    EpisodeJob,
    SweepError,
    aggregate,
    bootstrap_interval,
    load_result,
    make_jobs,
    parse_seeds,
    poisson_interval,
    run_job,
    run_sweep,
    summarize,
    t_interval,
    wilson_interval,
)
from sim.loop.metrics import strip_wall_time

SCENARIO_TOML = """
name = "{name}"
seed = 3
[route]
waypoints = [[0.0, 0.0], [{length}, 0.0]]
"""


# --------------------------------------------------------------------------- injectable episodes
def fake_episode(
    scenario: Scenario,
    *,
    seed: int | None,
    out_dir: Path | None = None,
    progress: bool = True,
    frame_panels: bool = True,
    cache_dir: Any = None,
) -> dict[str, Any]:
    """A cheap deterministic stand-in for run_episode: metrics.json shape, seeded outcome."""
    assert progress is False and frame_panels is False
    time.sleep(float(os.environ.get("FAKE_EPISODE_SLEEP", "0")))
    rng = np.random.default_rng([int(seed or 0), zlib.crc32(scenario.name.encode())])
    total = 3
    avoided = int(rng.integers(1, total + 1))
    collisions = total - avoided
    metrics = {
        "scenario": scenario.name,
        "seed": seed,
        "success": collisions == 0,
        "reached_goal": bool(rng.random() < 0.9),
        "collisions": collisions,
        "changes": {"total": total, "avoided": avoided},
        "perception": {
            "frames": 10,
            "iou": float(rng.uniform(0.5, 0.9)),
            "precision": 0.8,
            "recall": 0.7,
            "corridor": {"iou": 0.8, "precision": 0.9, "recall": 0.8},
        },
        "min_clearance_m": float(rng.uniform(0.2, 1.0)),
        "end_reason": "goal",
        "timing_ms": {"lidar": 1000 * rng.random() * time.perf_counter() % 7},
        "realtime_factor": time.perf_counter() % 5,
        "complete": True,
    }
    if out_dir is not None:
        Path(out_dir).mkdir(parents=True, exist_ok=True)
        (Path(out_dir) / "metrics.json").write_text(json.dumps(metrics))
    return metrics


def failing_episode(scenario: Scenario, *, seed: int | None, **_: Any) -> dict[str, Any]:
    """Fails on odd seeds, like a crashing episode."""
    if seed is not None and seed % 2:
        raise RuntimeError(f"physics exploded at seed {seed}")
    return fake_episode(scenario, seed=seed, progress=False, frame_panels=False)


def dying_episode(scenario: Scenario, *, seed: int | None, **_: Any) -> dict[str, Any]:
    """Seed 1 kills its worker process (like a segfault) the first time, or always if
    $DIE_ALWAYS is set; a marker file in $DIE_MARKER_DIR remembers the first death."""
    marker = Path(os.environ["DIE_MARKER_DIR"]) / f"died_{scenario.name}_{seed}"
    if seed == 1 and (os.environ.get("DIE_ALWAYS") or not marker.exists()):
        marker.touch()
        os._exit(1)
    return fake_episode(scenario, seed=seed, progress=False, frame_panels=False)


FAKE = f"{__name__}:fake_episode"
DYING = f"{__name__}:dying_episode"
FAILING = f"{__name__}:failing_episode"


@pytest.fixture
def scenarios(tmp_path: Path) -> list[str]:
    paths = []
    for name, length in (("alpha", 10.0), ("beta", 12.0)):
        p = tmp_path / f"{name}.toml"
        p.write_text(SCENARIO_TOML.format(name=name, length=length))
        paths.append(str(p))
    return paths


def _subprocess_env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}


# --------------------------------------------------------------------------- seeds and jobs
def test_parse_seeds_forms() -> None:
    assert parse_seeds("0:4") == [0, 1, 2, 3]
    assert parse_seeds("7") == [7]
    assert parse_seeds(" 1,4,9 ") == [1, 4, 9]


@pytest.mark.parametrize("bad", ["a:b", "4:2", "3:3", "1:", ":5", "-1:3", "1,1", "1;2", ""])
def test_parse_seeds_rejects(bad: str) -> None:
    with pytest.raises(SweepError, match="--seeds"):
        parse_seeds(bad)


def test_make_jobs_sorted_and_result_paths(scenarios: list[str], tmp_path: Path) -> None:
    jobs = make_jobs(list(reversed(scenarios)), [2, 0])
    assert [(j.scenario_name, j.seed) for j in jobs] == [
        ("alpha", 0),
        ("alpha", 2),
        ("beta", 0),
        ("beta", 2),
    ]
    assert jobs[1].result_path(tmp_path) == tmp_path / "episodes" / "alpha" / "seed_2.json"


def test_duplicate_scenario_names_rejected(tmp_path: Path) -> None:
    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    a.write_text(SCENARIO_TOML.format(name="same", length=5.0))
    b.write_text(SCENARIO_TOML.format(name="same", length=6.0))
    with pytest.raises(SweepError, match="same"):
        make_jobs([a, b], [0])


def test_shared_teaches_are_prefetched_once(scenarios: list[str], tmp_path: Path) -> None:
    # gamma = alpha plus a change: same world, route, vehicle, lidar and teach settings, so the
    # same teach for the same seed; beta has a different route
    gamma = tmp_path / "gamma.toml"
    gamma.write_text(
        SCENARIO_TOML.format(name="gamma", length=10.0)
        + '[[changes]]\ntype = "cone"\nalong = [5.0, 0.0]\n'
    )
    shared = sweep.shared_teaches(make_jobs([scenarios[0], gamma], [0, 1]))
    assert sorted(j.seed for j in shared) == [0, 1]
    assert sweep.shared_teaches(make_jobs(scenarios, [0, 1])) == []
    assert sweep.episode_scenario(make_jobs(scenarios[:1], [7])[0]).seed == 7


def test_run_job_record(scenarios: list[str]) -> None:
    job = make_jobs(scenarios[:1], [5])[0]
    rec = run_job(job, FAKE)
    assert (rec["scenario"], rec["seed"]) == ("alpha", 5)
    assert rec["scenario_digest"] == job.scenario_digest
    assert rec["metrics"]["changes"]["total"] == 3
    again = run_job(job, FAKE)
    assert strip_wall_time(again) == strip_wall_time(rec)  # deterministic apart from wall time
    assert "timing_ms" not in strip_wall_time(rec)["metrics"]


def test_bad_episode_fn_spec() -> None:
    for spec in ("nocolon", "no_such_module_xyz:f", "sim.experiments.sweep:no_such_function"):
        with pytest.raises(SweepError, match="episode function"):
            sweep.resolve_episode_fn(spec)


# --------------------------------------------------------------------------- statistics
def test_wilson_interval_hand_computed() -> None:
    # 8/10 at z = 1.959964: centre = (0.8 + z^2/20) / (1 + z^2/10), half as in the docstring
    lo, hi = wilson_interval(8, 10)
    z2 = 1.959964**2
    centre = (0.8 + z2 / 20) / (1 + z2 / 10)
    half = 1.959964 / (1 + z2 / 10) * np.sqrt(0.8 * 0.2 / 10 + z2 / 400)
    assert (lo, hi) == pytest.approx((centre - half, centre + half), abs=1e-6)
    assert (lo, hi) == pytest.approx((0.4902, 0.9433), abs=1e-4)  # published table value
    lo0, hi0 = wilson_interval(0, 10)
    assert lo0 == 0.0 and hi0 == pytest.approx(0.2775, abs=1e-4)
    assert wilson_interval(0, 0) is None
    with pytest.raises(ValueError):
        wilson_interval(3, 2)


def test_t_interval_hand_computed() -> None:
    # mean 3, s = sqrt(2.5), t_{4, 0.975} = 2.776445
    lo, hi = t_interval([1, 2, 3, 4, 5])
    half = 2.776445 * np.sqrt(2.5) / np.sqrt(5)
    assert (lo, hi) == pytest.approx((3 - half, 3 + half), abs=1e-5)
    assert t_interval([1.0]) is None


def test_bootstrap_interval_seeded() -> None:
    x = [0.1, 0.5, 0.9, 0.4, 0.7, 0.3]
    a = bootstrap_interval(x, seed=3)
    assert a == bootstrap_interval(x, seed=3)
    assert a is not None and a[0] < float(np.mean(x)) < a[1]
    assert a[0] >= min(x) and a[1] <= max(x)
    assert bootstrap_interval([2.0, 2.0, 2.0]) == (2.0, 2.0)
    assert bootstrap_interval([1.0]) is None


def test_bootstrap_interval_is_the_percentile_bootstrap_by_hand() -> None:
    # scipy's resamples are the seeded generator's (2000, n) indices: the interval is the
    # 2.5 / 97.5 % quantiles of those resamples' means, as written out here
    x = np.array([1.0, 2.0, 3.0, 4.0, 10.0])
    idx = np.random.default_rng(3).integers(0, 5, size=(2000, 5))
    want = np.quantile(x[idx].mean(axis=1), [0.025, 0.975])
    assert bootstrap_interval(x, seed=3) == pytest.approx(tuple(want), abs=1e-12)
    assert bootstrap_interval(x, seed=3) == pytest.approx((1.8, 7.0))  # the figures before scipy


def test_summarize_hand_computed() -> None:
    ms = [
        {
            "success": True,
            "reached_goal": True,
            "collisions": 0,
            "changes": {"total": 3, "avoided": 3},
            "perception": {"iou": 0.5},
            "end_reason": "goal",
        },
        {
            "success": False,
            "reached_goal": True,
            "collisions": 2,
            "changes": {"total": 3, "avoided": 1},
            "perception": {"iou": None},
            "end_reason": "goal",
        },
        {
            "success": True,
            "reached_goal": True,
            "collisions": 0,
            "changes": {"total": 2, "avoided": 2},
            "perception": {"iou": 0.7},
            "end_reason": "goal",
        },
        {
            "success": False,
            "reached_goal": False,
            "collisions": 1,
            "changes": {"total": 0, "avoided": 0},
            "perception": {"iou": 0.9},
            "end_reason": "collision",
        },
    ]
    s = summarize(ms)
    assert s["episodes"] == 4
    assert (s["success"]["k"], s["success"]["n"], s["success"]["rate"]) == (2, 4, 0.5)
    assert s["success"]["ci"] == pytest.approx(list(wilson_interval(2, 4)))
    assert (s["changes_avoided"]["k"], s["changes_avoided"]["n"]) == (6, 8)
    assert s["collision_free"]["k"] == 2
    assert s["collisions"]["mean"] == pytest.approx(0.75)
    assert s["iou"]["n"] == 3 and s["iou"]["mean"] == pytest.approx(0.7)  # None skipped
    assert s["end_reasons"] == {"collision": 1, "goal": 3}
    assert s["perception_pooled"]["iou"] is None  # no episode reported point counts


def test_poisson_interval_hand_computed() -> None:
    # k = 0: [0, -ln(0.025)] = [0, 3.6889] events; over 2 km half that
    assert poisson_interval(0, 2.0) == pytest.approx((0.0, 3.688879 / 2), abs=1e-5)
    # k = 1: chi2(0.025, 2) / 2 = -ln(0.975) = 0.025318; chi2(0.975, 4) / 2 = 5.571643
    assert poisson_interval(1, 1.0) == pytest.approx((0.025318, 5.571643), abs=1e-5)
    assert poisson_interval(3, 0.0) is None
    with pytest.raises(ValueError):
        poisson_interval(-1, 1.0)


def test_summarize_classifies_collisions_and_counts_per_km() -> None:
    none = dict.fromkeys(("detected_object", "undetected_object",
                          "pedestrian_into_stopped_robot", "other"), 0)
    ms = [
        {"distance_m": 1500.0, "false_evasions": 1, "safety_stops": 2, "collisions": 1,
         "collisions_by_kind": {**none, "pedestrian_into_stopped_robot": 1},
         "changes": {"per_change": [{"moving": False, "avoided": True, "contact": False},
                                    {"moving": True, "avoided": False, "contact": True}]}},
        {"distance_m": 500.0, "false_evasions": 0, "safety_stops": 1, "collisions": 0,
         "collisions_by_kind": none,
         "changes": {"per_change": [{"moving": False, "avoided": False, "contact": False}]}},
    ]
    s = summarize(ms)
    assert s["distance_km"] == pytest.approx(2.0)
    fe, st = s["per_km"]["false_evasions"], s["per_km"]["safety_stops"]
    assert (fe["k"], fe["rate"]) == (1, pytest.approx(0.5))
    assert (st["k"], st["rate"]) == (3, pytest.approx(1.5))
    assert st["ci"] == pytest.approx(list(poisson_interval(3, 2.0)))
    assert s["static_changes_avoided"]["k"] == 1 and s["static_changes_avoided"]["n"] == 2
    assert s["static_changes_untouched"]["k"] == 2  # the second was not passed, not touched
    kinds = s["collisions_by_kind"]
    assert kinds["pedestrian_into_stopped_robot"]["count"] == 1
    assert kinds["pedestrian_into_stopped_robot"]["episodes"]["k"] == 1
    assert kinds["detected_object"]["count"] == 0


def test_summarize_pools_perception_counts() -> None:
    ms = [{"perception": {"tp": 3, "fp": 1, "fn": 0}}, {"perception": {"tp": 1, "fp": 0, "fn": 5}}]
    p = summarize(ms)["perception_pooled"]
    assert (p["tp"], p["fp"], p["fn"]) == (4, 1, 5)
    assert p["iou"] == pytest.approx(0.4) and p["recall"] == pytest.approx(4 / 9)


def test_aggregate_order_independent() -> None:
    recs = [
        {
            "scenario": n,
            "seed": k,
            "metrics": {"success": k % 2 == 0, "collisions": k, "perception": {"iou": k / 10}},
            "wall_s": k,
        }
        for n in ("a", "b")
        for k in range(4)
    ]
    a = aggregate(recs)
    b = aggregate(list(reversed(recs)))
    assert a == b
    assert a["seeds"] == {"a": [0, 1, 2, 3], "b": [0, 1, 2, 3]}
    assert a["overall"]["success"]["k"] == 4


# --------------------------------------------------------------------------- the sweep itself
def test_sweep_writes_results_and_rerun_skips(scenarios: list[str], tmp_path: Path) -> None:
    out = tmp_path / "out"
    first = run_sweep(
        scenarios, [0, 1, 2], out, workers=2, episode_fn=FAKE, progress=False, prefetch_teach=False
    )
    assert len(first.ran) == 6 and not first.skipped and not first.failed
    for job in make_jobs(scenarios, [0, 1, 2]):
        stored = json.loads(job.result_path(out).read_text())
        assert strip_wall_time(stored) == strip_wall_time(run_job(job, FAKE))  # same as serial
    assert not list(out.rglob("*.tmp"))
    agg = json.loads((out / "aggregate.json").read_text())
    assert agg["episodes"] == 6 and agg["missing"] == []
    second = run_sweep(
        scenarios, [0, 1, 2], out, workers=2, episode_fn=FAKE, progress=False, prefetch_teach=False
    )
    assert second.ran == [] and len(second.skipped) == 6
    assert strip_wall_time(second.aggregate) == strip_wall_time(agg)


def test_resume_runs_only_missing_and_invalid(scenarios: list[str], tmp_path: Path) -> None:
    out = tmp_path / "out"
    run_sweep(
        scenarios[:1],
        [0, 1, 2, 3],
        out,
        workers=1,
        episode_fn=FAKE,
        progress=False,
        prefetch_teach=False,
    )
    jobs = make_jobs(scenarios[:1], [0, 1, 2, 3])
    jobs[1].result_path(out).write_text('{"scenario": "alpha", "seed": 1, "metr')  # truncated
    rec = json.loads(jobs[2].result_path(out).read_text())
    rec["scenario_digest"] = "stale"  # the scenario file changed since
    jobs[2].result_path(out).write_text(json.dumps(rec))
    assert load_result(jobs[1], out) is None and load_result(jobs[2], out) is None
    again = run_sweep(
        scenarios[:1],
        [0, 1, 2, 3, 4],
        out,
        workers=1,
        episode_fn=FAKE,
        progress=False,
        prefetch_teach=False,
    )
    assert sorted(j.seed for j in again.ran) == [1, 2, 4]
    assert sorted(j.seed for j in again.skipped) == [0, 3]


def test_failed_episodes_leave_no_result(scenarios: list[str], tmp_path: Path) -> None:
    out = tmp_path / "out"
    res = run_sweep(
        scenarios[:1],
        [0, 1, 2],
        out,
        workers=2,
        episode_fn=FAILING,
        progress=False,
        prefetch_teach=False,
    )
    assert [j.seed for j, _ in res.failed] == [1]
    assert "physics exploded at seed 1" in res.failed[0][1]
    assert not EpisodeJob("alpha", 1, scenarios[0]).result_path(out).exists()
    assert res.aggregate["missing"] == [{"scenario": "alpha", "seed": 1}]


def test_dead_worker_is_retried_on_a_fresh_pool(
    scenarios: list[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("DIE_MARKER_DIR", str(tmp_path))
    res = run_sweep(
        scenarios[:1],
        [0, 1, 2],
        tmp_path / "o",
        workers=2,
        episode_fn=DYING,
        progress=False,
        prefetch_teach=False,
    )
    assert not res.failed and sorted(j.seed for j in res.ran) == [0, 1, 2]
    monkeypatch.setenv("DIE_ALWAYS", "1")
    res = run_sweep(
        scenarios[:1],
        [1],
        tmp_path / "o2",
        workers=1,
        episode_fn=DYING,
        progress=False,
        prefetch_teach=False,
    )
    assert [j.seed for j, _ in res.failed] == [1] and "BrokenProcessPool" in res.failed[0][1]
    assert res.ran == [] and not (tmp_path / "o2" / "episodes" / "alpha" / "seed_1.json").exists()


def test_interrupted_sweep_resumes_to_same_aggregate(scenarios: list[str], tmp_path: Path) -> None:
    out = tmp_path / "killed"
    cmd = [
        sys.executable,
        "-m",
        "sim.cli",
        "sweep",
        scenarios[0],
        "--seeds",
        "0:6",
        "--workers",
        "1",
        "--out",
        str(out),
        "--no-progress",
        "--episode-fn",
        FAKE,
    ]
    env = {**_subprocess_env(), "FAKE_EPISODE_SLEEP": "0.4"}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            preexec_fn=default_sigint)
    folder = out / "episodes" / "alpha"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(list(folder.glob("seed_*.json"))) < 2:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err.decode()
    done_before = {p.name for p in folder.glob("seed_*.json")}
    assert 2 <= len(done_before) < 6
    for p in folder.glob("seed_*.json"):
        json.loads(p.read_text())  # every file left behind is complete
    resumed = run_sweep(
        scenarios[:1],
        range(6),
        out,
        workers=1,
        episode_fn=FAKE,
        progress=False,
        prefetch_teach=False,
    )
    assert {f"seed_{j.seed}.json" for j in resumed.ran} == {
        f"seed_{k}.json" for k in range(6)
    } - done_before
    clean = run_sweep(
        scenarios[:1],
        range(6),
        tmp_path / "clean",
        workers=1,
        episode_fn=FAKE,
        progress=False,
        prefetch_teach=False,
    )
    assert strip_wall_time(resumed.aggregate) == strip_wall_time(clean.aggregate)


def test_ray_backend_matches_process_backend(scenarios: list[str], tmp_path: Path) -> None:
    ray = pytest.importorskip("ray")
    seeds = [0, 1, 2]
    proc = run_sweep(
        scenarios,
        seeds,
        tmp_path / "p",
        workers=2,
        episode_fn=FAKE,
        progress=False,
        prefetch_teach=False,
    )
    # single-node Ray, started here (run_sweep then leaves it running)
    ray.init(
        num_cpus=2,
        include_dashboard=False,
        log_to_driver=False,
        runtime_env={"env_vars": {"PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}},
    )
    try:
        ray_ = run_sweep(
            scenarios,
            seeds,
            tmp_path / "r",
            workers=2,
            backend="ray",
            episode_fn=FAKE,
            progress=False,
            prefetch_teach=False,
        )
        failing = run_sweep(
            scenarios[:1],
            [0, 1],
            tmp_path / "f",
            workers=2,
            backend="ray",
            episode_fn=FAILING,
            progress=False,
            prefetch_teach=False,
        )
    finally:
        ray.shutdown()
    assert len(ray_.ran) == 6 and not ray_.failed
    for job in make_jobs(scenarios, seeds):
        a = json.loads(job.result_path(tmp_path / "p").read_text())
        b = json.loads(job.result_path(tmp_path / "r").read_text())
        assert strip_wall_time(a) == strip_wall_time(b)
    assert strip_wall_time(proc.aggregate) == strip_wall_time(ray_.aggregate)
    assert [j.seed for j in failing.ran] == [0]
    assert [j.seed for j, _ in failing.failed] == [1]
    assert "physics exploded at seed 1" in failing.failed[0][1]


# --------------------------------------------------------------------------- CLI
def test_cli_sweep_bad_input(
    scenarios: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = str(tmp_path / "o")
    rc = cli_main(
        ["sweep", str(tmp_path / "nope.toml"), "--seeds", "0:2", "--out", out, "--episode-fn", FAKE]
    )
    err = capsys.readouterr().err
    assert rc == 2 and "nope.toml" in err and len(err.strip().splitlines()) == 1
    rc = cli_main(["sweep", scenarios[0], "--seeds", "5:1", "--out", out, "--episode-fn", FAKE])
    err = capsys.readouterr().err
    assert rc == 2 and "--seeds" in err and len(err.strip().splitlines()) == 1
    rc = cli_main(
        [
            "sweep",
            scenarios[0],
            "--seeds",
            "0:2",
            "--workers",
            "0",
            "--out",
            out,
            "--episode-fn",
            FAKE,
        ]
    )
    assert rc == 2 and "--workers" in capsys.readouterr().err


def test_cli_sweep_prints_aggregate(
    scenarios: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "o"
    rc = cli_main(
        [
            "sweep",
            *scenarios,
            "--seeds",
            "0:2",
            "--out",
            str(out),
            "--no-progress",
            "--episode-fn",
            FAKE,
        ]
    )
    text = capsys.readouterr().out
    assert rc == 0
    assert "alpha" in text and "beta" in text and "overall" in text and "ran 4" in text
    assert (out / "aggregate.json").exists()


# --------------------------------------------------------------------------- criteria verdicts
def stopping_episode(scenario: Scenario, *, seed: int | None, **kw: Any) -> dict[str, Any]:
    """A complete metrics dict of a run that stops before a blocked corridor (no goal)."""
    assert kw.get("jitter", True) is (seed != 99)  # --no-jitter arrives only as jitter=False
    return blocked_metrics(scenario.name, seed)


STOPPING = f"{__name__}:stopping_episode"
BLOCKED_CRITERIA = ('[criteria]\nsuccess = false\nreached_goal = false\nmin_changes_avoided = 0\n'
                    'end_reason = "blocked"\nmin_stops = 1\n')


def test_each_record_holds_the_scenarios_own_criteria_verdict(tmp_path: Path) -> None:
    stop = tmp_path / "stop.toml"
    stop.write_text(SCENARIO_TOML.format(name="stop", length=10.0) + BLOCKED_CRITERIA)
    goal = tmp_path / "goal.toml"
    goal.write_text(SCENARIO_TOML.format(name="goal", length=10.0))
    by_name = {j.scenario_name: j for j in make_jobs([stop, goal], [0])}
    assert run_job(by_name["stop"], STOPPING)["criteria"] == {"passed": True, "failures": []}
    verdict = run_job(by_name["goal"], STOPPING)["criteria"]
    assert verdict["passed"] is False
    assert verdict["failures"][0] == "success expected, got end_reason='blocked', collisions=0"
    (nojit,) = make_jobs([stop], [99], jitter=False)
    assert nojit.scenario_digest == by_name["stop"].scenario_digest + "-nojitter"
    assert run_job(nojit, STOPPING)["criteria"]["passed"] is True


def test_aggregate_and_table_report_criteria_held_beside_success() -> None:
    # a blocked scenario: no seed reaches the goal (0% success), 2 of 3 hold their criteria;
    # Wilson 95% for 2/3: centre (2/3 + 1.92/3) / (1 + 3.84/3) = 0.573, half 0.38 -> 0.21-0.94
    recs = [{"scenario": "blocked", "seed": s, "metrics": {"success": False},
             "criteria": {"passed": s != 1, "failures": [] if s != 1 else ["x"]}}
            for s in range(3)]
    agg = aggregate(recs)
    held = agg["scenarios"]["blocked"]["criteria_held"]
    assert (held["k"], held["n"]) == (2, 3)
    assert held["ci"] == pytest.approx(list(wilson_interval(2, 3)))
    assert held["ci"] == pytest.approx([0.208, 0.939], abs=1e-3)
    assert agg["scenarios"]["blocked"]["success"]["k"] == 0
    assert agg["overall"]["criteria_held"]["k"] == 2
    table = sweep.format_aggregate(agg)
    header, _, row = table.splitlines()[:3]
    assert header.split()[2:4] == ["criteria", "held"]
    assert "67% [21-94] (2/3)" in row and "0% [0-56] (0/3)" in row


def jitter_seen_episode(scenario: Scenario, *, seed: int | None, **kw: Any) -> dict[str, Any]:
    """Reports the jitter radii the episode function was handed (in ``changes.per_change``)."""
    out = stopping_episode(scenario, seed=1)
    out["changes"]["per_change"] = [{"index": i, "jitter_m": c.jitter_m, "moving": False}
                                    for i, c in enumerate(scenario.changes)]
    return out


def test_jitter_m_jitters_the_changes_without_their_own(tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "two.toml"
    path.write_text(SCENARIO_TOML.format(name="two", length=20.0)
                    + '[[changes]]\ntype = "cone"\nalong = [8.0, 0.0]\n'
                    + '[[changes]]\ntype = "cone"\nalong = [14.0, 0.0]\njitter_m = 0.4\n')
    (plain,) = make_jobs([path], [0])
    (job,) = make_jobs([path], [0], jitter_m=1.5)
    assert job.scenario_digest == plain.scenario_digest + "-jitter1.5"
    rec = run_job(job, f"{__name__}:jitter_seen_episode")
    # the first change gets the sweep's 1.5 m, the second keeps its own 0.4 m
    assert [c["jitter_m"] for c in rec["metrics"]["changes"]["per_change"]] == [1.5, 0.4]
    rec = run_job(plain, f"{__name__}:jitter_seen_episode")
    assert [c["jitter_m"] for c in rec["metrics"]["changes"]["per_change"]] == [0.0, 0.4]
    for bad in (["--jitter-m", "-1"], ["--jitter-m", "11"], ["--jitter-m", "1", "--no-jitter"]):
        rc = cli_main(["sweep", str(path), "--seeds", "0", "--out", str(tmp_path / "o"),
                       "--episode-fn", FAKE, *bad])
        err = capsys.readouterr().err
        assert rc == 2 and "--jitter-m" in err and len(err.strip().splitlines()) == 1, err
