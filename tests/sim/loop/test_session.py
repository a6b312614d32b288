import json

import numpy as np
import pytest
from scenario_factories import default_sigint

from sim.config import CriteriaConfig
from sim.io.results import JsonlWriter, read_jsonl, write_json_atomic
from sim.loop.criteria import check_criteria
from sim.loop.metrics import EpisodeMetrics, footprint_clearance


# ----------------------------------------------------------------- metrics, hand-computed
def test_footprint_clearance_hand_computed():
    # 2 x 1 m rectangle at the origin facing +x; disc r=0.5 at (3, 0): 3 - 1 - 0.5 = 1.5
    # disc at (0, 2): 2 - 0.5 - 0.5 = 1.0; rotated 90 deg the first becomes 3 - 0.5 - 0.5 = 2
    c = footprint_clearance((0, 0, 0), 2.0, 1.0, np.array([[3, 0], [0, 2]]), np.array([0.5, 0.5]))
    np.testing.assert_allclose(c, [1.5, 1.0])
    c = footprint_clearance((0, 0, np.pi / 2), 2.0, 1.0, np.array([[3, 0]]), np.array([0.5]))
    np.testing.assert_allclose(c, [2.0])
    # corner: disc at (2, 1.5) -> distance to corner (1, 0.5) = sqrt(2)
    c = footprint_clearance((0, 0, 0), 2.0, 1.0, np.array([[2, 1.5]]), np.array([0.0]))
    np.testing.assert_allclose(c, [np.sqrt(2)])
    # inside: negative
    assert footprint_clearance((0, 0, 0), 2.0, 1.0, np.array([[0.0, 0.0]]), np.array([0.1]))[0] < 0


def _drive(m: EpisodeMetrics, qs, contacts=None, speeds=None, change_xy=((10.0, 0.0),)):
    for i, q in enumerate(qs):
        p = float(i)
        m.record_step(float(i) * 0.1, (p, q, 0.0), p, q,
                      1.0 if speeds is None else speeds[i],
                      set() if contacts is None else contacts[i],
                      np.array(change_xy), np.array([c[0] for c in change_xy]))


def test_collisions_count_onsets_and_changes_avoided():
    m = EpisodeMetrics("t", 0, change_ids=[5], change_radii=np.array([0.3]))
    contacts = [set()] * 3 + [{7}] * 4 + [set()] + [{7}] + [set()] * 11
    _drive(m, [0.0] * 20, contacts=contacts)
    r = m.result(complete=True, end_reason="goal", wall_time_s=1.0)
    assert r["collisions"] == 2  # two onsets with instance 7 (a static object)
    # change 5 never touched; the footprint centre crosses its centre: clearance is the deepest
    # inside distance max(-0.76, -0.69) minus its radius 0.3 = -0.99 m
    assert r["changes"] == {"total": 1, "avoided": 1, "passed": 1, "per_change": [
        {"index": 0, "moving": False, "passed": True, "contact": False, "avoided": True,
         "min_clearance_m": pytest.approx(-0.99)}]}
    m2 = EpisodeMetrics("t", 0, change_ids=[5], change_radii=np.array([0.3]))
    _drive(m2, [0.0] * 20, contacts=[set()] * 10 + [{5}] + [set()] * 9)
    assert m2.result(complete=True, end_reason="goal", wall_time_s=1.0)["changes"]["avoided"] == 0


def test_false_evasion_only_far_from_changes():
    m = EpisodeMetrics("t", 0, change_ids=[5], change_radii=np.array([0.3]))
    qs = [0.0] * 8 + [0.8] * 5 + [0.0] * 15 + [0.7] * 3 + [0.0] * 5
    _drive(m, qs)  # change at p=10: the first deviation (p 8-12) is near it, the second (28-30) not
    r = m.result(complete=True, end_reason="goal", wall_time_s=1.0)
    assert r["evasions"] == 2 and r["false_evasions"] == 1
    assert r["max_lateral_deviation_m"] == pytest.approx(0.8)


