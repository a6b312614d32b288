import numpy as np

from lasersam.config import CameraConfig
from sim.robot.pose import pose2d_to_matrix
from sim.robot.preprocess import camera_points, deskew_to_end, frustum_indices, isolated_returns
from sim.sensors.lidar import Scan


def test_deskew_moves_points_into_the_end_frame():
    # the sensor drove 1 m forward during the scan: the start pose is 1 m behind the end pose
    T_end_start = pose2d_to_matrix(-1.0, 0.0, 0.0)
    xyz = np.array([[5.0, 0.0, 0.3], [5.0, 0.0, 0.3], [5.0, 0.0, 0.3]])
    out = deskew_to_end(xyz, np.array([0.0, 0.05, 0.1]), 0.0, 0.1, T_end_start)
    np.testing.assert_allclose(out, [[4.0, 0.0, 0.3], [4.5, 0.0, 0.3], [5.0, 0.0, 0.3]], atol=1e-6)
    # turned left by 0.1 rad in place: a point seen straight ahead at the start lies at -0.1 rad
    out = deskew_to_end(np.array([[10.0, 0.0, 0.0]]), np.array([0.0]), 0.0, 0.1,
                        pose2d_to_matrix(0.0, 0.0, -0.1))
    np.testing.assert_allclose(out[0, :2], [10 * np.cos(0.1), -10 * np.sin(0.1)], atol=1e-5)


def test_isolated_returns_flags_flakes_not_thin_objects():
    beams, cols = 4, 8
    rr, cc = np.meshgrid(np.arange(beams), np.arange(cols), indexing="ij")
    rng = np.full((beams, cols), 5.0)
    rng[1, 3] = 2.0  # a flake in front of the wall
    rng[:, 6] = 3.0  # a one-column pole: neighbours above and below
    ring, col, r = rr.ravel(), cc.ravel(), rng.ravel()
    flagged = isolated_returns(ring, col, r, beams, cols)
    assert np.flatnonzero(flagged).tolist() == [1 * cols + 3]
    # a lone far return is never flagged; an empty neighbourhood at near range is
    far = isolated_returns(np.array([0]), np.array([0]), np.array([50.0]), beams, cols)
    near = isolated_returns(np.array([0]), np.array([0]), np.array([4.0]), beams, cols)
    assert not far[0] and near[0]


def test_isolated_returns_wraps_columns():
    # a two-column object split across the image seam (columns 7 and 0) is not clutter
    ring = np.array([0, 0])
    col = np.array([7, 0])
    assert not isolated_returns(ring, col, np.array([3.0, 3.1]), 4, 8).any()


# camera 90 x 45 deg: tu = 1.02 tan(45) + 0.01 = 1.03, tv = 1.02 tan(22.5) + 0.01 = 0.43250
CAM = CameraConfig(fov_u_deg=90.0, fov_v_deg=45.0)
POINTS = np.array([
    [5.0, 0.0, 0.0],     # ahead: in
    [5.0, 5.1, 0.0],     # |y| = 5.1 <= 1.03 * 5 = 5.15: in
    [5.0, -5.2, 0.0],    # 5.2 > 5.15: out
    [5.0, 0.0, 2.1],     # |z| = 2.1 <= 0.4325 * 5 = 2.1625: in
    [5.0, 0.0, -2.2],    # out
    [-5.0, 0.0, 0.0],    # behind: out
    [0.05, 0.0, 0.0],    # nearer than 0.9 x min depth (0.09 m): out
    [0.1, 0.0, 0.0],     # 0.1 > 0.09: in
])


def test_frustum_selects_hand_placed_points():
    assert frustum_indices(POINTS, CAM, 0.1).tolist() == [0, 1, 3, 7]
    # a wider margin (0.15: tu = 1.17, tv = 0.5725) takes |y| = 5.2 and |z| = 2.2 too
    assert frustum_indices(POINTS, CAM, 0.1, margin=0.15).tolist() == [0, 1, 2, 3, 4, 7]


def _scan(xyz: np.ndarray, ring: np.ndarray, column: np.ndarray, t: np.ndarray) -> Scan:
    n = len(xyz)
    return Scan(xyz=xyz.astype(np.float32), range=np.linalg.norm(xyz, axis=1).astype(np.float32),
                intensity=np.arange(n, dtype=np.float32), ambient=np.zeros(n, np.float32),
                ring=ring.astype(np.int16), column=column.astype(np.int16), time=t,
                instance=np.zeros(n, np.int32), cls=np.zeros(n, np.int16),
                changed=np.zeros(n, bool), stamp=0.0, T_world_sensor_start=np.eye(4),
                T_world_sensor_end=np.eye(4), beams=4, columns=8)


def test_camera_points_drop_clutter_and_deskew():
    # a wall patch at 5 m (rings 0-1, columns 2-3), a lone flake at 2 m ahead, a point behind
    xyz = np.array([[5.0, 0.0, 0.0], [5.0, 0.1, 0.0], [5.0, 0.0, 0.1], [5.0, 0.1, 0.1],
                    [2.0, 0.0, 0.0], [-5.0, 0.0, 0.0]])
    ring = np.array([0, 0, 1, 1, 3, 2])
    col = np.array([2, 3, 2, 3, 6, 0])
    t = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.1])
    # 1 m forward over the 0.1 s scan: points taken at t = 0 move 1 m closer
    index, out = camera_points(_scan(xyz, ring, col, t), 0.1, pose2d_to_matrix(-1.0, 0, 0), CAM,
                               0.1)
    assert index.tolist() == [0, 1, 2, 3]
    np.testing.assert_allclose(out, xyz[:4] - [1.0, 0.0, 0.0], atol=1e-6)
    assert out.dtype == np.float32
