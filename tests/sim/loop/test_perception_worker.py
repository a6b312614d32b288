"""The perception worker (sim.loop.pending): release times, copies, errors, the same run."""

from __future__ import annotations

import json
import threading
from types import SimpleNamespace

import numpy as np
import pytest
from scenario_factories import tiny_scenario_dict, write_tiny_scenario

from sim.loop.pending import PendingFrames, use_worker


def test_auto_worker_for_a_segmenter_other_than_geometric():
    assert use_worker("auto", "mobile_sam") and use_worker("auto", "sam_vit_b")
    assert not use_worker("auto", "geometric")
    assert not use_worker("auto", "mobile_sam", method="dufomap")  # an outside detector
    assert use_worker(True, "geometric") and not use_worker(False, "mobile_sam")


class StubPerception:
    """ChangeDetection's surface for PendingFrames; ``detect`` waits for ``gate`` if given."""

    def __init__(self, gate: threading.Event | None = None, error: str | None = None,
                 sleep_s: float = 0.0) -> None:
        self.gate, self.error, self.sleep_s = gate, error, sleep_s
        self.vertex_threads: list[int] = []

    def nearest_vertex(self, xy):
        self.vertex_threads.append(threading.get_ident())
        return 7

    def detect(self, scan, T_world_vehicle, T_end_start, frame=None):
        if self.gate is not None:
            assert self.gate.wait(10.0)
        if self.sleep_s:
            threading.Event().wait(self.sleep_s)
        if self.error:
            raise ValueError(self.error)
        return SimpleNamespace(xyz_sum=float(scan.xyz.sum()), x=float(T_world_vehicle[0, 3]),
                               vertex=self.nearest_vertex((0.0, 0.0)), clutter_fraction=0.0)

    def obstacle_instances(self, frame):
        return np.zeros((0, 2)), np.zeros(0), np.zeros(0, np.int64)

    def free_space(self, frame):
        return np.zeros((0, 2))


def _scan(value: float) -> SimpleNamespace:
    return SimpleNamespace(xyz=np.full((4, 3), value))


def _pose(x: float) -> np.ndarray:
    T = np.eye(4)
    T[0, 3] = x
    return T


@pytest.mark.parametrize("worker", [False, True])
def test_fixed_latency_releases_at_frame_time_plus_latency(worker):
    gate = threading.Event()
    stub = StubPerception(gate=gate if worker else None)
    q = PendingFrames(stub, 0.3, worker)
    try:
        if not worker:
            gate.set()
        q.submit(1.0, _scan(1.0), _pose(2.0), np.eye(4), context="a")
        q.submit(1.2, _scan(2.0), _pose(3.0), np.eye(4), context="b")
        assert q.release(1.29) == [] and len(q) == 2  # not due: no wait for the worker
        gate.set()
        (a,) = q.release(1.3)  # 1.0 + 0.3
        assert (a.t, a.context, a.frame.xyz_sum, a.frame.x) == (1.0, "a", 12.0, 2.0)
        assert q.release(1.49) == [] and [r.context for r in q.release(1.5)] == ["b"]
        assert len(q) == 0
    finally:
        q.close()


def test_the_worker_reads_copies_and_the_vertex_found_on_the_loop_thread():
    gate = threading.Event()
    stub = StubPerception(gate=gate)
    q = PendingFrames(stub, 0.0, worker=True)
    try:
        scan, pose = _scan(1.0), _pose(2.0)
        q.submit(0.5, scan, pose, np.eye(4))
        scan.xyz[:] = 100.0  # the loop's next scan and estimate may reuse these arrays
        pose[0, 3] = -1.0
        gate.set()
        (r,) = q.release(0.5)  # due at once: waits for the worker
        assert (r.frame.xyz_sum, r.frame.x, r.frame.vertex) == (12.0, 2.0, 7)
        assert r.scan is not scan  # the worker's copy
        assert stub.vertex_threads == [threading.get_ident()]  # the worker asked no one
    finally:
        q.close()


@pytest.mark.parametrize("worker", [False, True])
def test_measured_latency_is_the_detector_wall_time(worker):
    stub = StubPerception(sleep_s=0.02)
    q = PendingFrames(stub, "measured", worker)
    try:
        q.submit(1.0, _scan(1.0), _pose(0.0), np.eye(4))
        assert q.release(1.0) == []  # it took >= 20 ms of wall time: not due at its own time
        (r,) = q.release(1.0 + 100.0)  # due by then whatever the wall time (waits if need be)
        assert r.detect_s >= 0.02
    finally:
        q.close()


