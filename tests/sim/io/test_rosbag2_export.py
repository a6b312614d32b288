"""Recorded scans and their rosbag2 export read back with rosbags: identical arrays."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lasersam.io import (
    decode_pointcloud2,
    load_cloud,
    read_rosbag2_cloud,
    read_rosbag2_messages,
)
from sim.io.rosbag2 import (
    LABEL_FIELDS,
    OUSTER_FIELDS,
    OUSTER_POINT_STEP,
    BagExportError,
    pack_points,
    write_run_bag,
    write_teach_bag,
)
from sim.io.scan_record import RecordedScans, ScanRecordError, sensor_to_world


# --------------------------------------------------------------------------- hand-computed
def test_ouster_layout_matches_ouster_ros_point():
    # ouster_ros::Point (EIGEN_ALIGN16): x y z (+pad) intensity t reflectivity ring ambient range
    offsets = {name: off for name, off, _, _ in OUSTER_FIELDS}
    assert offsets == {"x": 0, "y": 4, "z": 8, "intensity": 16, "t": 20, "ring": 26,
                       "ambient": 28, "range": 32}
    assert OUSTER_POINT_STEP == 48
    types = {name: dt for name, _, dt, _ in OUSTER_FIELDS}  # PointField: 4 u16, 6 u32, 7 f32
    assert types == {"x": 7, "y": 7, "z": 7, "intensity": 7, "t": 6, "ring": 4, "ambient": 4,
                     "range": 6}


def test_pack_points_puts_bytes_at_the_offsets():
    cols = {"x": [1.0], "y": [2.0], "z": [3.0], "intensity": [4.0], "t": [7], "ring": [5],
            "ambient": [9], "range": [1234]}
    data = pack_points(OUSTER_FIELDS, OUSTER_POINT_STEP, {k: np.array(v) for k, v in cols.items()})
    assert data.dtype == np.uint8 and data.shape == (48,)
    b = data.tobytes()
    assert np.frombuffer(b[0:12], "<f4").tolist() == [1.0, 2.0, 3.0]
    assert np.frombuffer(b[16:20], "<f4")[0] == 4.0 and np.frombuffer(b[20:24], "<u4")[0] == 7
    assert b[24:26] == b"\x00\x00"  # reflectivity: not modelled, zero
    assert np.frombuffer(b[26:28], "<u2")[0] == 5 and np.frombuffer(b[28:30], "<u2")[0] == 9
    assert np.frombuffer(b[32:36], "<u4")[0] == 1234


def test_sensor_to_world_interpolates_the_pose_per_point():
    # sensor turns 90 deg about z and moves 1 m along x over the scan; a point 1 m ahead
    T0 = np.eye(4)
    T1 = np.eye(4)
    T1[:3, :3] = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    T1[0, 3] = 1.0
    p = np.array([[1.0, 0.0, 0.0]] * 3)
    w = sensor_to_world(p, np.array([0.0, 0.5, 1.0]), T0, T1)
    c = math.cos(math.pi / 4)
    np.testing.assert_allclose(w, [[1.0, 0.0, 0.0], [0.5 + c, c, 0.0], [1.0, 1.0, 0.0]],
                               atol=1e-12)


# --------------------------------------------------------------------------- a recorded run
def test_scan_recorder_saves_what_the_loop_scanned(short_run):
    out, metrics, tap, _ = short_run
    with RecordedScans(out) as rec:
        assert len(rec) == len(tap.scans) == metrics["frames"] > 5
        for f in (0, len(rec) - 1):
            fr, scan = rec.frame(f), tap.scans[f]
            np.testing.assert_array_equal(fr.xyz, scan.xyz)
            np.testing.assert_array_equal(fr.intensity, scan.intensity)
            np.testing.assert_array_equal(fr.ring, scan.ring)
            np.testing.assert_array_equal(fr.changed, scan.changed)
            assert fr.stamp == scan.stamp
            np.testing.assert_array_equal(fr.t_ns, np.round((scan.time - scan.stamp) * 1e9))
            np.testing.assert_array_equal(fr.T_world_vehicle, tap.truth[f])
            assert tuple(fr.cmd) == tap.cmd[f]
        assert rec.scenario == "tiny" and rec.period_s == pytest.approx(0.1)


def test_missing_scans_file_names_the_flag(tmp_path):
    with pytest.raises(ScanRecordError, match="--record-scans"):
        RecordedScans(tmp_path)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_run_bag_reads_back_identical_points_times_and_poses(short_run, tmp_path, storage):
    out, _, tap, _ = short_run
    bag = tmp_path / f"bag_{storage}"
    with RecordedScans(out) as rec:
        write_run_bag(rec, bag, storage=storage)
        frames = [rec.frame(f) for f in range(len(rec))]
        T_vs = rec.T_vehicle_sensor
    clouds = read_rosbag2_messages(bag, "/ouster/points")
    assert len(clouds) == len(frames)
    for (log_ns, msg), fr in zip(clouds, frames, strict=True):
        assert msg.header.frame_id == "os_lidar" and msg.point_step == 48 and msg.height == 1
        c = decode_pointcloud2(msg)
        np.testing.assert_array_equal(np.stack([c["x"], c["y"], c["z"]], 1), fr.xyz)
        np.testing.assert_array_equal(c["t"], fr.t_ns)
        np.testing.assert_array_equal(c["intensity"], fr.intensity)
        np.testing.assert_array_equal(c["ring"], fr.ring)
        stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        assert stamp == round(fr.stamp * 1e9) and log_ns == round(fr.end_time * 1e9)
    labels = read_rosbag2_messages(bag, "/ground_truth/labels")
    lab = decode_pointcloud2(labels[-1][1])
    np.testing.assert_array_equal(lab["instance"], frames[-1].instance)
    np.testing.assert_array_equal(lab["changed"].astype(bool), frames[-1].changed)
    assert [f[0] for f in LABEL_FIELDS] == list(lab)
    odom = read_rosbag2_messages(bag, "/odom/ground_truth")
    assert len(odom) == len(frames)
    for (_, msg), fr in zip(odom, frames, strict=True):
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        np.testing.assert_allclose([p.x, p.y, p.z], fr.T_world_vehicle[:3, 3], atol=0)
        R = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
        np.testing.assert_allclose(R, fr.T_world_vehicle[:3, :3], atol=1e-12)
        assert msg.header.frame_id == "world" and msg.child_frame_id == "base_link"
    (_, tf), = read_rosbag2_messages(bag, "/tf_static")
    t = tf.transforms[0]
    assert (t.header.frame_id, t.child_frame_id) == ("base_link", "os_lidar")
    np.testing.assert_allclose([t.transform.translation.x, t.transform.translation.z],
                               [T_vs[0, 3], T_vs[2, 3]])
    cmds = read_rosbag2_messages(bag, "/cmd_vel")
    assert [(m.linear.x, m.angular.z) for _, m in cmds] == [tuple(f.cmd) for f in frames]
    one = read_rosbag2_cloud(bag, "/ouster/points", -1)
    np.testing.assert_array_equal(one["x"], frames[-1].xyz[:, 0])
    if storage == "mcap":  # the spec `lasersam detect` takes: the storage file, topic, index
        (mcap,) = bag.glob("*.mcap")
        c = load_cloud(f"{mcap}:/ouster/points:1")
        np.testing.assert_array_equal(c.xyz, frames[1].xyz.astype(np.float64))


def test_bag_message_types_are_the_ros2_humble_definitions(short_run, tmp_path):
    from rosbags.highlevel import AnyReader

    out, *_ = short_run
    bag = tmp_path / "bag"
    with RecordedScans(out) as rec:
        write_run_bag(rec, bag)
    with AnyReader([bag]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
    assert types == {"/ouster/points": "sensor_msgs/msg/PointCloud2",
                     "/ground_truth/labels": "sensor_msgs/msg/PointCloud2",
                     "/tf_static": "tf2_msgs/msg/TFMessage",
                     "/odom/ground_truth": "nav_msgs/msg/Odometry",
                     "/cmd_vel": "geometry_msgs/msg/Twist"}
    assert qos["/tf_static"][0].durability.name == "TRANSIENT_LOCAL"  # latched, as tf2 expects
    from rosbags.typesys import Stores, get_typestore

    msgdef, _ = get_typestore(Stores.ROS2_HUMBLE).generate_msgdef("sensor_msgs/msg/PointCloud2")
    # the ROS 2 sensor_msgs/msg/PointCloud2.msg fields, in order
    body = [ln.split()[1] for ln in msgdef.split("=" * 80)[0].splitlines() if ln.strip()]
    assert body == ["header", "height", "width", "fields", "is_bigendian", "point_step",
                    "row_step", "data", "is_dense"]


def test_teach_bag_has_one_cloud_per_vertex(short_run, short_scenario, tmp_path):
    from sim.teach.cache import load_or_teach

    *_, cache = short_run
    teach, _ = load_or_teach(short_scenario, cache_dir=cache)
    bag = write_teach_bag(teach, tmp_path / "teach_bag", storage="sqlite3")
    clouds = read_rosbag2_messages(bag, "/ouster/points")
    assert len(clouds) == teach.num_vertices
    c = decode_pointcloud2(clouds[1][1])
    xyz, inten = teach.keyframe(1)
    np.testing.assert_array_equal(np.stack([c["x"], c["y"], c["z"]], 1), xyz)
    np.testing.assert_array_equal(c["intensity"], inten)
    with pytest.raises(BagExportError, match="exists"):
        write_teach_bag(teach, bag)