def test_stops_counted_once_per_interval():
    m = EpisodeMetrics("t", 0, change_ids=[], change_radii=np.zeros(0))
    speeds = [0.0] * 5 + [1.0] * 5 + [0.0] * 15 + [1.0] * 5 + [0.01] * 5
    _drive(m, [0.0] * len(speeds), speeds=speeds, change_xy=np.zeros((0, 2)))
    # initial standstill does not count, 1.5 s stop counts, final 0.5 s is too short
    assert m.result(complete=True, end_reason="goal", wall_time_s=1.0)["stops"] == 1


def test_perception_pooled_over_frames():
    m = EpisodeMetrics("t", 0, change_ids=[], change_radii=np.zeros(0))
    t = np.array([1, 1, 0, 0], bool)
    m.record_perception(np.array([1, 0, 1, 0], bool), t, np.ones(4, bool), np.ones(4, bool))
    m.record_perception(np.array([1, 1, 0, 0], bool), t, np.ones(4, bool),
                        np.array([1, 0, 0, 0], bool))
    r = m.result(complete=True, end_reason="goal", wall_time_s=1.0)["perception"]
    # pooled: tp 3, fp 1, fn 1 -> IoU 3/5, P 3/4, R 3/4; corridor: tp 2, fp 1, fn 1 (frame 1
    # all 4 points, frame 2 only point 0)
    assert (r["iou"], r["precision"], r["recall"]) == pytest.approx((0.6, 0.75, 0.75))
    assert r["corridor"]["tp"] == 2 and r["corridor"]["fp"] == 1 and r["corridor"]["fn"] == 1


def test_check_criteria_reports_each_failure():
    metrics = {"success": False, "reached_goal": False, "end_reason": "collision",
               "collisions": 1, "changes": {"total": 3, "avoided": 2},
               "perception": {"iou": 0.3, "recall": 0.5, "fp": 10}, "false_evasions": 0,
               "max_lateral_deviation_m": 1.0, "stops": 0}
    fails = check_criteria(metrics, CriteriaConfig(min_perception_iou=0.5))
    assert len(fails) == 5  # success, goal, collisions, avoided, IoU
    ok = dict(metrics, success=True, reached_goal=True, collisions=0, end_reason="goal",
              changes={"total": 3, "avoided": 3})
    assert check_criteria(ok, CriteriaConfig(min_perception_iou=0.3)) == []
    blocked = dict(metrics, collisions=0, end_reason="blocked", stops=1)
    crit = CriteriaConfig(success=False, min_changes_avoided=0, end_reason="blocked", min_stops=1)
    assert check_criteria(blocked, crit) == []


# ----------------------------------------------------------------- result files
def test_jsonl_and_atomic_json(tmp_path):
    with JsonlWriter(tmp_path / "f.jsonl") as w:
        w.write({"a": np.float32(1.5), "b": np.arange(3), "c": float("nan")})
        w.write({"a": 2})
    # a killed writer may leave a truncated last line: it is ignored
    with open(tmp_path / "f.jsonl", "a") as f:
        f.write('{"a": 3, "b"')
    rows = read_jsonl(tmp_path / "f.jsonl")
    assert rows == [{"a": 1.5, "b": [0, 1, 2], "c": None}, {"a": 2}]
    write_json_atomic(tmp_path / "m.json", {"x": np.int64(4), "ok": np.bool_(True)})
    assert json.loads((tmp_path / "m.json").read_text()) == {"x": 4, "ok": True}
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


# ----------------------------------------------------------------- closed loop on a small scenario
def _strip_frames(path):
    rows = read_jsonl(path)
    for r in rows:
        r.pop("timing_ms", None)
    return rows


