import numpy as np
import pytest

from lasersam import Detection, LaserSAM, LaserSAMConfig
from lasersam.detection import ChangeInstance, TrackedInstance
from lasersam.temporal import TemporalLaserSAM
from lasersam.types import T_cam_vehicle
from sim.robot.perception import (
    ChangeDetection,
    ChangeFrame,
    MapClouds,
    PerceptionSetupError,
    camera_from_map,
    make_detector,
    off_map,
)
from sim.robot.pose import pose2d_to_matrix
from sim.sensors.lidar import Scan
from sim.teach.record import TeachRecord


def _teach() -> TeachRecord:
    """Two vertices 10 m apart; vertex 0's submap: a 10 x 10 m ground grid (0.1 m) at z = 0."""
    g = np.arange(0.0, 10.0, 0.1)
    gx, gy = np.meshgrid(g, g - 5.0)
    ground = np.c_[gx.ravel(), gy.ravel(), np.zeros(gx.size)]
    wall = np.c_[np.full(50, 3.0), np.linspace(-1, 1, 50), np.linspace(0, 2, 50)]
    # one keyframe per vertex and no neighbours: submap k is keyframe k (1 cm voxels)
    return TeachRecord.from_parts(
        np.stack([pose2d_to_matrix(0, 0, 0), pose2d_to_matrix(10, 0, 0)]), np.eye(4),
        [(ground, np.ones(len(ground))), (wall, np.ones(len(wall)))],
        np.array([[0.0, 0.0], [10.0, 0.0]]), np.array([[0.0, 0.0], [10.0, 0.0]]),
        {"submap_neighbours": 0, "submap_voxel_m": 0.01})


def test_perception_runs_at_its_rate():
    det = ChangeDetection(LaserSAM(LaserSAMConfig()), _teach(), lambda xy: 0, np.eye(4), 0.1,
                          rate_hz=5.0, start_t=0.0)
    # 10 Hz scans, 5 Hz perception: every other scan, starting with the first
    assert [det.due(0.1 * k) for k in range(6)] == [True, False, True, False, True, False]


