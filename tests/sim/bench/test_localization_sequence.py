"""The sequence half of ``lasersam bench localization``: trajectory and self-tracking modes."""

from types import SimpleNamespace

import numpy as np
import pytest

from sim.bench.localization_sequence import repeat_trajectory, sequence_errors
from sim.robot.pose import matrix_to_pose2d, pose2d_to_matrix
from tests.sim.robot.test_localization import _scan, _scene, _transform


def _straight(yaw: float, n: int = 11) -> np.ndarray:
    """Vertices 1 m apart from the origin along heading ``yaw``."""
    return np.stack([pose2d_to_matrix(i * np.cos(yaw), i * np.sin(yaw), yaw) for i in range(n)])


def test_trajectory_weaves_off_a_straight_route_by_hand():
    traj = repeat_trajectory(_straight(0.0), 0.5, 8, 0.4, period_m=10.0)
    assert len(traj) == 9
    # s = 0: on the route, turned by the slope atan(0.4 * 2 pi / 10) = atan(0.2513) = 0.2462 rad
    assert matrix_to_pose2d(traj[0]) == pytest.approx((0.0, 0.0, 0.2462), abs=1e-4)
    # s = 2.5 m: a quarter weave, 0.4 m to the left, slope 0
    assert matrix_to_pose2d(traj[5]) == pytest.approx((2.5, 0.4, 0.0), abs=1e-9)
    # s = 1 m: y = 0.4 sin(0.2 pi) = 0.2351, yaw = atan(0.2513 cos(0.2 pi)) = atan(0.2033) = 0.2006
    assert matrix_to_pose2d(traj[2]) == pytest.approx((1.0, 0.2351, 0.2006), abs=1e-4)


def test_trajectory_offsets_to_the_left_of_the_heading_and_stops_at_the_end():
    traj = repeat_trajectory(_straight(np.pi / 2), 0.5, 100, 0.4, period_m=10.0)
    assert len(traj) == 21  # 10 m of route in 0.5 m steps, both ends included
    # heading +y: left is -x; s = 2.5 m -> (-0.4, 2.5), heading pi/2
    assert matrix_to_pose2d(traj[5]) == pytest.approx((-0.4, 2.5, np.pi / 2), abs=1e-9)
    with pytest.raises(ValueError, match="step_m"):
        repeat_trajectory(_straight(0.0), 0.0, 5, 0.4)
    with pytest.raises(ValueError, match="vertex_poses"):
        repeat_trajectory(_straight(0.0)[:1], 0.5, 5, 0.4)


class _Teach:
    """A teach record of one scene: vertices along x, each submap the scene in its frame."""

    def __init__(self, world: np.ndarray, T_vs: np.ndarray) -> None:
        self.vertex_poses = _straight(0.0, 9)
        self.T_vehicle_sensor = T_vs
        self._world = world

    def submap(self, k: int) -> tuple[np.ndarray, None]:
        return _transform(np.linalg.inv(self.vertex_poses[k]), self._world).astype(np.float32), None

    def nearest_vertex(self, xy: np.ndarray) -> int:
        return int(np.argmin(np.sum((self.vertex_poses[:, :2, 3] - xy) ** 2, axis=1)))


class _Lidar:
    """The scene seen from the end pose (the sensor at rest within a scan: nothing to deskew)."""

    def __init__(self, world: np.ndarray, rng: np.random.Generator) -> None:
        self.world, self.rng = world, rng

    def scan(self, T_start: np.ndarray, T_end: np.ndarray, t_start: float):
        pts = self.world[self.rng.permutation(len(self.world))[:30000]]
        return _scan(_transform(np.linalg.inv(T_end), pts + self.rng.normal(0, 0.01, pts.shape)))


def test_every_mode_tracks_itself_from_the_same_odometry():
    rng = np.random.default_rng(3)
    world = _scene(rng)
    T_vs = pose2d_to_matrix(0.0, 0.0, 0.0, z=0.843)
    sc = SimpleNamespace(lidar=SimpleNamespace(rate_hz=10.0),
                         repeat=SimpleNamespace(target_speed_mps=2.0))
    modes = {"icp": {"mode": "icp", "degeneracy": "remap"},
             "icp_detect": {"mode": "icp", "degeneracy": "detect"}}
    out = sequence_errors(sc, _Teach(world, T_vs), _Lidar(world, np.random.default_rng(5)), modes,
                          12, np.random.default_rng(0))
    assert set(out) == {"icp", "icp_detect", "odometry"}
    assert all(len(out[m]["err"]) == 12 for m in out)  # 12 frames of 0.2 m, well within 8 m
    # walls, poles and ground constrain everything: nothing is remapped, so both GICP modes see
    # the same priors and give the same poses, frame for frame, near the truth
    assert out["icp"]["err"] == out["icp_detect"]["err"]
    assert max(out["icp"]["err"]) < 0.03 and not any(out["icp"]["fallback"])
    # dead reckoning alone accumulates the slip noise (2% of 0.2 m per step): > 0, < 5 cm
    assert 0.0 < out["odometry"]["err"][-1] < 0.05
    assert out["odometry"]["ms"] == [] and all(t > 0 for t in out["icp"]["ms"])