def test_measured_latency_does_not_wait_for_a_frame_already_later():
    gate = threading.Event()
    q = PendingFrames(StubPerception(gate=gate), "measured", worker=True)
    try:
        q.submit(1.0, _scan(1.0), _pose(0.0), np.eye(4))
        while not q._items[0].started:  # the worker has begun the frame
            threading.Event().wait(0.001)
        assert q.release(1.0) == [] and q.wait_s == 0.0  # running, so not due at 1.0
        threading.Timer(0.05, gate.set).start()
        (r,) = q.release(1000.0)
        assert q.wait_s > 0.0 and r.detect_s >= 0.04
    finally:
        gate.set()
        q.close()


def test_a_worker_error_is_raised_in_the_releasing_step():
    q = PendingFrames(StubPerception(error="segmenter failed on frame 3"), 0.2, worker=True)
    try:
        q.submit(1.0, _scan(1.0), _pose(0.0), np.eye(4))  # no error yet: it runs beside
        assert q.release(1.1) == []
        with pytest.raises(ValueError, match="segmenter failed on frame 3"):
            q.release(1.2)
    finally:
        q.close()
    sync = PendingFrames(StubPerception(error="segmenter failed on frame 3"), 0.2, worker=False)
    with pytest.raises(ValueError, match="segmenter failed on frame 3"):
        sync.submit(1.0, _scan(1.0), _pose(0.0), np.eye(4))


def _frames(path):
    rows = [json.loads(line) for line in path.read_text().splitlines()]
    for r in rows:
        r.pop("timing_ms")
    return rows


@pytest.mark.slow
def test_the_worker_gives_the_same_run_bit_for_bit(tmp_path, teach_cache):
    from sim.loop.metrics import strip_wall_time
    from sim.loop.runner import run_episode

    runs = {}
    for worker in (False, True):
        toml = write_tiny_scenario(
            tmp_path / f"tiny_{worker}.toml",
            perception={"segmenter": "geometric"},
            repeat={"perception_hz": 5.0, "perception_latency_s": 0.25,
                    "perception_worker": worker})
        out = tmp_path / f"run_{worker}"
        m = run_episode(toml, out_dir=out, progress=False, frame_panels=False,
                        cache_dir=teach_cache)
        m.pop("teach_from_cache")
        runs[worker] = (strip_wall_time(m), _frames(out / "frames.jsonl"))
    (m0, f0), (m1, f1) = runs[False], runs[True]
    assert m0["perception"]["frames"] > 10 and m0["perception"]["tp"] > 0
    assert m0 == m1 and f0 == f1
    # frames at t = 0.1, 0.2, 0.4, 0.6, ... (5 Hz from t = 0, 10 Hz scans) are released
    # 0.25 s later, at the next scan: 0.4, 0.5, 0.7, 0.9, ...
    released = [r["t"] for r in f0 if r["perception"]]
    assert released[:4] == pytest.approx([0.4, 0.5, 0.7, 0.9])
    assert np.allclose(np.diff(released[2:]), 0.2)
    # every frame computed is scored, also those on their way when the run ended
    t_end = f0[-1]["t"]
    assert m0["perception"]["frames"] == 2 + int((t_end - 0.2) / 0.2 + 1e-6)
    assert len(released) < m0["perception"]["frames"]


def test_recorded_scans_get_their_own_frame_detection_after_the_latency(tmp_path, teach_cache):
    from sim.io.scan_record import RecordedScans, ScanRecorder
    from sim.loop.runner import run_episode

    class Tap:  # the released frames' scans and detections, as the loop hands them out
        def __init__(self):
            self.released = {}

        def on_reset(self, session):
            pass

        def on_step(self, session, info):
            if info.perception_ran:
                self.released[session.last_frame_scan.stamp] = \
                    session.last_frame.detection.changed.copy()

        def on_end(self, session, metrics):
            pass

    # a 32 x 256 LiDAR: the tiny one's 16 x 64 puts 2-4 points on the cone, too few to find
    lidar = {**tiny_scenario_dict()["lidar"], "beams": 32, "columns": 256}
    toml = write_tiny_scenario(tmp_path / "tiny.toml", lidar=lidar, repeat={
        "timeout_s": 1.2, "perception_hz": 5.0, "perception_latency_s": 0.25,
        "perception_worker": True})
    tap = Tap()
    run_episode(toml, out_dir=tmp_path / "run", progress=False, frame_panels=False,
                cache_dir=teach_cache, observers=[ScanRecorder(tmp_path / "run"), tap])
    with RecordedScans(tmp_path / "run") as rec:
        frames = [rec.frame(f) for f in range(len(rec))]
    # the scans of 0.1, 0.2, 0.4, 0.6, 0.8 s; the 1.0 s one would be released at 1.3 s
    assert [round(fr.end_time, 6) for fr in frames if fr.perception_ran] == \
        [0.1, 0.2, 0.4, 0.6, 0.8]
    for fr in frames:
        if fr.perception_ran:
            np.testing.assert_array_equal(fr.detected, tap.released[fr.stamp])
        else:
            assert not fr.detected.any()
    assert any(fr.detected.any() for fr in frames)
