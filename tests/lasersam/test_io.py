"""lasersam.io: cloud and pose files with hand-made contents."""

from __future__ import annotations

import json
import struct
from types import SimpleNamespace

import numpy as np
import pytest

from lasersam.io import (
    CloudFileError,
    decode_pointcloud2,
    load_cloud,
    read_fields,
    read_npz,
    read_pcd,
    read_ply,
    read_pose,
    write_pcd,
)
from lasersam.types import LaserSAMError


def _ply(path, fmt, rows):
    head = (f"ply\nformat {fmt} 1.0\ncomment hand-made\nelement vertex {len(rows)}\n"
            "property float x\nproperty float y\nproperty float z\nproperty uchar intensity\n"
            "element face 0\nproperty list uchar int vertex_indices\nend_header\n")
    if fmt == "ascii":
        body = "".join(f"{x} {y} {z} {i}\n" for x, y, z, i in rows).encode()
    else:
        order = "<" if fmt == "binary_little_endian" else ">"
        body = b"".join(struct.pack(order + "fffB", *r) for r in rows)
    path.write_bytes(head.encode() + body)
    return path


@pytest.mark.parametrize("fmt", ["ascii", "binary_little_endian", "binary_big_endian"])
def test_read_ply_formats(tmp_path, fmt):
    rows = [(1.0, 2.0, 3.0, 10), (-1.5, 0.25, 4.0, 200)]
    f = read_ply(_ply(tmp_path / "a.ply", fmt, rows))
    assert list(f) == ["x", "y", "z", "intensity"]
    np.testing.assert_array_equal(f["x"], [1.0, -1.5])
    np.testing.assert_array_equal(f["intensity"], [10, 200])
    c = load_cloud(tmp_path / "a.ply")
    np.testing.assert_array_equal(c.xyz, [[1.0, 2.0, 3.0], [-1.5, 0.25, 4.0]])
    assert c.intensity.dtype == np.float32 and c.notes == []


def test_pcd_round_trip(tmp_path):
    cols = {"x": np.array([1.0, 2.0], np.float32), "y": np.array([3.0, 4.0], np.float32),
            "z": np.array([5.0, 6.0], np.float32), "intensity": np.array([7.0, 8.0], np.float32),
            "instance": np.array([0, 3], np.int32)}
    f = read_pcd(write_pcd(tmp_path / "a.pcd", cols))
    assert list(f) == list(cols)
    for k, v in cols.items():
        np.testing.assert_array_equal(f[k], v)
        assert f[k].dtype == v.dtype


def test_npz_xyz_or_columns(tmp_path):
    np.savez(tmp_path / "a.npz", xyz=np.arange(6.0).reshape(2, 3), intensity=[1.0, 2.0])
    f = read_npz(tmp_path / "a.npz")
    np.testing.assert_array_equal(f["y"], [1.0, 4.0])
    np.savez(tmp_path / "b.npz", x=[1.0], y=[2.0], z=[3.0])
    notes = []
    c = load_cloud(tmp_path / "b.npz", warn=notes.append)
    np.testing.assert_array_equal(c.xyz, [[1.0, 2.0, 3.0]])
    np.testing.assert_array_equal(c.intensity, [0.0])
    assert notes == [f"warning: {tmp_path / 'b.npz'}: no intensity field; using a constant 0"]