@pytest.mark.slow
def test_determinism_same_seed_gives_same_metrics(small_scenario, teach_cache, tmp_path):
    from sim.loop.metrics import strip_wall_time
    from sim.loop.runner import run_episode
    from tests.sim.loop.conftest import Recorder

    rec = Recorder()  # an observer (run a only) must not change the run
    a = run_episode(small_scenario, out_dir=tmp_path / "a", progress=False, frame_panels=True,
                    cache_dir=teach_cache, observers=[rec])
    b = run_episode(small_scenario, out_dir=tmp_path / "b", progress=False, frame_panels=False,
                    cache_dir=teach_cache)
    assert a["end_reason"] == "goal" and a["frames"] > 50
    assert rec.calls == ["reset"] + ["step"] * a["frames"] + ["end"] and rec.ended is a
    np.testing.assert_allclose(np.diff(rec.times), 0.1, atol=1e-9)  # one LiDAR period a step
    ch = a["changes"]
    assert (ch["total"], ch["avoided"], ch["passed"]) == (1, 1, 1) and a["collisions"] == 0
    assert ch["per_change"][0]["avoided"] and ch["per_change"][0]["min_clearance_m"] > 0
    assert list((tmp_path / "a" / "panels").glob("frame_*.png"))  # the qualitative figure
    assert (tmp_path / "a" / "trajectory.png").stat().st_size > 0
    assert b["teach_from_cache"]
    a.pop("teach_from_cache"), b.pop("teach_from_cache")
    assert strip_wall_time(a) == strip_wall_time(b)
    assert _strip_frames(tmp_path / "a" / "frames.jsonl") == \
        _strip_frames(tmp_path / "b" / "frames.jsonl")
    ma = json.loads((tmp_path / "a" / "metrics.json").read_text())
    assert ma["complete"] is True and set(ma["timing_ms"]) >= {"lidar", "localization",
                                                                "perception", "planner"}
    # a different seed changes the noise, hence the trajectory
    c = run_episode(small_scenario, seed=6, out_dir=tmp_path / "c", progress=False,
                    frame_panels=False, cache_dir=teach_cache)
    assert c["seed"] == 6
    assert _strip_frames(tmp_path / "c" / "frames.jsonl") != \
        _strip_frames(tmp_path / "a" / "frames.jsonl")


def test_session_command_override_holds_the_vehicle(small_scenario, teach_cache):
    from sim.loop.session import EpisodeError, RepeatSession

    s = RepeatSession(small_scenario, cache_dir=teach_cache)
    info = s.reset()
    assert info.p == pytest.approx(0.0, abs=0.1) and info.end_reason is None
    for _ in range(5):
        info = s.step((0.0, 0.0))
    assert abs(info.p) < 0.05 and info.time == pytest.approx(0.5)
    assert info.changed_points_xy.shape[1] == 2
    with pytest.raises(EpisodeError, match="finite"):
        s.step((float("nan"), 0.0))
    m = s.metrics(complete=False)
    assert m["complete"] is False and m["frames"] == 5


@pytest.mark.slow
def test_ctrl_c_leaves_readable_partial_results(small_scenario, teach_cache, tmp_path,
                                                 monkeypatch):
    from sim.loop import runner, session

    real_step = session.RepeatSession.step
    calls = {"n": 0}

    def step(self, command=None):
        calls["n"] += 1
        if calls["n"] == 25:
            raise KeyboardInterrupt
        return real_step(self, command)

    monkeypatch.setattr(session.RepeatSession, "step", step)
    with pytest.raises(KeyboardInterrupt):
        runner.run_episode(small_scenario, out_dir=tmp_path, progress=False, cache_dir=teach_cache)
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["complete"] is False and m["end_reason"] == "interrupted" and m["frames"] == 24
    assert len(read_jsonl(tmp_path / "frames.jsonl")) == 24


# ----------------------------------------------------------------- CLI: bad input
def _cli(args, capsys):
    from sim.cli import main

    code = main(args)
    err = capsys.readouterr().err.strip().splitlines()
    return code, err


