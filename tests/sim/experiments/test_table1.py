"""Open-loop Table I evaluation: frames, tallies, table writers, and an end-to-end tiny run."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scenario_factories import boxes_scenario_dict, write_scenario

from lasersam.config import LaserSAMConfig
from sim.experiments.paper_table import (
    PAPER_TABLE_I,
    format_markdown,
    format_removed_markdown,
    paper_figures,
    write_tables,
)
from sim.experiments.table1 import (
    TABLE_METHODS,
    EvaluationError,
    MethodTally,
    poses_along,
    sam_methods,
    select_evenly,
)


def _pose(x: float, y: float, yaw: float) -> np.ndarray:
    T = np.eye(4)
    c, s = np.cos(yaw), np.sin(yaw)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:2, 3] = x, y
    return T


# --------------------------------------------------------------------------- frames
def test_select_evenly_takes_bin_midpoints() -> None:
    assert select_evenly(100, 4).tolist() == [12, 37, 62, 87]
    assert select_evenly(3, 10).tolist() == [0, 1, 2]
    with pytest.raises(EvaluationError):
        select_evenly(10, 0)


def test_poses_along_interpolates_between_vertices() -> None:
    # vertices at x = 0, 1, 2 heading +x, then a vertex at (2, 1) heading +y (90 deg)
    V = np.stack([_pose(0, 0, 0), _pose(1, 0, 0), _pose(2, 0, 0), _pose(2, 1, np.pi / 2)])
    P = poses_along(V, np.array([0.5, 2.5, -1.0, 99.0]))
    assert P[0][:3, 3] == pytest.approx([0.5, 0.0, 0.0])
    assert P[1][:3, 3] == pytest.approx([2.0, 0.5, 0.0])
    # halfway between yaw 0 and 90 deg: slerp gives 45 deg
    assert np.arctan2(P[1][1, 0], P[1][0, 0]) == pytest.approx(np.pi / 4)
    assert P[2][:3, 3] == pytest.approx([0.0, 0.0, 0.0])  # clipped to the start
    assert P[3][:3, 3] == pytest.approx([2.0, 1.0, 0.0])  # clipped to the end
    for T in P:
        assert T[:3, :3] @ T[:3, :3].T == pytest.approx(np.eye(3))


def test_poses_along_skips_repeated_vertices_and_rejects_static() -> None:
    V = np.stack([_pose(0, 0, 0), _pose(0, 0, 0), _pose(4, 0, 0)])
    assert poses_along(V, np.array([1.0]))[0][:3, 3] == pytest.approx([1.0, 0, 0])
    with pytest.raises(EvaluationError, match="do not move"):
        poses_along(np.stack([_pose(1, 1, 0)] * 3), np.array([0.0]))
    with pytest.raises(EvaluationError):
        poses_along(np.eye(4)[None], np.array([0.0]))


# --------------------------------------------------------------------------- methods, tallies
def test_method_specs_cover_table_one() -> None:
    assert [m.key for m in TABLE_METHODS] == [
        "pixel_baseline",
        "lasersam_pixel",
        "3d_baseline",
        "lasersam_3d_paper",
        "lasersam_3d",
    ]
    paper = TABLE_METHODS[3].config(LaserSAMConfig())
    assert (paper.visibility.enabled, paper.visibility.removed, paper.large_masks) == (
        False, False, "reject")
    new = TABLE_METHODS[4].config(LaserSAMConfig())
    assert (new.visibility.enabled, new.visibility.removed, new.large_masks) == (
        True, True, "cut")
    base = LaserSAMConfig(iou_threshold=0.75)
    cfg = TABLE_METHODS[1].config(base)
    assert (cfg.method, cfg.prompts, cfg.segmenter, cfg.iou_threshold) == (
        "lasersam",
        "pixel",
        "geometric",
        0.75,
    )
    sam_pix, sam_3d = sam_methods("sam_vit_b")
    cfg = sam_3d.config(base, "/tmp/ckpt.pth")
    assert (cfg.segmenter, cfg.checkpoint, cfg.prompts) == ("sam_vit_b", "/tmp/ckpt.pth", "3d")
    assert sam_pix.prompts == "pixel"
    assert base.method == "lasersam" and base.prompts == "3d"  # the base is not modified


def test_tally_pools_counts_then_ratios() -> None:
    t = MethodTally()
    t.add("full", {"tp": 3, "fp": 1, "fn": 0})
    t.add("full", {"tp": 1, "fp": 0, "fn": 5})  # IoU 3/4 and 1/6 per frame; pooled 4/10
    t.add("corridor", {"tp": 0, "fp": 0, "fn": 0})
    t.runtimes_ms += [10.0, 14.0]
    row = t.row(TABLE_METHODS[3], "geometric")
    assert row["full"]["iou"] == pytest.approx(4 / 10)
    assert row["full"]["precision"] == pytest.approx(4 / 5)
    assert row["full"]["recall"] == pytest.approx(4 / 9)
    assert row["corridor"]["iou"] is None and row["corridor"]["precision"] is None
    assert row["runtime_ms"]["mean"] == pytest.approx(12.0)
    assert row["runtime_ms"]["std"] == pytest.approx(np.sqrt(8.0))  # sample std of 10, 14
    other = MethodTally()
    other.add("full", {"tp": 6, "fp": 0, "fn": 0})
    t.merge(other)
    assert t.counts["full"] == [10, 1, 5]
    assert TABLE_METHODS[0] and t.row(TABLE_METHODS[0], "geometric")["segmenter"] == "-"
    assert row["removed"] is None  # no removed-object truth: n/a
    t.add_removed({"tp": 2, "fp": 2, "fn": 0})
    assert t.row(TABLE_METHODS[4], "geometric")["removed"]["iou"] == pytest.approx(0.5)


def test_removed_row_says_na_without_truth() -> None:
    t = MethodTally()
    t.add("full", {"tp": 1, "fp": 0, "fn": 0})
    md = format_removed_markdown([t.row(m, "geometric") for m in TABLE_METHODS])
    assert md.count("n/a |") == 2 * 4  # the two LaserSAM rows with removed on, 4 cells each
    assert "paper: no visibility" not in md
    t.add_removed({"tp": 1, "fp": 1, "fn": 2})
    md = format_removed_markdown([t.row(TABLE_METHODS[4], "geometric")])
    assert "| 25.0% | 50.0% | 33.3% | 1 / 1 / 2 |" in md


# --------------------------------------------------------------------------- table writers
def test_paper_table_one_figures() -> None:
    # hand-copied from paper/lasersam.tex, Table I
    assert PAPER_TABLE_I["lasersam_3d"].full == (0.733, 0.865, 0.828)
    assert PAPER_TABLE_I["lasersam_3d"].corridor == (0.804, 0.944, 0.845)
    assert PAPER_TABLE_I["3d_baseline"].runtime_ms == (80.6, 13.2)
    assert PAPER_TABLE_I["pixel_baseline"].full[0] == 0.137
    assert paper_figures("lasersam_sam_3d")["full"]["iou"] == 0.733
    assert paper_figures("something_else") is None


def _fake_result() -> dict:
    t = MethodTally()
    t.add("full", {"tp": 3, "fp": 1, "fn": 0})
    t.add("corridor", {"tp": 3, "fp": 0, "fn": 0})
    t.runtimes_ms += [5.0, 7.0]
    rows = [t.row(m, "geometric") for m in TABLE_METHODS]
    return {
        "rows": rows,
        "scenarios": {"demo": {"frames": 2, "rows": rows}},
        "frames": 2,
        "settings": {"frames_per_scenario": 2},
        "notes": ["a note"],
    }


def test_write_tables(tmp_path: Path) -> None:
    md, js = write_tables(_fake_result(), tmp_path)
    text = md.read_text()
    assert ("| LaserSAM with 3D Difference Prompts (paper: no visibility) | geometric | 2 "
            "| 75.0% (73.3%) |") in text
    assert "6.0 ± 1.4 (356.2 ± 30.9)" in text
    assert "## demo (2 frames)" in text and "a note" in text
    assert text.count("| 3 / 1 / 0 |") == 5  # per-scenario rows carry the pooled counts
    data = json.loads(js.read_text())
    assert [r["key"] for r in data["rows"]] == [m.key for m in TABLE_METHODS]
    assert data["rows"][2]["paper"]["full"]["precision"] == 0.955
    assert data["rows"][0]["corridor"]["iou"] == 1.0
    assert format_markdown(_fake_result()).count("| Pixel Difference Baseline |") == 2


# --------------------------------------------------------------------------- end to end
def _boxes(name: str, changes: bool = True) -> dict:
    return boxes_scenario_dict(name, beams=64, columns=512, changes=changes)


@pytest.fixture(scope="module")
def tiny_eval(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, list[Path], Path]:
    from sim.experiments.table1 import evaluate

    d = tmp_path_factory.mktemp("eval")
    changed = d / "boxes.toml"
    write_scenario(changed, _boxes("boxes"))
    unchanged = d / "same.toml"
    write_scenario(unchanged, _boxes("same", changes=False))
    result = evaluate(
        [changed, unchanged], frames_per_scenario=3, cache_dir=d / "cache", progress=False
    )
    return result, [changed, unchanged], d


def test_eval_end_to_end_counts(tiny_eval: tuple[dict, list[Path], Path]) -> None:
    result, _, _ = tiny_eval
    assert result["frames"] == 6
    assert [r["key"] for r in result["rows"]] == [m.key for m in TABLE_METHODS]
    boxes = {r["key"]: r for r in result["scenarios"]["boxes"]["rows"]}
    same = {r["key"]: r for r in result["scenarios"]["same"]["rows"]}
    positives = {r["full"]["tp"] + r["full"]["fn"] for r in boxes.values()}
    assert len(positives) == 1 and positives.pop() > 0  # same truth for every method, box seen
    for key, r in boxes.items():
        assert r["frames"] == 3 and r["runtime_ms"]["n"] == 3
        c, f = r["corridor"], r["full"]
        assert c["tp"] <= f["tp"] and c["fp"] <= f["fp"] and c["fn"] <= f["fn"]
        assert same[key]["full"]["tp"] == same[key]["full"]["fn"] == 0  # nothing changed
        pooled = next(p for p in result["rows"] if p["key"] == key)
        for view in ("full", "corridor"):
            for n in ("tp", "fp", "fn"):
                assert pooled[view][n] == r[view][n] + same[key][view][n]
    # the new box is 3 m+ from any map point: the 3D detectors find it
    assert boxes["3d_baseline"]["full"]["tp"] > 0
    assert boxes["lasersam_3d"]["full"]["recall"] > 0.5


def test_eval_cli_writes_tables(
    tiny_eval: tuple[dict, list[Path], Path], capsys: pytest.CaptureFixture[str]
) -> None:
    from sim.cli import main

    _, paths, d = tiny_eval
    out = d / "out"
    rc = main(
        [
            "eval",
            str(paths[0]),
            "--out",
            str(out),
            "--frames-per-scenario",
            "2",
            "--cache-dir",
            str(d / "cache"),
            "--no-progress",
        ]
    )
    assert rc == 0
    text = (out / "table.md").read_text()
    for m in TABLE_METHODS:
        assert f"| {m.label} |" in text
    data = json.loads((out / "table.json").read_text())
    assert data["frames"] == 2 and data["rows"][3]["paper"]["full"]["iou"] == 0.733
    assert "wrote" in capsys.readouterr().out


def test_eval_cli_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from sim.cli import main

    rc = main(["eval", str(tmp_path / "missing.toml"), "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2 and "missing.toml" in err and len(err.strip().splitlines()) == 1
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[route]\nwaypoints = [[0.0, 0.0]]\n')
    rc = main(["eval", str(bad), "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2 and "route.waypoints" in err and len(err.strip().splitlines()) == 1
    rc = main(["eval", str(bad), "--out", str(tmp_path), "--frames-per-scenario", "-1"])
    assert rc == 2
    rc = main(["eval", str(bad), "--checkpoint", "x.pth", "--out", str(tmp_path)])
    assert rc == 2 and "--segmenter" in capsys.readouterr().err


def test_frames_never_stand_inside_a_change(tiny_eval: tuple[dict, list[Path], Path]) -> None:
    from sim.config import load_scenario
    from sim.experiments.table1 import ScenarioEvaluator, make_frames
    from sim.teach.cache import load_or_teach

    _, paths, d = tiny_eval
    sc = load_scenario(paths[0])
    teach, cached = load_or_teach(sc, cache_dir=d / "cache")
    assert cached
    ev = ScenarioEvaluator(sc, teach, TABLE_METHODS[:1])
    # box change at (4, 0), radius 0.86 (scale 2); vehicle half-diagonal hypot(1.52, 1.38) / 2
    # = 1.026, clearance 0.3: blocked while the centre is within 2.186 m of (4, 0)
    assert not ev.is_clear(_pose(4.0, 0.0, 0.0), 0.0)
    assert not ev.is_clear(_pose(1.9, 0.0, 0.0), 0.0)
    assert ev.is_clear(_pose(1.7, 0.0, 0.0), 0.0)
    assert ev.is_clear(_pose(4.0, 2.3, 0.0), 0.0)
    frames = make_frames(teach, sc, 0, ev.is_clear)
    xs = np.array([f.T_world_vehicle[0, 3] for f in frames])
    assert len(frames) > 50 and not np.any(np.abs(xs - 4.0) < 2.186 - 0.05)
    assert all(f.vertex == teach.nearest_vertex(f.T_world_vehicle[:2, 3]) for f in frames)
    assert np.diff([f.s for f in frames]).min() == pytest.approx(0.1)  # LiDAR rate at 1 m/s


def test_corridor_is_the_route_ahead_of_the_frame(tiny_eval: tuple[dict, list[Path], Path]) -> None:
    from sim.config import load_scenario
    from sim.experiments.table1 import ScenarioEvaluator
    from sim.teach.cache import load_or_teach

    _, paths, d = tiny_eval
    sc = load_scenario(paths[1])
    teach, _ = load_or_teach(sc, cache_dir=d / "cache")
    ev = ScenarioEvaluator(sc, teach, TABLE_METHODS[:1])
    # route (-6, 0) -> (6, 0); q_max 2.5 m, window 14 m; the robot at x = -2 (s = 4 m)
    T_ws = _pose(-2.0, 0.0, 0.0)
    world = np.array([[0.0, 1.0], [0.0, 2.4], [0.0, 2.6], [-3.0, 0.0], [5.9, 0.0], [1.0, 0.0]])
    xyz = np.column_stack([world - [-2.0, 0.0], np.zeros(len(world))])  # sensor frame
    in_view = np.array([True, True, True, True, True, False])
    got = ev.in_corridor(xyz, in_view, T_ws, robot_s=4.0)
    assert got.tolist() == [True, True, False, False, True, False]


def test_eval_with_sam_rows(tiny_eval: tuple[dict, list[Path], Path]) -> None:
    torch = pytest.importorskip("torch")
    pytest.importorskip("segment_anything")
    from lasersam.segmenters.sam import build_tiny_sam
    from sim.experiments.table1 import evaluate

    _, paths, d = tiny_eval
    ckpt = d / "tiny_sam.pth"
    torch.manual_seed(0)
    torch.save(build_tiny_sam().state_dict(), ckpt)
    result = evaluate(
        [paths[0]],
        frames_per_scenario=1,
        segmenter="sam_tiny",
        checkpoint=str(ckpt),
        cache_dir=d / "cache",
        progress=False,
    )
    keys = [r["key"] for r in result["rows"]]
    assert keys[-2:] == ["lasersam_sam_pixel", "lasersam_sam_3d"]
    sam_rows = result["rows"][-2:]
    assert all(r["segmenter"] == "sam_tiny" and r["frames"] == 1 for r in sam_rows)
    truth = result["rows"][0]["full"]["tp"] + result["rows"][0]["full"]["fn"]
    assert all(r["full"]["tp"] + r["full"]["fn"] == truth for r in sam_rows)


def test_eval_missing_checkpoint_fails_before_teach(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("segment_anything")
    from sim.cli import main

    sc = tmp_path / "s.toml"
    write_scenario(sc, _boxes("s", changes=False))
    rc = main(
        [
            "eval",
            str(sc),
            "--segmenter",
            "sam_vit_b",
            "--checkpoint",
            str(tmp_path / "nope.pth"),
            "--out",
            str(tmp_path),
            "--cache-dir",
            str(tmp_path / "cache"),
        ]
    )
    err = capsys.readouterr().err
    assert rc == 2 and "nope.pth" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "cache").exists() or not any((tmp_path / "cache").iterdir())


def test_eval_is_deterministic(tiny_eval: tuple[dict, list[Path], Path]) -> None:
    from sim.experiments.table1 import evaluate

    result, paths, d = tiny_eval
    again = evaluate(paths, frames_per_scenario=3, cache_dir=d / "cache", progress=False)

    def figures(res: dict) -> list:
        return [{k: v for k, v in r.items() if k != "runtime_ms"} for r in res["rows"]]

    assert figures(again) == figures(result)


def test_clutter_filter_spares_false_alarms_only(tiny_eval: tuple[dict, list[Path], Path]) -> None:
    from sim.experiments.table1 import evaluate

    _, _, d = tiny_eval
    snowy = d / "snowy.toml"
    write_scenario(snowy, {**_boxes("snowy"), "weather": {
        "kind": "snow", "returns_per_scan": 3000, "max_range_m": 6.0}})
    on, off = (
        evaluate(
            [snowy], frames_per_scenario=2, cache_dir=d / "cache", progress=False, clutter_filter=f
        )["rows"]
        for f in (True, False)
    )
    for a, b in zip(on, off, strict=True):
        # the same scans (same seed): the same changed points to find; flakes are never changed
        assert a["full"]["tp"] + a["full"]["fn"] == b["full"]["tp"] + b["full"]["fn"]
    by_key_on = {r["key"]: r for r in on}
    by_key_off = {r["key"]: r for r in off}
    # the 3D baseline calls every flake off the map "changed" unless the flakes are filtered
    assert by_key_on["3d_baseline"]["full"]["fp"] < by_key_off["3d_baseline"]["full"]["fp"]


def test_eval_prefilter_is_the_scenarios_declutter(
        tiny_eval: tuple[dict, list[Path], Path]) -> None:
    """The evaluator drops what the scenario's ``[declutter]`` method calls clutter, as the loop."""
    from sim.config import load_scenario
    from sim.experiments.table1 import ScenarioEvaluator, make_frames
    from sim.teach.cache import load_or_teach

    _, _, d = tiny_eval
    kept = {}
    for method in ("none", "isolated", "dlior"):
        path = d / f"wet_{method}.toml"
        write_scenario(path, {**_boxes("wet"), "declutter": {"method": method}, "weather": {
            "kind": "snow", "returns_per_scan": 3000, "max_range_m": 6.0}})
        sc = load_scenario(path)
        teach, _ = load_or_teach(sc, cache_dir=d / "cache")
        ev = ScenarioEvaluator(sc, teach, TABLE_METHODS[:1])
        ev.run_frame(make_frames(teach, sc, 1, ev.is_clear)[0])
        scan, keep, _ = ev.last_frame
        kept[method] = (scan, keep)
    scan, keep = kept["none"]
    assert keep.tolist() == list(range(len(scan)))  # "none": every return reaches the detector
    scan, keep = kept["dlior"]
    dropped = np.setdiff1d(np.arange(len(scan)), keep)
    # dlior drops only weak (< intensity_max 60 counts) returns nearer than max_range_m 10 m
    # (snow flakes here: 6 m at most), and some of the 3000 flakes
    assert 0 < len(dropped) <= 3000
    assert np.all(scan.intensity[dropped] < 60.0) and np.all(scan.range[dropped] < 10.0)
    # the same scan (same seed) with the first filter drops another set
    scan_i, keep_i = kept["isolated"]
    assert len(scan_i) == len(scan) and keep_i.tolist() != keep.tolist()


