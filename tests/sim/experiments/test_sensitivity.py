"""Sensitivity sweeps (``eval --vary``): perturbations, axes, records, resume, a tiny CLI run."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from scenario_factories import boxes_scenario_dict, write_scenario
from scipy.spatial.transform import Rotation

from lasersam.types import PointCloud
from sim.experiments.sensitivity import (
    PointSettings,
    SweepPerturbation,
    draw_rng,
    noisy_intensity,
    parse_vary,
    point_name,
    point_scenario,
    pool,
    pose_error,
    sweep_points,
)
from sim.experiments.table1 import EvalFrame, EvaluationError


def _frame(index: int, x: float = 1.0) -> EvalFrame:
    T = np.eye(4)
    T[:3, 3] = x, 2.0, 0.3
    return EvalFrame(index, x, 0.5, T, 0)


# --------------------------------------------------------------------------- perturbations
def test_pose_error_is_the_scaled_standard_normals() -> None:
    z = np.random.default_rng(7).standard_normal(6)
    E = pose_error(0.2, np.random.default_rng(7))
    np.testing.assert_allclose(E[:3, 3], [0.2 * z[0], 0.2 * z[1], 0.1 * z[2]])
    rpy = np.deg2rad([0.2 * z[3], 0.2 * z[4], 1.0 * z[5]])  # tilt 1 deg/m, yaw 5 deg/m
    np.testing.assert_allclose(E[:3, :3], Rotation.from_euler("xyz", rpy).as_matrix())
    np.testing.assert_array_equal(pose_error(0.0, np.random.default_rng(7)), np.eye(4))


def test_pose_error_sizes_over_many_draws() -> None:
    rng = np.random.default_rng(0)
    E = np.stack([pose_error(0.4, rng) for _ in range(4000)])
    np.testing.assert_allclose(E[:, :3, 3].std(0), [0.4, 0.4, 0.2], rtol=0.05)
    yaw = np.rad2deg(np.arctan2(E[:, 1, 0], E[:, 0, 0]))
    assert yaw.std() == pytest.approx(2.0, rel=0.05)  # 0.4 m -> 2 deg


def test_sigma_zero_hands_the_detectors_the_truth() -> None:
    p = SweepPerturbation(3, "lot", "0", 0.0, 4095.0)
    T_ws = _frame(0).T_world_vehicle @ np.array(
        [[1, 0, 0, 0.1], [0, 1, 0, 0], [0, 0, 1, 1.2], [0, 0, 0, 1]], float)
    live = PointCloud(np.ones((4, 3)), np.arange(4, dtype=np.float32))
    np.testing.assert_array_equal(p.sensor_pose(_frame(0), T_ws, live), T_ws)
    assert p.live_cloud(_frame(0), live) is live and p.map_cloud(0, live) is live
    assert p.errors == [(0.0, 0.0)]


def test_the_injected_sigma_is_told_only_to_an_oracle_run() -> None:
    # nothing told by default (the loop's robot has no such number); 0.2 m -> 1 deg yaw
    assert SweepPerturbation(3, "lot", "0.2", 0.0, 4095.0).told() == {}
    told = SweepPerturbation(3, "lot", "0.2", 0.0, 4095.0, oracle=True).told()
    assert set(told) == {"pose_sigma"} and told["pose_sigma"] == pytest.approx((0.2, 1.0))
    assert SweepPerturbation(3, "lot", "0", 0.0, 4095.0, oracle=True).told() == {}


def test_pose_error_is_keyed_by_frame_not_by_call_order() -> None:
    """Same seed, scenario and frame: the same error, whichever order frames run in."""
    T = _frame(0).T_world_vehicle
    live = PointCloud(np.ones((4, 3)), np.ones(4, np.float32))
    a = SweepPerturbation(3, "lot", "0.1", 0.0, 4095.0)
    b = SweepPerturbation(3, "lot", "0.1", 0.0, 4095.0)
    fwd = [a.sensor_pose(_frame(i), T, live) for i in range(3)]
    rev = [b.sensor_pose(_frame(i), T, live) for i in (2, 1, 0)][::-1]
    for x, y in zip(fwd, rev, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.allclose(fwd[0], fwd[1])  # frames differ
    other = SweepPerturbation(4, "lot", "0.1", 0.0, 4095.0).sensor_pose(_frame(0), T, live)
    assert not np.allclose(other, fwd[0])  # the seed decides
    # the error is the vehicle-frame draw of pose_error for that frame's key
    E = pose_error(0.1, draw_rng(3, "lot", 0, 1))
    np.testing.assert_allclose(fwd[0], T @ E, atol=1e-12)


def test_intensity_noise_blends_to_independent_noise() -> None:
    I1 = np.full(1000, 100.0, np.float32)
    I2 = np.linspace(0, 4000, 1000).astype(np.float32)
    n1 = noisy_intensity(I1, 1.0, 4095.0, np.random.default_rng(1))
    n2 = noisy_intensity(I2, 1.0, 4095.0, np.random.default_rng(1))
    np.testing.assert_array_equal(n1, n2)  # a = 1: the input is gone
    assert n1.min() >= 0.0 and n1.max() <= 4095.0 and n1.std() > 1000.0
    np.testing.assert_allclose(noisy_intensity(I2, 0.0, 4095.0, np.random.default_rng(1)), I2)
    u = np.random.default_rng(1).uniform(0, 4095.0, 1000)
    np.testing.assert_allclose(noisy_intensity(I2, 0.25, 4095.0, np.random.default_rng(1)),
                               0.75 * I2 + 0.25 * u, rtol=1e-6)


def test_intensity_noise_leaves_geometry_and_is_seeded_per_frame() -> None:
    live = PointCloud(np.random.default_rng(0).random((50, 3)), np.ones(50, np.float32))
    p = SweepPerturbation(3, "lot", "0", 1.0, 10.0)
    a, b = p.live_cloud(_frame(1), live), p.live_cloud(_frame(1), live)
    np.testing.assert_array_equal(a.xyz, live.xyz)
    np.testing.assert_array_equal(a.intensity, b.intensity)
    assert not np.array_equal(a.intensity, p.live_cloud(_frame(2), live).intensity)
    assert not np.array_equal(a.intensity, p.map_cloud(1, live).intensity)  # own stream


# --------------------------------------------------------------------------- axes
def test_parse_vary_canonical_values_and_product(tmp_path: Path) -> None:
    axes = parse_vary(["pose_error=0,0.10,icp", "sensor=OS1-64,vlp-16"])
    assert axes == {"pose_error": ("0", "0.1", "icp"), "sensor": ("os1-64", "vlp-16")}
    pts = sweep_points(axes)
    assert len(pts) == 6 and pts[1] == (("pose_error", "0"), ("sensor", "vlp-16"))
    assert point_name(pts[1]) == "pose_error=0+sensor=vlp-16"
    assert parse_vary(["localization=icp,truth"]) == {"pose_error": ("icp", "0")}
    f = tmp_path / "sweep.toml"
    f.write_text("[vary]\nintensity_noise = [0, 0.5, 1]\nlateral_offset = [0.5]\n")
    assert parse_vary([], f) == {"intensity_noise": ("0", "0.5", "1"), "lateral_offset": ("0.5",)}
    assert PointSettings.of(pts[1]) == PointSettings(pose_error="0", sensor="vlp-16")


@pytest.mark.parametrize("texts, match", [
    (["speed=1"], "unknown axis"),
    (["pose_error"], "expected AXIS="),
    (["pose_error=0,x"], "not a number"),
    (["pose_error=0,0.0"], "repeated"),
    (["intensity_noise=1.5"], "outside"),
    (["sensor=hdl-64"], "unknown preset"),
    (["pose_error=0", "localization=icp"], "twice"),
    (["weather=-1"], "outside"),
    ([], "no axis"),
])
def test_parse_vary_rejects_bad_input(texts: list[str], match: str) -> None:
    with pytest.raises(EvaluationError, match=match):
        parse_vary(texts)


def test_point_scenario_overrides(tiny_scenario) -> None:
    sc = point_scenario(tiny_scenario, PointSettings(sensor="vlp-16", weather_per_s=500.0))
    assert sc.lidar.beams == 16 and sc.lidar.columns == 1800 and sc.lidar.max_range_m == 100.0
    assert sc.lidar.rate_hz == tiny_scenario.lidar.rate_hz  # not a pattern field: kept
    assert sc.weather.kind == "snow" and sc.weather.returns_per_s == 500.0
    assert sc.teach_hash() != tiny_scenario.teach_hash()  # the teach uses the same sensor
    assert point_scenario(tiny_scenario, PointSettings()) is tiny_scenario


def test_pool_sums_counts_before_ratios() -> None:
    def rec(scn: str, value: str, tp: int, fp: int, fn: int) -> dict:
        counts = {"full": [tp, fp, fn], "corridor": [tp, 0, 0]}
        return {"scenario": scn, "axes": {"pose_error": value}, "frames": 2, "methods": [
            {"key": "3d_baseline", "label": "3D", "method": "3d_baseline", "prompts": "3d",
             "segmenter": "geometric", "counts": counts, "runtimes_ms": [1.0, 3.0],
             "removed": None}]}
    records = [rec("a", "0", 3, 1, 0), rec("b", "0", 1, 0, 3), rec("a", "0.1", 1, 1, 1)]
    pooled = pool(records, [(("pose_error", "0"),), (("pose_error", "0.1"),),
                            (("pose_error", "0.2"),)])
    assert [p["axes"] for p in pooled] == [{"pose_error": "0"}, {"pose_error": "0.1"}]
    row = pooled[0]["rows"][0]
    assert (row["full"]["tp"], row["full"]["fp"], row["full"]["fn"]) == (4, 1, 3)
    assert row["full"]["iou"] == pytest.approx(0.5) and row["frames"] == 4
    assert pooled[0]["scenarios"] == ["a", "b"] and pooled[0]["frames"] == 4


# --------------------------------------------------------------------------- end to end


@pytest.fixture(scope="module")
def tiny_sweep(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, object]:
    from sim.experiments.sensitivity import run_sensitivity

    d = tmp_path_factory.mktemp("vary")
    path = d / "boxes.toml"
    write_scenario(path, boxes_scenario_dict("boxes"))
    axes = parse_vary(["pose_error=0,0.3"])
    outcome = run_sensitivity([path], axes, d / "out", frames_per_scenario=2,
                              cache_dir=d / "cache", progress=False)
    return d, path, outcome


def test_sweep_writes_one_record_per_point(tiny_sweep) -> None:
    d, _, outcome = tiny_sweep
    assert len(outcome.ran) == 2 and not outcome.failed and not outcome.skipped
    out = d / "out"
    for v in ("0", "0.3"):
        rec = json.loads((out / "points" / "boxes" / f"pose_error={v}.json").read_text())
        assert rec["axes"] == {"pose_error": v} and rec["frames"] == 2
        positives = {m["counts"]["full"][0] + m["counts"]["full"][2] for m in rec["methods"]}
        assert len(positives) == 1  # every method scored on the same frames and truth
        assert (out / "tables" / f"pose_error={v}.md").is_file()
    data = json.loads((out / "sensitivity.json").read_text())
    assert len(data["records"]) == 2 and len(data["pooled"]) == 2
    assert (out / "curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    zero = json.loads((out / "points" / "boxes" / "pose_error=0.json").read_text())
    big = json.loads((out / "points" / "boxes" / "pose_error=0.3.json").read_text())
    assert zero["pose_error"]["translation_m"] == 0.0 and big["pose_error"]["translation_m"] > 0


def test_sigma_zero_point_equals_table_one(tiny_sweep) -> None:
    from sim.experiments.table1 import evaluate

    d, path, _ = tiny_sweep
    plain = evaluate([path], frames_per_scenario=2, cache_dir=d / "cache", progress=False)
    rec = json.loads((d / "out" / "points" / "boxes" / "pose_error=0.json").read_text())
    by_key = {m["key"]: m for m in rec["methods"]}
    # Table I's rows, and the temporal row that every sweep adds
    assert list(by_key) == [r["key"] for r in plain["rows"]] + ["lasersam_3d_temporal"]
    for row in plain["rows"]:
        assert [row["full"][k] for k in ("tp", "fp", "fn")] == by_key[row["key"]]["counts"]["full"]


def test_rerun_does_no_work_and_a_lost_record_comes_back_identical(tiny_sweep) -> None:
    from sim.experiments.sensitivity import run_sensitivity

    d, path, _ = tiny_sweep
    axes = parse_vary(["pose_error=0,0.3"])
    again = run_sensitivity([path], axes, d / "out", frames_per_scenario=2,
                            cache_dir=d / "cache", progress=False)
    assert not again.ran and len(again.skipped) == 2
    rec_path = d / "out" / "points" / "boxes" / "pose_error=0.3.json"
    before = json.loads(rec_path.read_text())
    rec_path.unlink()
    redo = run_sensitivity([path], axes, d / "out", frames_per_scenario=2,
                           cache_dir=d / "cache", progress=False)
    assert [j.point for j in redo.ran] == [(("pose_error", "0.3"),)]
    after = json.loads(rec_path.read_text())
    assert [m["counts"] for m in after["methods"]] == [m["counts"] for m in before["methods"]]
    assert after["pose_error"] == before["pose_error"]
    # another frame count is another sweep: the record is stale and runs again (on a copy)
    shutil.copytree(d / "out", d / "stale")
    other = run_sensitivity([path], parse_vary(["pose_error=0"]), d / "stale",
                            frames_per_scenario=1, cache_dir=d / "cache", progress=False)
    assert len(other.ran) == 1


def test_eval_cli_vary(tiny_sweep, capsys: pytest.CaptureFixture[str]) -> None:
    from sim.cli import main

    d, path, _ = tiny_sweep
    out = d / "cli"
    rc = main(["eval", str(path), "--vary", "intensity_noise=0,1", "--frames-per-scenario", "1",
               "--out", str(out), "--cache-dir", str(d / "cache"), "--no-progress"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "| intensity_noise | frames |" in text and "| 1 | 1 |" in text
    assert sorted(p.name for p in (out / "points" / "boxes").iterdir()) == [
        "intensity_noise=0.json", "intensity_noise=1.json"]
    rc = main(["eval", str(path), "--vary", "pose_error=oops", "--out", str(out)])
    assert rc == 2 and "not a number" in capsys.readouterr().err


def test_process_pool_gives_the_serial_numbers(tiny_sweep) -> None:
    """Two spawned workers, points finishing in any order: the records of the serial run."""
    from sim.experiments.sensitivity import run_sensitivity

    d, path, _ = tiny_sweep
    par = run_sensitivity([path], parse_vary(["pose_error=0,0.3"]), d / "par",
                          frames_per_scenario=2, cache_dir=d / "cache", progress=False,
                          workers=2)
    assert len(par.ran) == 2 and not par.failed
    for v in ("0", "0.3"):
        a = json.loads((d / "out" / "points" / "boxes" / f"pose_error={v}.json").read_text())
        b = json.loads((d / "par" / "points" / "boxes" / f"pose_error={v}.json").read_text())
        assert [m["counts"] for m in a["methods"]] == [m["counts"] for m in b["methods"]]


def test_method_rows_join_every_point_and_its_digest(tmp_path: Path) -> None:
    from sim.experiments.sensitivity.driver import make_point_jobs
    from sim.experiments.sensitivity.points import table_methods
    from sim.experiments.table1 import TABLE_METHODS

    rows = table_methods(None, ("dufomap", "pkg.mod:make"))
    assert [r.key for r in rows[: len(TABLE_METHODS)]] == [m.key for m in TABLE_METHODS]
    n = len(TABLE_METHODS)
    assert rows[n].key == "lasersam_3d_temporal"  # the temporal row joins every sweep
    assert [r.detector for r in rows[n + 1:]] == ["dufomap", "pkg.mod:make"]
    path = write_scenario(tmp_path / "boxes.toml", boxes_scenario_dict("boxes"))
    kw = dict(frames_per_scenario=1, seed=None, clutter_filter=True, segmenter=None,
              checkpoint=None)
    axes = parse_vary(["pose_error=0"])
    plain = make_point_jobs([path], axes, **kw)
    with_method = make_point_jobs([path], axes, **kw, detectors=("dufomap",))
    assert with_method[0].detectors == ("dufomap",)
    assert with_method[0].digest != plain[0].digest  # a record without the row is stale


def test_icp_tells_its_own_covariance_only_when_the_scenario_asks() -> None:
    from sim.experiments.table1.frames import EvalFrame
    from sim.robot.registration import Localizer

    rng = np.random.default_rng(1)  # a box corner: floor and two walls, every direction seen
    floor = np.c_[rng.uniform(0, 10, (3000, 2)), np.zeros(3000)]
    wall_x = np.c_[rng.uniform(0, 10, 2000), np.zeros(2000), rng.uniform(0, 5, 2000)]
    wall_y = np.c_[np.zeros(2000), rng.uniform(0, 10, 2000), rng.uniform(0, 5, 2000)]
    world = np.vstack([floor, wall_x, wall_y])
    frame = EvalFrame(0, 0.0, 0.0, np.eye(4), 0)
    live = PointCloud(world + rng.normal(0, 0.005, world.shape), np.ones(len(world), np.float32))
    told = {}
    for option in ("none", "localization"):
        loc = Localizer(np.eye(4)[None], lambda k: world, np.eye(4))
        p = SweepPerturbation(3, "corner", "icp", 0.0, 4095.0, loc, oracle=True,
                              pose_uncertainty=option)
        p.sensor_pose(frame, np.eye(4), live)
        assert p.icp_fallbacks == 0
        told[option] = p.told()
    assert told["none"] == {}  # not even the oracle flag tells ICP anything
    assert set(told["localization"]) == {"pose_cov"}
    P = told["localization"]["pose_cov"]  # the sensor frame's (x, y, yaw) covariance
    assert P.shape == (3, 3) and np.allclose(P, P.T) and np.all(np.linalg.eigvalsh(P) > 0)
    sm, sd = np.sqrt(np.linalg.eigvalsh(P[:2, :2])[-1]), np.rad2deg(np.sqrt(P[2, 2]))
    assert 5e-4 < sm < 0.01 and 2e-3 < sd < 0.1  # millimetres, hundredths of a degree


def test_the_sam_rows_segmenter_is_theirs_whatever_rows_follow() -> None:
    """--segmenter with --method: the shared segmenter is built from the SAM rows' spec, not
    from the last row (a plugin's, geometric), which made the MobileSAM rows run geometric."""
    from sim.experiments.sensitivity.points import segmenter_spec, table_methods

    methods = table_methods("mobile_sam", ("dufomap",), False)
    assert methods[-1].segmenter != "mobile_sam"  # the plugin's row comes last
    spec = segmenter_spec(methods, "mobile_sam")
    assert spec.segmenter == "mobile_sam" and spec.key == "lasersam_sam_pixel"
