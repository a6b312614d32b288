"""LaserSAM's self-check (:mod:`lasersam.align`): the map-to-live pose from the two clouds."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lasersam.align import SelfCheck, pose_change


def _pose(x: float, y: float, yaw_deg: float, z: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("z", yaw_deg, degrees=True).as_matrix()
    T[:3, 3] = x, y, z
    return T


def _grid(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.stack(np.meshgrid(a, b, indexing="ij"), -1).reshape(-1, 2)


def _room() -> np.ndarray:
    """Ground (z = 0) and three walls of different facings, 0.1 m spacing, map frame."""
    s = np.arange(-10.0, 10.0, 0.1)
    h = np.arange(0.0, 3.0, 0.1)
    ground = np.c_[_grid(s, s), np.zeros(len(s) ** 2)]
    wx = _grid(s, h)
    north = np.c_[wx[:, 0], np.full(len(wx), 10.0), wx[:, 1]]  # faces -y
    east = np.c_[np.full(len(wx), 10.0), wx[:, 0], wx[:, 1]]  # faces -x
    d = np.array([1.0, 1.0]) / np.sqrt(2)  # a diagonal wall through (-6, -6)
    diag = np.c_[-6.0 + wx[:, 0] * d[1], -6.0 - wx[:, 0] * d[0], wx[:, 1]]
    return np.vstack([ground, north, east, diag])


def _in_sensor(map_xyz: np.ndarray, T_map_live: np.ndarray) -> np.ndarray:
    T = np.linalg.inv(T_map_live)
    return map_xyz @ T[:3, :3].T + T[:3, 3]


ROOM = _room()
TRUE = _pose(1.0, -0.5, 10.0, 0.8)  # the live sensor, 0.8 m above the ground


def test_pose_change_hand_computed():
    dm, dd = pose_change(_pose(1.0, 2.0, 5.0), _pose(1.0, 2.0, 5.0) @ _pose(0.3, 0.4, 2.0))
    assert dm == pytest.approx(0.5) and dd == pytest.approx(2.0)


def test_recovers_a_given_error_and_keeps_a_true_pose():
    live = _in_sensor(ROOM, TRUE)
    given = TRUE @ _pose(0.15, -0.15, 1.0, 0.05)  # 0.21 m, 1 deg off
    chk = SelfCheck()
    a = chk.align("room", ROOM, live, given)
    assert a.applied and a.reason == "" and a.blind_dims == 0
    dm, dd = pose_change(a.T_map_live, TRUE)
    assert dm < 0.02 and dd < 0.1, (dm, dd)
    assert a.correction_m == pytest.approx(pose_change(given, TRUE)[0], abs=0.02)
    b = chk.align("room", ROOM, live, TRUE)  # the map target is reused (same key)
    # from the true pose it stays within a centimetre or two (1000 points, a 0.5 m voxel map)
    assert b.applied and b.correction_m < 0.03 and b.correction_deg < 0.1
    c = SelfCheck().align("room", ROOM, live, given)  # deterministic: the same bits
    np.testing.assert_array_equal(a.T_map_live, c.T_map_live)


def test_a_new_object_does_not_pull_the_pose():
    box = np.array([[x, y, z] for x in np.arange(3.0, 4.0, 0.05) for y in (1.0, 2.0)
                    for z in np.arange(0.0, 1.5, 0.05)])  # two faces of a new box
    live = _in_sensor(np.vstack([ROOM, box]), TRUE)
    a = SelfCheck().align("room", ROOM, live, TRUE @ _pose(0.1, 0.1, 0.5))
    dm, dd = pose_change(a.T_map_live, TRUE)
    assert a.applied and dm < 0.02 and dd < 0.1


def test_beyond_the_gate_the_given_pose_is_kept():
    live = _in_sensor(ROOM, TRUE)
    given = TRUE @ _pose(0.0, 0.0, 4.0)  # 4 deg: within GICP's reach, beyond a 2 deg gate
    a = SelfCheck(max_correction_deg=2.0).align("room", ROOM, live, given)
    assert not a.applied and "beyond the gate" in a.reason and a.correction_deg > 3.0
    np.testing.assert_array_equal(a.T_map_live, given)


def test_a_blind_direction_keeps_the_given_pose():
    """Ground and one wall along x, both beyond the 30 m range: nothing says where along x."""
    s = np.arange(-40.0, 40.0, 0.25)
    ground = np.c_[_grid(s, np.arange(-10.0, 10.0, 0.25)), np.zeros(len(s) * 80)]
    wx = _grid(s, np.arange(0.0, 3.0, 0.1))
    corridor = np.vstack([ground, np.c_[wx[:, 0], np.full(len(wx), 4.0), wx[:, 1]]])
    true = _pose(0.0, 0.0, 0.0, 0.8)
    live = _in_sensor(corridor, true)
    given = true @ _pose(0.3, 0.2, 0.0)
    a = SelfCheck().align("corridor", corridor, live, given)
    assert a.blind_dims >= 1 and a.health < 0.003
    assert a.T_map_live[0, 3] == pytest.approx(given[0, 3], abs=0.02)  # x: as given
    assert a.T_map_live[1, 3] == pytest.approx(true[1, 3], abs=0.05)  # y: the wall's (0.2 off)


def test_too_few_points_keep_the_given_pose():
    given = _pose(0.0, 0.0, 0.0)
    a = SelfCheck().align("tiny", ROOM[:20], _in_sensor(ROOM, TRUE), given)
    assert not a.applied and a.reason == "map has too few points"
    b = SelfCheck().align("room", ROOM, np.zeros((10, 3)) + 1.0, given)
    assert not b.applied and "too few points in range" in b.reason
    c = SelfCheck(max_range_m=0.5).align("room", ROOM, _in_sensor(ROOM, TRUE), given)
    assert not c.applied and "in range" in c.reason
    assert set(a.to_json()) >= {"applied", "correction_m", "reason", "time_ms"}


def test_a_refinement_that_fewer_points_agree_with_is_not_used():
    live = _in_sensor(ROOM, TRUE)
    given = TRUE @ _pose(0.15, -0.15, 1.0)
    answers = iter([np.ones(10_000, bool), np.zeros(10_000, bool)])  # before, after

    def worse(xyz):  # the caller's test: through the refined pose nothing agrees
        return next(answers)[: len(xyz)]

    a = SelfCheck().align("room", ROOM, live, given, agreement=worse)
    assert not a.applied and "fewer points agree" in a.reason
    assert (a.agree_before, a.agree_after) == (1.0, 0.0)
    np.testing.assert_array_equal(a.T_map_live, given)
    # the real test (within 0.3 m of the room): more agree through the refined pose
    from lasersam.map_index import MapIndex

    index = MapIndex(ROOM, 0.3)
    b = SelfCheck().align("room", ROOM, live, given,
                          agreement=lambda xyz: np.isfinite(index.distance(xyz)))
    assert b.applied and b.agree_after >= b.agree_before
    assert b.to_json()["agree"] == [round(b.agree_before, 4), round(b.agree_after, 4)]
