"""``lasersam export`` (PCD) and ``lasersam detect`` on files made from a teach record."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lasersam import LaserSAM, LaserSAMConfig, PointCloud
from lasersam.io import read_pcd, write_pcd
from sim.cli import main
from sim.commands.detect import camera_poses


@pytest.fixture(scope="module")
def teach_dir(short_run, short_scenario, tmp_path_factory):
    from sim.teach.cache import load_or_teach

    *_, cache = short_run
    teach, _ = load_or_teach(short_scenario, cache_dir=cache)
    return teach.save(tmp_path_factory.mktemp("teach") / "rec"), teach


def test_export_teach_pcd_one_submap_per_vertex(teach_dir, tmp_path):
    d, teach = teach_dir
    assert main(["export", str(d), "--pcd", str(tmp_path / "v"), "--no-progress"]) == 0
    files = sorted((tmp_path / "v").glob("submap_*.pcd"))
    assert [f.name for f in files] == [f"submap_{k:04d}.pcd" for k in range(teach.num_vertices)]
    f = read_pcd(files[2])
    xyz, inten = teach.submap(2)
    np.testing.assert_array_equal(np.stack([f["x"], f["y"], f["z"]], 1), xyz)
    np.testing.assert_array_equal(f["intensity"], inten)
    meta = json.loads((tmp_path / "v" / "submaps.json").read_text())
    assert meta["frame"].startswith("vertex") and len(meta["T_world_vehicle"]) == teach.num_vertices
    # the world frame: vertex pose applied
    assert main(["export", str(d), "--pcd", str(tmp_path / "w"), "--frame", "world",
                 "--no-progress"]) == 0
    w = read_pcd(tmp_path / "w" / "submap_0002.pcd")
    T = teach.vertex_poses[2]
    np.testing.assert_allclose(np.stack([w["x"], w["y"], w["z"]], 1),
                               (xyz.astype(np.float64) @ T[:3, :3].T + T[:3, 3]), atol=1e-5)


def test_export_run_pcd_writes_the_detected_points(short_run, tmp_path):
    from sim.io.scan_record import RecordedScans, points_in_world

    out, *_ = short_run
    assert main(["export", str(out), "--pcd", str(tmp_path / "c"), "--no-progress"]) == 0
    allc = read_pcd(tmp_path / "c" / "changed_all.pcd")
    with RecordedScans(out) as rec:
        frames = [rec.frame(f) for f in range(len(rec))]
    n = sum(int(fr.detected.sum()) for fr in frames if fr.perception_ran)
    assert len(allc["x"]) == n
    if n:
        f = int(allc["frame"][0])
        idx = np.flatnonzero(frames[f].detected)
        np.testing.assert_allclose(np.stack([allc["x"], allc["y"], allc["z"]], 1)[: len(idx)],
                                   points_in_world(frames[f], idx), atol=1e-4)


def test_export_refuses_a_folder_without_records(short_run, tmp_path, capsys):
    assert main(["export", str(tmp_path), "--pcd", str(tmp_path / "x")]) == 2
    assert "neither a teach record" in capsys.readouterr().err
    out, *_ = short_run
    assert main(["export", str(out), "--rosbag2", str(out)]) == 2  # exists
    assert "exists" in capsys.readouterr().err


def _files_from_teach(teach, folder, k=2):
    """Map = submap k (vertex frame), live = keyframe k (LiDAR frame) + a 0.6 m box 5 m ahead."""
    xyz, inten = teach.submap(k)
    write_pcd(folder / "map.pcd", {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2],
                                   "intensity": inten})
    sx, si = teach.keyframe(k)
    g = np.linspace(-0.3, 0.3, 13)
    box = np.array([[5.0, y, z] for y in g for z in np.linspace(-0.8, -0.2, 13)], np.float32)
    live = np.vstack([sx, box]).astype(np.float32)
    li = np.concatenate([si, np.full(len(box), 40.0, np.float32)])
    write_pcd(folder / "live.pcd", {"x": live[:, 0], "y": live[:, 1], "z": live[:, 2],
                                    "intensity": li})
    T_wm = teach.vertex_poses[k]
    T_wl = T_wm @ teach.T_vehicle_sensor
    np.savetxt(folder / "map_pose.txt", T_wm)
    (folder / "live_pose.json").write_text(json.dumps({"T": T_wl.tolist()}))
    return (xyz, inten), (live, li), T_wm, T_wl


def test_detect_on_pcd_files_gives_the_library_result(teach_dir, tmp_path):
    _, teach = teach_dir
    (mx, mi), (lx, li), T_wm, T_wl = _files_from_teach(teach, tmp_path)
    rc = main(["detect", str(tmp_path / "map.pcd"), str(tmp_path / "live.pcd"),
               "--map-pose", str(tmp_path / "map_pose.txt"),
               "--live-pose", str(tmp_path / "live_pose.json"), "--out", str(tmp_path / "o")])
    assert rc == 0
    T_cam_map, T_cam_live = camera_poses(T_wm, T_wl)
    # the camera sits at the LiDAR: T_cam_map maps map points like T_cam_live o inv(T_wl) o T_wm
    p = np.array([1.0, 2.0, 0.5, 1.0])
    np.testing.assert_allclose(T_cam_map @ p, T_cam_live @ np.linalg.solve(T_wl, T_wm @ p))
    ref = LaserSAM(LaserSAMConfig()).detect(PointCloud(mx.astype(np.float64), mi),
                                            PointCloud(lx.astype(np.float64), li),
                                            T_cam_map, T_cam_live)
    got = np.load(tmp_path / "o" / "changed.npz")
    np.testing.assert_array_equal(got["index"], np.flatnonzero(ref.changed))
    assert len(got["index"]) > 0 and np.all(got["index"] >= len(lx) - 169)  # the box only
    np.testing.assert_array_equal(got["xyz"], lx[got["index"]].astype(np.float64))
    assert got["instance"].min() >= 1
    pcd = read_pcd(tmp_path / "o" / "changed.pcd")
    np.testing.assert_array_equal(pcd["index"], got["index"])
    assert (tmp_path / "o" / "panel.png").stat().st_size > 0


def test_detect_reports_bad_input_in_one_line(teach_dir, tmp_path, capsys):
    _, teach = teach_dir
    _files_from_teach(teach, tmp_path)
    np.savez(tmp_path / "flat.npz", xyz=np.zeros((5, 2)))
    assert main(["detect", str(tmp_path / "map.pcd"), str(tmp_path / "flat.npz"),
                 "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "shape (N, 3)" in err
    assert main(["detect", str(tmp_path / "map.pcd"), str(tmp_path / "live.pcd"),
                 "--segmenter", "nope", "--out", str(tmp_path / "o")]) == 2
    assert "unknown segmenter" in capsys.readouterr().err
    (tmp_path / "bad_pose.txt").write_text("1 0 0\n0 1 0\n")
    assert main(["detect", str(tmp_path / "map.pcd"), str(tmp_path / "live.pcd"),
                 "--map-pose", str(tmp_path / "bad_pose.txt"), "--out", str(tmp_path / "o")]) == 2
    assert "(4, 4)" in capsys.readouterr().err
    # no intensity: a warning line, and the run goes on with a constant
    write_pcd(tmp_path / "noint.pcd", {"x": np.array([5.0, 6.0], np.float32),
                                       "y": np.zeros(2, np.float32), "z": np.zeros(2, np.float32)})
    assert main(["detect", str(tmp_path / "map.pcd"), str(tmp_path / "noint.pcd"),
                 "--out", str(tmp_path / "o")]) == 0
    assert "no intensity field" in capsys.readouterr().err