def test_ablation_rows_span_cuts_and_visibility_for_each_segmenter() -> None:
    from lasersam import LaserSAMConfig
    from sim.experiments.table1 import TABLE_METHODS, ablation_methods

    rows = ablation_methods(["geometric", "mobile_sam", "geometric"])
    # (3 cuts x 2 visibility + no self-check) x 2 segmenters
    assert len(rows) == 14 and len({r.key for r in rows}) == 14
    base = LaserSAMConfig()
    cfg = {r.key: r.config(base) for r in rows}
    # the default row is the ablation's "every mask cut, visibility on" with geometric
    default = next(m for m in TABLE_METHODS if m.key == "lasersam_3d").config(base)
    assert cfg["ablation_geometric_cut_all_vis"] == default
    off = cfg["ablation_mobile_sam_no_cut_no_vis"]
    assert off.segmenter == "mobile_sam" and off.large_masks == "reject"
    assert not off.visibility.enabled and not off.keep_3d_evidence
    assert cfg["ablation_geometric_cut_large_vis"].cut_masks == "large"
    blind = cfg["ablation_mobile_sam_no_self_check"]
    assert not blind.self_check.enabled and blind.model_copy(
        update={"self_check": base.self_check}) == cfg["ablation_mobile_sam_cut_all_vis"]


