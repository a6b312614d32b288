"""Teach pass: voxel submaps by hand, a tiny real teach drive, record round trip, CLI."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scenario_factories import tiny_scenario_dict, write_tiny_scenario

from sim.cli import main
from sim.config import parse_scenario
from sim.teach.drive import run_teach
from sim.teach.record import FORMAT_VERSION, TeachRecord, TeachRecordError
from sim.teach.submap import Submaps, voxel_downsample, voxel_downsample_labelled
from sim.world.build import build_world


def test_voxel_downsample_means_by_hand() -> None:
    xyz = np.array([[0.01, 0.0, 0.0], [0.09, 0.0, 0.0], [0.15, 0.05, 0.05], [-0.05, 0.0, 0.0]])
    inten = np.array([1.0, 3.0, 5.0, 7.0])
    p, i = voxel_downsample(xyz, inten, 0.1)
    assert p.dtype == np.float32 and i.dtype == np.float32
    got = {tuple(np.round(a.astype(float), 4).tolist()): float(b)
           for a, b in zip(p, i, strict=True)}
    assert got == {(0.05, 0.0, 0.0): 2.0, (0.15, 0.05, 0.05): 5.0, (-0.05, 0.0, 0.0): 7.0}
    with pytest.raises(ValueError, match="voxel_m"):
        voxel_downsample(xyz, inten, 0.0)


def test_submaps_are_in_the_vertex_frame() -> None:
    # vertex 0 at the origin, vertex 1 at x = 1 turned 90 deg left; sensor 0.843 m up
    T0, T1 = np.eye(4), np.eye(4)
    T1[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    T1[0, 3] = 1.0
    T_vs = np.eye(4)
    T_vs[2, 3] = 0.843
    one = np.array([[2.0, 0.0, 0.0]])  # 2 m ahead of the sensor
    scans = [(one, np.array([10.0])), (one, np.array([20.0]))]
    maps = Submaps(np.stack([T0, T1]), T_vs, scans, neighbours=1, voxel_m=0.05)
    p0 = {tuple(np.round(a.astype(float), 3).tolist()) for a in maps[0][0]}
    # vertex 1's point lies at world (1, 2): in vertex 0's frame (1, 2, 0.843)
    assert p0 == {(2.0, 0.0, 0.843), (1.0, 2.0, 0.843)}
    p1 = {tuple(np.round(a.astype(float), 3).tolist()) for a in maps[1][0]}
    # vertex 0's point at world (2, 0) is 1 m ahead of vertex 1 in world x, i.e. to its right:
    # x1 = dy = 0, y1 = -dx = -1
    assert p1 == {(2.0, 0.0, 0.843), (0.0, -1.0, 0.843)}
    none = Submaps(np.stack([T0, T1]), T_vs, scans, neighbours=0, voxel_m=0.05)
    assert len(none[0][0]) == 1


@pytest.fixture(scope="module")
def tiny_records() -> tuple[TeachRecord, TeachRecord]:
    sc = parse_scenario(tiny_scenario_dict())
    return run_teach(sc, progress=False), run_teach(sc, progress=False)


def test_teach_records_keyframes_along_the_route(tiny_records) -> None:
    rec, _ = tiny_records
    assert rec.manifest["reached_goal"]
    assert rec.num_vertices >= 4
    gaps = np.linalg.norm(np.diff(rec.vertex_xy, axis=0), axis=1)
    assert np.allclose(gaps, 1.0, atol=0.06)  # keyframe_spacing_m = 1
    assert np.abs(rec.vertex_xy[:, 1]).max() < 0.05  # straight route along y = 0
    assert rec.vertex_xy[0, 0] == pytest.approx(-4.0, abs=0.05)
    assert np.allclose(rec.T_vehicle_sensor[:3, 3], [0, 0, 0.843])
    for k in range(rec.num_vertices):
        xyz, inten = rec.submap(k)
        assert xyz.dtype == np.float32 and len(xyz) == len(inten) > 0
        assert len(rec.keyframe(k)[0]) > 0
    # the static cone duplicate at (s=3, q=3) = world (-1, 3) is seen, where it stands
    w = build_world(parse_scenario(tiny_scenario_dict()), "teach")
    cone = next(i for i in w.info.instances if i.cls == "cone")
    assert np.allclose(cone.xy, (-1.0, 3.0))
    k = rec.nearest_vertex((-1.0, 0.0))
    xyz, _ = rec.submap(k)  # vertex frame
    world = xyz.astype(float) @ rec.vertex_poses[k][:3, :3].T + rec.vertex_poses[k][:3, 3]
    near = world[(np.linalg.norm(world[:, :2] - cone.xy, axis=1) < 1.0) & (world[:, 2] > 0.1)]
    assert len(near) > 0  # points above the ground within 1 m of the cone lie on the cone
    assert np.all(np.linalg.norm(near[:, :2] - cone.xy, axis=1) < 0.25)
    assert rec.manifest["sim_time_s"] > 0 and rec.manifest["teach_hash"]


def test_same_scenario_same_seed_same_scans(tiny_records) -> None:
    a, b = tiny_records
    for name in TeachRecord.ARRAY_FIELDS:
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


def test_save_load_round_trip(tiny_records, tmp_path: Path) -> None:
    rec, _ = tiny_records
    rec.save(tmp_path / "t")
    back = TeachRecord.load(tmp_path / "t")
    for name in TeachRecord.ARRAY_FIELDS:
        a, b = getattr(rec, name), getattr(back, name)
        assert a.dtype == b.dtype and np.array_equal(a, b), name
    assert back.manifest["scenario"] == "tiny"
    assert back.manifest["format_version"] == FORMAT_VERSION == 4
    for k in range(rec.num_vertices):  # submaps rebuilt from the stored keyframes: identical
        for a, b in zip(rec.submap(k), back.submap(k), strict=True):
            assert a.dtype == b.dtype and np.array_equal(a, b)
        assert np.array_equal(rec.submap_instances(k), back.submap_instances(k))
    assert back.nearest_vertex((-4.2, 0.3)) == 0
    assert back.nearest_vertex(tuple(rec.vertex_xy[-1] + 0.2)) == rec.num_vertices - 1
    assert not list((tmp_path / "t").glob(".*"))  # no temp files left behind
    with pytest.raises(IndexError):
        back.submap(rec.num_vertices)


def test_voxel_labels_take_the_most_frequent_instance() -> None:
    xyz = np.array([[0.01, 0, 0], [0.02, 0, 0], [0.03, 0, 0], [0.51, 0, 0], [0.52, 0, 0]])
    p, i, lab = voxel_downsample_labelled(xyz, np.arange(5.0), np.array([5, 3, 3, 7, 2]), 0.1)
    assert np.array_equal(p, voxel_downsample(xyz, np.arange(5.0), 0.1)[0])
    assert lab.dtype == np.int32 and lab.tolist() == [3, 2]  # 3 twice; a 7/2 tie -> 2


def test_voxel_labels_span_the_int32_range() -> None:
    xyz = np.array([[0.01, 0, 0], [0.02, 0, 0], [0.03, 0, 0], [0.51, 0, 0], [0.52, 0, 0]])
    ids = np.array([2**31 - 1, -(2**31), -(2**31), 7, 2])
    _, _, lab = voxel_downsample_labelled(xyz, np.arange(5.0), ids, 0.1)
    assert lab.tolist() == [-(2**31), 2]
    with pytest.raises(ValueError, match="int32"):
        voxel_downsample_labelled(xyz, np.arange(5.0), ids * 4, 0.1)


def test_submap_instances_follow_their_points() -> None:
    T_vs = np.eye(4)
    pts = np.array([[2.0, 0.0, 0.0], [4.0, 0.0, 0.0]])
    maps = Submaps(np.stack([np.eye(4)] * 2), T_vs, [(pts, np.ones(2))] * 2, neighbours=1,
                   voxel_m=0.05, instances=[np.array([0, 7]), np.array([0, 7])])
    xyz, _ = maps[0]
    assert len(xyz) == 2 and maps.instances(0)[np.argmax(xyz[:, 0])] == 7
    assert maps.instances(0)[np.argmin(xyz[:, 0])] == 0


def test_teach_keyframes_carry_the_objects_instances(tiny_records) -> None:
    rec, _ = tiny_records
    world = build_world(parse_scenario(tiny_scenario_dict()), "teach")
    cone = next(i.id for i in world.info.instances if i.cls == "cone")
    assert len(rec.keyframe_instance) == len(rec.keyframe_xyz)
    seen = np.concatenate([rec.submap_instances(k) for k in range(rec.num_vertices)])
    assert cone in set(seen.tolist()) and 0 in set(seen.tolist())  # the cone and the ground


def test_load_rejects_a_non_record(tmp_path: Path) -> None:
    with pytest.raises(TeachRecordError, match="not a teach record"):
        TeachRecord.load(tmp_path)


def test_load_rejects_another_format_version(tiny_records, tmp_path: Path) -> None:
    import json

    rec, _ = tiny_records
    rec.save(tmp_path / "t")
    manifest = tmp_path / "t" / "manifest.json"
    m = json.loads(manifest.read_text())
    assert m["format_version"] == FORMAT_VERSION
    manifest.write_text(json.dumps({**m, "format_version": FORMAT_VERSION - 1}))
    with pytest.raises(TeachRecordError, match="format_version 3.*teach again"):
        TeachRecord.load(tmp_path / "t")


def test_injected_scan_fn_is_used() -> None:
    calls = []

    class FakeScan:
        xyz = np.array([[1.0, 0.0, 0.0]])
        intensity = np.array([5.0])

    def scan_fn(sim):
        calls.append(sim.time)
        return FakeScan()

    rec = run_teach(parse_scenario(tiny_scenario_dict()), progress=False, scan_fn=scan_fn)
    assert len(calls) == rec.num_vertices and np.all(np.diff(calls) > 0)
    assert all(np.array_equal(rec.keyframe(k)[0], [[1.0, 0.0, 0.0]])
               for k in range(rec.num_vertices))




def test_teach_command_saves_and_reports(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    f = write_tiny_scenario(tmp_path / "tiny.toml", name="tiny_cli", seed=2)
    assert main(["teach", str(f), "--out", str(tmp_path / "out"), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "x real time" in out and str(tmp_path / "out") in out
    rec = TeachRecord.load(tmp_path / "out")
    assert rec.manifest["scenario"] == "tiny_cli" and rec.num_vertices >= 3


def test_teach_command_bad_scenario_exits_2(tmp_path: Path, capsys) -> None:
    f = tmp_path / "bad.toml"
    f.write_text('name = "x"\n')
    assert main(["teach", str(f), "--out", str(tmp_path / "o")]) == 2
    assert "route" in capsys.readouterr().err


def test_teach_command_seed_override(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    f = write_tiny_scenario(tmp_path / "tiny.toml", name="tiny_cli", seed=2)
    assert main(["teach", str(f), "--out", str(tmp_path / "o"), "--seed", "9",
                 "--no-progress"]) == 0
    assert TeachRecord.load(tmp_path / "o").manifest["seed"] == 9
    assert main(["teach", str(f), "--out", str(tmp_path / "o2"), "--seed", "-1"]) == 2
    assert "--seed" in capsys.readouterr().err


def test_cache_reteaches_a_record_of_another_version(tiny_records, tmp_path: Path) -> None:
    import json

    from sim.teach.cache import cached_teach_dir, load_or_teach

    rec, _ = tiny_records
    sc = parse_scenario(tiny_scenario_dict())
    old = cached_teach_dir(sc, tmp_path)
    rec.save(old)
    manifest = json.loads((old / "manifest.json").read_text())
    (old / "manifest.json").write_text(json.dumps({**manifest, "format_version": 1}))
    calls = []

    def teach_fn(scenario, progress):
        calls.append(scenario.name)
        return rec

    got, cached = load_or_teach(sc, cache_dir=tmp_path, teach_fn=teach_fn)
    assert not cached and calls == ["tiny"] and got is not rec  # the saved one, read back
    assert got.store.path == old / "keyframes.bin"
    for name in TeachRecord.ARRAY_FIELDS:
        assert np.array_equal(getattr(got, name), getattr(rec, name)), name
    assert TeachRecord.load(old).manifest["format_version"] == FORMAT_VERSION  # replaced
    assert load_or_teach(sc, cache_dir=tmp_path, teach_fn=teach_fn)[1]  # now from the cache