def test_camera_chain_hand_computed():
    # sensor at (1, 0) facing +y, vertex at (3, 0) facing +x, camera = sensor frame
    T_ws = pose2d_to_matrix(1.0, 0.0, np.pi / 2)
    T_cm = camera_from_map(np.eye(4), T_ws, pose2d_to_matrix(3.0, 0.0, 0.0))
    # the vertex origin is 2 m along the sensor's -y (to its right)
    np.testing.assert_allclose(T_cm[:3, 3], [0.0, -2.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(T_cm[:2, :2], [[0, 1], [-1, 0]], atol=1e-12)


def test_map_clouds_one_object_per_vertex():
    clouds = MapClouds(_teach())
    a = clouds(0)
    assert clouds(0) is a and len(a) == 10000 and a.xyz.dtype == np.float64
    b = clouds(1)
    assert b is not a and len(b) == 50 and clouds(0) is not a  # only the current one is kept


def test_obstacle_gate_drops_points_on_the_map():
    detector = LaserSAM(LaserSAMConfig(diff_threshold_m=0.3))
    teach = _teach()
    map_cloud = MapClouds(teach)(0)
    # sensor 1 m above the vertex-0 frame's origin; camera frame = sensor frame
    T_map_sensor = np.eye(4)
    T_map_sensor[2, 3] = 1.0
    T_cam_map = np.linalg.inv(T_map_sensor)
    xyz = np.array([[5.0, 0.0, -1.0],    # on the ground: not an obstacle
                    [5.0, 0.0, 0.0],     # 1 m above the ground: obstacle
                    [5.0, 0.0, -0.8],    # 0.2 m above (< 0.3 m threshold): ground
                    [20.0, 0.0, -1.0]])  # beyond the taught map: obstacle
    assert off_map(xyz, T_cam_map, np.eye(4), detector, map_cloud).tolist() == \
        [False, True, False, True]
    # through a frame: only changed points are gated; survivors go to the world through the
    # estimated sensor pose (at (10, 5) facing +y: sensor x -> world +y)
    n = 6
    changed = np.zeros(n, bool)
    changed[[1, 2, 3, 5]] = True  # scan point 5 is changed but not handed to the detector
    index = np.array([0, 1, 2, 3])
    frame = ChangeFrame(Detection("lasersam", changed, np.ones(n, bool)), index,
                        xyz.astype(np.float32), pose2d_to_matrix(10.0, 5.0, np.pi / 2),
                        T_cam_map, map_cloud)
    perception = ChangeDetection(detector, teach, lambda xy: 0, np.eye(4), 0.1, 5.0, 0.0)
    pts = perception.obstacle_points(frame)
    np.testing.assert_allclose(pts, [[10.0, 10.0], [10.0, 25.0]], atol=1e-6)
    assert perception.obstacle_points(ChangeFrame(
        Detection("lasersam", np.zeros(n, bool), np.ones(n, bool)), index,
        xyz.astype(np.float32), np.eye(4), T_cam_map, map_cloud)).shape == (0, 2)
    # the detector's own evidence (a short return: a low object in front of the map's
    # surface) lets the 0.2 m point through; point 0 (changed=False) stays out
    evidence = np.array([True, False, True, False])
    frame.detection.off_map = evidence
    pts = perception.obstacle_points(frame)
    np.testing.assert_allclose(pts, [[10.0, 10.0], [10.0, 10.0], [10.0, 25.0]], atol=1e-6)


def test_obstacle_points_carry_their_instance_and_tracks_come_from_the_detector():
    detector = LaserSAM(LaserSAMConfig(diff_threshold_m=0.3))
    teach = _teach()
    map_cloud = MapClouds(teach)(0)
    T_cam_map = np.linalg.inv(pose2d_to_matrix(0.0, 0.0, 0.0) @ np.diag([1, 1, 1, 1.0]))
    T_cam_map[2, 3] = -1.0  # sensor 1 m above the vertex frame
    # points 0, 1 above the ground at x = 5 (instance 0), 2 on the ground (instance 0: gated
    # out), 3 beyond the map (instance 1), 4 changed and in no instance
    xyz = np.array([[5.0, 0.0, 0.0], [5.0, 0.2, 0.0], [5.0, 0.0, -1.0], [20.0, 0.0, -1.0],
                    [7.0, 0.0, 0.0]], np.float32)
    changed = np.ones(5, bool)
    inst = [ChangeInstance(np.array([0, 1, 2])), ChangeInstance(np.array([3]))]
    frame = ChangeFrame(Detection("lasersam", changed, np.ones(5, bool), instances=inst),
                        np.arange(5), xyz, np.eye(4), T_cam_map, map_cloud)
    perception = ChangeDetection(detector, teach, lambda xy: 0, np.eye(4), 0.1, 5.0, 0.0)
    xy, heights, label = perception.obstacle_instances(frame)
    np.testing.assert_allclose(xy, [[5.0, 0.0], [5.0, 0.2], [20.0, 0.0], [7.0, 0.0]], atol=1e-6)
    assert label.tolist() == [0, 0, 1, -1]
    assert [a.tolist() for a in perception.obstacles(frame)] == [xy.tolist(), heights.tolist()]
    # the detector's tracks: id 4 seen as instance 0, id 9 unseen in this frame (-1)
    tracks = [TrackedInstance(4, 0, np.array([5.0, 0.1]), np.array([0.0, 1.2]), moved=True,
                              heading=np.array([0.0, 1.0])),
              TrackedInstance(9, -1, np.array([1.0, 1.0]), np.zeros(2))]
    views = perception.track(xy, 3.5, tracks, label)
    assert [v.id for v in views] == [4, 9]
    np.testing.assert_allclose(views[0].points, [[5.0, 0.0], [5.0, 0.2]], atol=1e-6)
    assert views[0].last_t == 3.5 and views[0].moved and views[0].radius_m == pytest.approx(0.1)
    assert views[0].velocity.tolist() == [0.0, 1.2] and views[0].heading.tolist() == [0, 1]
    assert len(views[1].points) == 0 and views[1].last_t == -np.inf and not views[1].moved
    assert perception.tracker.tracks == []  # the loop's own tracker is not used
    # a detector without tracks: the loop tracks the obstacle points itself
    own = perception.track(np.array([[0.0, 0.1 * i] for i in range(12)]), 3.5)
    assert len(own) == 1 and perception.tracker.tracks == own


def test_the_loop_drives_with_the_temporal_detector_by_default():
    from sim.config.robot import PerceptionSection
    assert isinstance(make_detector(PerceptionSection()), TemporalLaserSAM)  # the default
    assert not isinstance(make_detector(PerceptionSection(temporal=False)), TemporalLaserSAM)
    assert not isinstance(make_detector(PerceptionSection(temporal=True, prompts="pixel")),
                          TemporalLaserSAM)
    assert not isinstance(make_detector(LaserSAMConfig()), TemporalLaserSAM)


def test_make_detector_fails_with_one_line():
    with pytest.raises(PerceptionSetupError, match="perception: .*missing.pth"):
        make_detector(LaserSAMConfig(segmenter="sam_vit_b", checkpoint="/nonexistent/missing.pth"))
    assert isinstance(make_detector(LaserSAMConfig()), LaserSAM)


class _Poison:
    """Stands in for a ground-truth field: any use of it fails the test."""

    def __getattr__(self, name):
        raise AssertionError(f"the robot read ground truth ({name})")

    def __getitem__(self, key):
        raise AssertionError("the robot read ground truth (indexing)")

    def __array__(self, *a, **k):
        raise AssertionError("the robot read ground truth (as an array)")


def test_a_perception_frame_reads_no_ground_truth():
    # a box 1 m tall standing on the taught ground 5 m ahead, seen from 1 m above the ground
    g = np.arange(2.0, 8.0, 0.1)
    gx, gy = np.meshgrid(g, np.arange(-2.0, 2.0, 0.1))
    ground = np.c_[gx.ravel(), gy.ravel(), np.full(gx.size, -1.0)]
    bz, by = np.meshgrid(np.arange(-1.0, 0.0, 0.05), np.arange(-0.5, 0.5, 0.05))
    box = np.c_[np.full(bz.size, 5.0), by.ravel(), bz.ravel()]
    xyz = np.vstack([ground, box]).astype(np.float32)
    n = len(xyz)
    poison = _Poison()
    scan = Scan(xyz=xyz, range=np.linalg.norm(xyz, axis=1).astype(np.float32),
                intensity=np.ones(n, np.float32), ambient=np.zeros(n, np.float32),
                ring=(np.arange(n) // 64).astype(np.int16), column=(np.arange(n) % 64).astype(
                    np.int16), time=np.full(n, 0.1), instance=poison, cls=poison, changed=poison,
                stamp=0.0, T_world_sensor_start=poison, T_world_sensor_end=poison,
                beams=n // 64 + 1, columns=64)
    T_vs = np.eye(4)
    T_vs[2, 3] = 1.0  # the taught ground (z = 0 in the vertex frame) is 1 m below the sensor
    teach = _teach()
    teach.T_vehicle_sensor = T_vs
    perception = ChangeDetection(LaserSAM(LaserSAMConfig(method="3d_baseline")), teach,
                                 lambda xy: 0, T_cam_vehicle(), 0.1, 5.0, 0.0)
    frame = perception.detect(scan, np.eye(4), np.eye(4))
    pts = perception.obstacle_points(frame)
    assert frame.detection.changed.shape == (n,)
    # the 3D difference finds the box (off the map), not the ground; all at x = 5 m
    assert len(pts) > 0 and np.allclose(pts[:, 0], 5.0, atol=1e-5)
    assert not frame.detection.changed[: len(ground)].any()