def test_eval_with_the_camera_at_the_vertex(tiny_eval: tuple[dict, list[Path], Path]) -> None:
    from sim.experiments.table1 import evaluate

    live, paths, d = tiny_eval
    vertex = evaluate(paths[:1], frames_per_scenario=3, cache_dir=d / "cache", progress=False,
                      camera_at="vertex")
    assert vertex["settings"]["camera_at"] == "vertex" and live["settings"]["camera_at"] == "live"
    rows_live = {r["key"]: r for r in live["scenarios"]["boxes"]["rows"]}
    rows_vertex = {r["key"]: r for r in vertex["scenarios"]["boxes"]["rows"]}
    for key, r in rows_vertex.items():  # scored over the live camera's view: the same points
        for view in ("full", "corridor"):
            a, b = r[view], rows_live[key][view]
            assert a["tp"] + a["fn"] == b["tp"] + b["fn"]
    # the box is still found from the vertex camera
    assert rows_vertex["3d_baseline"]["full"]["tp"] > 0
    assert rows_vertex["lasersam_3d"]["full"]["recall"] > 0.5
    with pytest.raises(EvaluationError, match="camera_at must be 'live' or 'vertex'"):
        evaluate(paths[:1], frames_per_scenario=1, cache_dir=d / "cache", progress=False,
                 camera_at="sensor")


def test_eval_hands_the_detectors_nothing_of_the_truth(tiny_eval, monkeypatch) -> None:
    """Issue 33, item 7: no labels, no truth, no sigma reach a detector in eval (the sweep's
    injected sigma only with --pose-oracle, tested in test_sensitivity)."""
    from lasersam import LaserSAM
    from sim.experiments.table1 import evaluate

    _, paths, d = tiny_eval
    calls = []
    original = LaserSAM.detect

    def spy(self, map_cloud, live_cloud, T_cam_map, T_cam_live, *args, **kwargs):
        calls.append((map_cloud.labels, live_cloud.labels, kwargs))
        return original(self, map_cloud, live_cloud, T_cam_map, T_cam_live, *args, **kwargs)

    monkeypatch.setattr(LaserSAM, "detect", spy)
    evaluate(paths[:1], frames_per_scenario=1, cache_dir=d / "cache", progress=False)
    assert len(calls) == len(TABLE_METHODS)  # one frame, every row (baselines: LaserSAM too)
    for map_labels, live_labels, kw in calls:
        assert map_labels is None and live_labels is None
        assert set(kw) <= {"map_key", "no_return_dirs", "T_world_map"}, set(kw)
