"""What the loop tells the detector of its pose: nothing by default; with ``[perception]
pose_uncertainty = "localization"`` the localization's covariance (and frames.jsonl has it)."""

import numpy as np

from lasersam import LaserSAM
from lasersam.temporal import TemporalLaserSAM
from sim.robot.covariance import sensor_covariance

MISSING = "not passed"


def _run(scenario, cache, monkeypatch, steps=12):
    """Step a session; each detect call's ``pose_cov`` (or MISSING) and the session."""
    from sim.loop.session import RepeatSession

    told, estimates, depth = [], [], [0]

    def spy_on(cls):  # what the loop's call tells (the temporal one's inner call left out)
        original = cls.detect

        def spy(self, *args, **kwargs):
            if depth[0] == 0:
                told.append(kwargs.get("pose_cov", MISSING))
            depth[0] += 1
            try:
                return original(self, *args, **kwargs)
            finally:
                depth[0] -= 1

        monkeypatch.setattr(cls, "detect", spy)

    spy_on(LaserSAM)
    spy_on(TemporalLaserSAM)
    s = RepeatSession(scenario, cache_dir=cache)
    s.reset()
    infos = []
    for _ in range(steps):
        infos.append(s.step())
        estimates.append(s.robot.estimate)
    return told, estimates, s, infos[-1]


def test_default_loop_tells_the_detector_nothing(small_scenario, teach_cache, monkeypatch):
    assert small_scenario.perception.pose_uncertainty == "none"
    told, estimates, s, info = _run(small_scenario, teach_cache, monkeypatch)
    assert len(told) >= 2 and all(isinstance(t, str) for t in told)  # not even pose_cov=None
    # the estimate still carries its covariance, and frames.jsonl records it
    P = estimates[-1].cov_xy_yaw
    assert P.shape == (3, 3) and np.all(np.linalg.eigvalsh(P) > 0)
    from sim.loop.runner import frame_record

    rec = frame_record(s, info)
    np.testing.assert_allclose(rec["loc"]["cov_xy_yaw"], P, rtol=1e-3)
    s.close()


def test_localization_option_tells_the_estimates_sigma(small_scenario, teach_cache,
                                                       monkeypatch):
    perception = small_scenario.perception.model_copy(update={"pose_uncertainty": "localization"})
    sc = small_scenario.model_copy(update={"perception": perception})
    told, estimates, s, _ = _run(sc, teach_cache, monkeypatch)
    assert len(told) >= 2 and not any(isinstance(t, str) for t in told)
    for P in told:
        sm, sd = np.sqrt(np.linalg.eigvalsh(P[:2, :2])[-1]), np.rad2deg(np.sqrt(P[2, 2]))
        assert 0 < sm < 0.2 and 0 < sd < 2.0  # a walled lot: millimetres, hundredths of a degree
    # the last frame's is its estimate's covariance, turned into the sensor's frame
    T_vs = s.teach.T_vehicle_sensor
    in_sensor = [sensor_covariance(e.cov_xy_yaw, e.T_world_vehicle, T_vs) for e in estimates]
    assert any(np.allclose(told[-1], P, rtol=1e-9, atol=0) for P in in_sensor)
    s.close()


def test_the_loop_hands_the_detector_nothing_of_the_truth(small_scenario, teach_cache,
                                                          monkeypatch):
    """Issue 33, item 7: the default detector gets no label, no truth mask, no told sigma, and
    the live pose it is handed is the robot's estimate (its localization error included)."""
    from sim.loop.session import RepeatSession

    calls = []
    original = TemporalLaserSAM.detect

    def spy(self, map_cloud, live_cloud, T_cam_map, T_cam_live, *args, **kwargs):
        calls.append((map_cloud, live_cloud, T_cam_map, T_cam_live, kwargs))
        return original(self, map_cloud, live_cloud, T_cam_map, T_cam_live, *args, **kwargs)

    monkeypatch.setattr(TemporalLaserSAM, "detect", spy)
    s = RepeatSession(small_scenario, cache_dir=teach_cache)
    s.reset()
    T_vs = s.teach.T_vehicle_sensor
    gaps = []
    for _ in range(12):
        n = len(calls)
        s.step()
        if len(calls) > n:  # this step's perception frame: the pose handed is the estimate's
            map_cloud, live, T_cam_map, T_cam_live, kw = calls[-1]
            # T_cam_map = T_cam_sensor inv(T_world_sensor) T_world_map, T_cam_live = T_cam_sensor
            implied = kw["T_world_map"] @ np.linalg.inv(T_cam_map) @ T_cam_live
            est = s.robot.estimate.T_world_vehicle @ T_vs
            np.testing.assert_allclose(implied, est, atol=1e-9)
            true = s.world.vehicle.sensor_pose()
            gaps.append(float(np.linalg.norm(est[:3, 3] - true[:3, 3])))
    assert len(calls) >= 2 and max(gaps) > 0  # a localization error, not the truth
    for map_cloud, live, _, _, kw in calls:
        assert live.labels is None and map_cloud.labels is None  # no instance ids
        assert set(kw) <= {"map_key", "no_return_dirs", "T_world_map", "t"}, set(kw)
    s.close()


def test_the_repeat_starts_settled_at_time_zero(small_scenario, teach_cache):
    """The vehicle rests on its wheels before the clock starts (sim.world.stepping.settle)."""
    from sim.loop.session import SETTLE_S, RepeatSession
    from sim.world.build import build_world

    s = RepeatSession(small_scenario, cache_dir=teach_cache)
    s.reset()
    assert s.time == 0.0 and s.sim.physics.time == 0.0
    assert np.abs(s.world.data.qvel[:6]).max() < 0.05  # at rest after SETTLE_S of physics
    spawned = build_world(small_scenario, "repeat").vehicle.base_pose()
    settled = s.world.vehicle.base_pose()
    assert SETTLE_S > 0 and settled[2, 3] < spawned[2, 3]  # came down onto its springs
    s.close()