def test_every_covariance_mode_gets_a_nees_per_frame():
    rng = np.random.default_rng(3)
    world = _scene(rng)
    T_vs = pose2d_to_matrix(0.0, 0.0, 0.0, z=0.843)
    sc = SimpleNamespace(lidar=SimpleNamespace(rate_hz=10.0),
                         repeat=SimpleNamespace(target_speed_mps=2.0))
    out = sequence_errors(sc, _Teach(world, T_vs), _Lidar(world, np.random.default_rng(5)),
                          {"icp": {"mode": "icp", "degeneracy": "remap"}}, 12,
                          np.random.default_rng(0))
    for m in ("icp", "odometry"):
        x = np.asarray(out[m]["nees"])
        assert len(x) == 12 and np.all(np.isfinite(x)) and np.all(x >= 0)
        assert len(out[m]["nees_raw"]) == 12
    # dead reckoning's covariance is its own noise model: the mean NEES of 12 frames is modest
    assert np.mean(out["odometry"]["nees"]) < 20


def test_nees_figures_by_hand():
    from sim.bench.localization_sequence import nees_figures
    from sim.robot.covariance import nees_bounds

    per = {"a": {"icp": {"nees": [1.0, 2.0, 6.0], "nees_raw": [10.0, 20.0, 60.0]}},
           "b": {"icp": {"nees": [40.0, 50.0, float("nan")], "nees_raw": [1.0, 1.0, 1.0]},
                 "kiss_icp": {"nees": [], "nees_raw": []}}}
    fig: dict = {}
    nees_figures(fig, per)
    lo3, hi3 = nees_bounds(3)
    assert fig["seq_icp_nees@a"] == 3.0 and fig["seq_icp_nees_raw@a"] == 30.0
    assert (fig["seq_icp_nees_lo@a"], fig["seq_icp_nees_hi@a"]) == (round(lo3, 3), round(hi3, 3))
    assert fig["seq_icp_nees_inside@a"] is True
    assert fig["seq_icp_nees@b"] == 45.0 and fig["seq_icp_nees_inside@b"] is False  # 2 samples
    assert fig["seq_icp_nees_hi@b"] == round(nees_bounds(2)[1], 3)
    assert (fig["seq_icp_nees_inside"], fig["seq_icp_nees_scenarios"]) == (1, 2)
    # pooled: the 5 finite samples, mean (1 + 2 + 6 + 40 + 50) / 5 = 19.8; raw over all 6
    assert fig["seq_icp_nees"] == 19.8 and fig["seq_icp_nees_raw"] == 93.0 / 6
    assert fig["seq_icp_nees_hi"] == round(nees_bounds(5)[1], 3)
    assert fig["seq_icp_nees_pooled_inside"] is False
    assert not any(k.startswith("seq_kiss_icp") for k in fig)
    # under 4 samples the effective sample size is the count: the same bounds
    assert fig["seq_icp_nees_neff@a"] == 3.0 and fig["seq_icp_nees_hi_eff@a"] == round(hi3, 3)
    assert fig["seq_icp_nees_inside_eff@a"] is True and fig["seq_icp_nees_inside_eff"] == 1


def test_correlated_frames_widen_the_bounds_by_their_effective_sample_size():
    from sim.bench.localization_sequence import nees_figures
    from sim.robot.covariance import nees_bounds

    # 40 frames whose NEES holds for 10 frames at a time (4 independent draws): their mean,
    # 5.0, is outside the bounds of 40 independent samples (about 2.3-3.8) ...
    x = np.repeat([1.0, 6.0, 2.0, 11.0], 10)  # mean 5.0
    fig: dict = {}
    nees_figures(fig, {"s": {"icp": {"nees": x.tolist(), "nees_raw": x.tolist()}}})
    lo, hi = nees_bounds(40)
    assert fig["seq_icp_nees@s"] == 5.0 and not lo <= 5.0 <= hi
    assert fig["seq_icp_nees_inside@s"] is False
    # ... but the series has only a few independent samples, whose bounds hold it
    neff = fig["seq_icp_nees_neff@s"]
    assert 1.0 <= neff < 10.0
    assert fig["seq_icp_nees_lo_eff@s"] < 5.0 < fig["seq_icp_nees_hi_eff@s"]
    assert fig["seq_icp_nees_inside_eff@s"] is True


def test_nees_targets_cover_the_benchmarks_scenarios():
    from sim.bench.localization import SCENARIOS
    from sim.bench.targets import LOCALIZATION_SCENARIOS, TARGETS

    assert LOCALIZATION_SCENARIOS == SCENARIOS
    inside = {t.figure for t in TARGETS if t.figure.startswith("seq_icp_nees_inside@")}
    assert inside == {f"seq_icp_nees_inside@{s}" for s in SCENARIOS}