def test_cli_malformed_scenario_exits_2_with_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[route]\nwaypoints = [[0.0, 0.0]]\n')
    code, err = _cli(["run", str(bad), "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and len(err) == 1 and "route.waypoints" in err[0]
    code, err = _cli(["run", "no_such_scenario"], capsys)
    assert code == 2 and len(err) == 1 and "known names" in err[0]


def test_cli_unknown_segmenter_and_missing_checkpoint_fail_before_teach(tmp_path, capsys,
                                                                       monkeypatch):
    import sim.teach.drive

    def no_teach(*a, **k):
        raise AssertionError("the teach must not start")

    monkeypatch.setattr(sim.teach.drive, "run_teach", no_teach)
    cache = tmp_path / "cache"
    code, err = _cli(["run", "cones_lot", "--segmenter", "nope", "--cache", str(cache),
                      "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and len(err) == 1 and "nope" in err[0] and err[0].startswith("error:")
    code, err = _cli(["run", "cones_lot", "--segmenter", "sam_vit_b", "--checkpoint",
                      str(tmp_path / "missing.pth"), "--cache", str(cache),
                      "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and len(err) == 1 and "missing.pth" in err[0]
    assert not cache.exists() or not any(cache.glob("teach-*[0-9a-f]"))


def test_cli_ctrl_c_exits_130(tmp_path, capsys, monkeypatch):
    import sim.loop.runner

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(sim.loop.runner, "run_episode", interrupted)
    code, err = _cli(["run", "cones_lot", "--out", str(tmp_path / "o")], capsys)
    assert code == 130 and err == ["interrupted"]


SMALL_TOML = """
name = "small"
seed = 5
[world]
extent_m = [40.0, 24.0]
[[world.buildings]]
center = [0.0, 7.0]
size_m = [24.0, 4.0, 4.0]
[[world.buildings]]
center = [2.0, -7.5]
size_m = [16.0, 4.0, 5.0]
[[world.walls]]
start = [13.0, -5.0]
end = [13.0, 5.0]
[route]
waypoints = [[-6.0, 0.0], [4.0, 0.0]]
[lidar]
beams = 32
columns = 512
[[changes]]
type = "cone"
along = [6.5, 0.2]
[repeat]
timeout_s = 40.0
perception_hz = 3.0
[vehicle]
wheel_torque_limit_nm = 120.0  # the 0.25 ratio's torque
[planner]
yaw_rate_ratio = 0.25
adapt_slip = false
max_omega_radps = 3.4
"""


@pytest.mark.slow
def test_sigint_mid_run_leaves_partial_results(tmp_path, teach_cache, small_scenario):
    import os
    import signal
    import subprocess
    import sys
    import time

    from sim.config import load_scenario

    path = tmp_path / "small.toml"
    path.write_text(SMALL_TOML)
    assert load_scenario(path) == small_scenario  # the same scenario as the fixtures use
    out = tmp_path / "out"
    env = dict(os.environ, LASERSAM_CACHE=str(teach_cache))
    proc = subprocess.Popen([sys.executable, "-m", "sim.cli", "run", str(path), "--out", str(out),
                             "--quiet", "--no-panels"], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True,
                            preexec_fn=default_sigint)
    frames = out / "frames.jsonl"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if frames.exists() and len(frames.read_text().splitlines()) >= 25:
            break
        if proc.poll() is not None:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1] == "interrupted"
    m = json.loads((out / "metrics.json").read_text())
    rows = read_jsonl(frames)
    assert m["complete"] is False and m["end_reason"] == "interrupted"
    assert len(rows) >= 25 and m["frames"] in (len(rows), len(rows) + 1)


# ----------------------------------------------------------------- teach cache
def test_teach_cache_reuses_and_serialises_teaches(tiny_scenario, tmp_path):
    import threading

    from sim.teach.cache import cached_teach_dir, load_or_teach
    from sim.teach.drive import run_teach

    calls = []

    def counting_teach(sc, progress=False):
        calls.append(sc.name)
        assert sc.weather.kind == "clear"  # the teach never sees the repeat's weather
        return run_teach(sc, progress=False)

    snowy = tiny_scenario.model_copy(update={"weather": tiny_scenario.weather.model_copy(
        update={"kind": "snow", "returns_per_scan": 10})})
    results = []
    threads = [threading.Thread(target=lambda: results.append(
        load_or_teach(snowy, cache_dir=tmp_path, teach_fn=counting_teach))) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(calls) == 1  # the second waited for the first instead of teaching again
    assert sorted(r[1] for r in results) == [False, True]
    a, b = (r[0] for r in results)
    np.testing.assert_array_equal(a.vertex_poses, b.vertex_poses)
    np.testing.assert_array_equal(a.submap_xyz, b.submap_xyz)
    # weather is not part of the key; an unreadable record is taught again
    d = cached_teach_dir(tiny_scenario, tmp_path)
    assert d == cached_teach_dir(snowy, tmp_path) and d.is_dir()
    (d / "teach.npz").unlink()
    _, from_cache = load_or_teach(tiny_scenario, cache_dir=tmp_path, teach_fn=counting_teach)
    assert not from_cache and len(calls) == 2
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []
