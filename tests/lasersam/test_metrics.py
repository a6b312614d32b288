import numpy as np
import pytest

from lasersam import (
    Corridor,
    MetricsAccumulator,
    corridor_mask,
    crop_to_path,
    pointwise_metrics,
    scores,
)


def test_pointwise_hand_computed():
    pred = np.array([1, 1, 0, 0, 1, 0], bool)
    truth = np.array([1, 0, 1, 0, 1, 1], bool)
    valid = np.array([1, 1, 1, 1, 1, 0], bool)  # last point outside the view
    m = pointwise_metrics(pred, truth, valid)
    assert (m["tp"], m["fp"], m["fn"]) == (2, 1, 1)
    assert m["iou"] == pytest.approx(2 / 4)
    assert m["precision"] == pytest.approx(2 / 3)
    assert m["recall"] == pytest.approx(2 / 3)


def test_nothing_to_find_nothing_found_is_undefined():
    z = np.zeros(5, bool)
    m = pointwise_metrics(z, z)
    assert (m["iou"], m["precision"], m["recall"]) == (None, None, None)
    m = pointwise_metrics(np.ones(5, bool), z)
    assert (m["iou"], m["precision"], m["recall"]) == (0.0, 0.0, None)


def test_scores_hand_computed():
    assert scores(3, 1, 2) == {"iou": 0.5, "precision": 0.75, "recall": 0.6}
    assert scores(0, 0, 4) == {"iou": 0.0, "precision": None, "recall": 0.0}


def test_length_mismatch_is_an_error():
    with pytest.raises(ValueError, match="truth"):
        pointwise_metrics(np.zeros(3, bool), np.zeros(4, bool))


def test_pooled_differs_from_mean_per_frame():
    acc = MetricsAccumulator()
    acc.add(np.array([1, 0], bool), np.array([1, 1], bool))  # tp 1 fn 1: iou 0.5
    acc.add(np.ones(8, bool), np.r_[np.ones(6), np.zeros(2)].astype(bool))  # tp 6 fp 2
    p = acc.pooled()
    assert (p["tp"], p["fp"], p["fn"], p["frames"]) == (7, 2, 1, 2)
    assert p["iou"] == pytest.approx(7 / 10)
    assert acc.mean_per_frame()["iou"] == pytest.approx((0.5 + 0.75) / 2)


def test_corridor_and_horizon():
    path = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    pts = np.array([
        [5.0, 1.0],    # inside, s = 5
        [5.0, 3.0],    # too far laterally
        [11.0, 4.0],   # on the second leg, lateral 1, s = 14
        [-2.0, 0.0],   # behind the robot
        [10.0, 9.0],   # s = 19: beyond a 15 m horizon from s = 2
    ])
    m = corridor_mask(pts, path, half_width_m=2.0, horizon_m=15.0, robot_xy=[2.0, 0.5])
    assert m.tolist() == [True, False, True, False, False]
    c = Corridor(path, half_width_m=2.0, horizon_m=15.0)
    assert c.mask(pts, robot_s=2.0).tolist() == m.tolist()
    assert c.robot_s(np.array([2.0, 0.5])) == pytest.approx(2.0)


def test_corridor_ignores_the_other_pass_of_a_route():
    # an out-and-back route 1 m apart: a point near the return leg, behind the horizon there
    path = np.array([[0.0, 0.0], [20.0, 0.0], [20.0, 1.0], [0.0, 1.0]])
    c = Corridor(path, half_width_m=2.0, horizon_m=5.0)
    pts = np.array([[3.0, 0.5], [12.0, 0.5]])
    # robot at s = 1: (3, 0.5) is 2 m ahead; (12, 0.5) is 11 m ahead on the first leg and
    # near s = 29 on the return leg: outside the horizon either way
    assert c.mask(pts, robot_s=1.0).tolist() == [True, False]


def test_crop_lateral_vertical_ahead():
    path = np.array([[0.0, 0.0, 0.0], [30.0, 0.0, 3.0]])  # climbs 0.1 m per m
    pts = np.array([
        [10.0, 1.9, 1.0 + 0.7],   # path z at s~10 is 1.0: inside
        [10.0, 2.1, 1.0],         # laterally out
        [10.0, 0.0, 1.0 + 0.8],   # vertically out
        [25.0, 0.0, 2.5],         # beyond 20 m ahead
    ])
    assert crop_to_path(pts, path).tolist() == [True, False, False, False]