def test_nan_rows_are_dropped_with_a_warning_and_all_nan_fails(tmp_path):
    np.savez(tmp_path / "a.npz", xyz=[[1.0, 2.0, 3.0], [np.nan, 0.0, 0.0], [4.0, 5.0, 6.0]],
             intensity=[1.0, 2.0, 3.0])
    lines = []
    c = load_cloud(tmp_path / "a.npz", warn=lines.append)
    np.testing.assert_array_equal(c.xyz, [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    np.testing.assert_array_equal(c.intensity, [1.0, 3.0])
    assert c.fields["x"].tolist() == [1.0, 4.0]
    assert len(lines) == 1 and "dropped 1 of 3 points" in lines[0]
    np.savez(tmp_path / "b.npz", xyz=np.full((2, 3), np.nan))
    with pytest.raises(CloudFileError, match="all 2 points are NaN"):
        load_cloud(tmp_path / "b.npz", warn=lambda _: None)


def test_bad_clouds_raise_one_clear_error(tmp_path):
    np.savez(tmp_path / "a.npz", xyz=np.zeros((4, 2)))
    with pytest.raises(CloudFileError, match=r"shape \(N, 3\)"):
        load_cloud(tmp_path / "a.npz")
    np.savez(tmp_path / "b.npz", x=[1.0], y=[1.0])
    with pytest.raises(CloudFileError, match="no field.* z"):
        load_cloud(tmp_path / "b.npz")
    np.savez(tmp_path / "c.npz", x=[1.0, 2.0], y=[1.0], z=[1.0, 2.0])
    with pytest.raises(CloudFileError, match="shape"):
        load_cloud(tmp_path / "c.npz")
    (tmp_path / "d.xyz").write_text("1 2 3\n")
    with pytest.raises(CloudFileError, match="unknown cloud format"):
        read_fields(tmp_path / "d.xyz")
    with pytest.raises(CloudFileError, match="no such file"):
        read_fields(tmp_path / "nope.pcd")
    assert issubclass(CloudFileError, LaserSAMError)


def test_decode_pointcloud2_hand_packed():
    # two points, fields x (f32 @0), ring (u16 @4), t (u32 @8), point_step 16 (padding)
    data = b"".join(struct.pack("<fHxxIxxxx", x, r, t) for x, r, t in [(1.5, 3, 100), (-2, 7, 9)])
    fields = [SimpleNamespace(name="x", offset=0, datatype=7, count=1),
              SimpleNamespace(name="ring", offset=4, datatype=4, count=1),
              SimpleNamespace(name="t", offset=8, datatype=6, count=1)]
    msg = SimpleNamespace(fields=fields, point_step=16, width=2, height=1, row_step=32,
                          is_bigendian=False, data=np.frombuffer(data, np.uint8))
    out = decode_pointcloud2(msg)
    assert out["x"].tolist() == [1.5, -2.0] and out["ring"].tolist() == [3, 7]
    assert out["t"].tolist() == [100, 9] and out["t"].dtype == np.uint32


def test_read_pose_formats_and_errors(tmp_path):
    T = np.eye(4)
    T[:3, 3] = [1.0, 2.0, 3.0]
    T[:2, :2] = [[0.0, -1.0], [1.0, 0.0]]
    np.save(tmp_path / "a.npy", T)
    np.savetxt(tmp_path / "a.txt", T, delimiter=",", header="T_world_map")
    (tmp_path / "a.json").write_text(json.dumps(T.tolist()))
    (tmp_path / "b.json").write_text(json.dumps({"matrix": T.tolist()}))
    for name in ("a.npy", "a.txt", "a.json", "b.json"):
        np.testing.assert_array_equal(read_pose(tmp_path / name), T)
    np.testing.assert_array_equal(read_pose(None), np.eye(4))
    (tmp_path / "c.txt").write_text("1 0 0 0\n0 1 0 0\n0 0 1 0\n")
    with pytest.raises(CloudFileError, match=r"\(4, 4\)"):
        read_pose(tmp_path / "c.txt")
    bad = T.copy()
    bad[0, 0] = 2.0
    np.save(tmp_path / "d.npy", bad)
    with pytest.raises(CloudFileError, match="rotation"):
        read_pose(tmp_path / "d.npy")
    with pytest.raises(CloudFileError, match="no such file"):
        read_pose(tmp_path / "none.txt", "--live-pose")


def test_bag_spec_is_parsed(tmp_path):
    with pytest.raises(CloudFileError, match="no such bag"):
        read_fields(f"{tmp_path}/missing.mcap:/ouster/points:3")
