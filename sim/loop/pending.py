"""Perception frames between their scan and the robot: computed in the step, or on a worker.

A perception frame is taken from the scan of sim time ``t`` (the frame's time) and reaches the
robot at its release time ``t + repeat.perception_latency_s``: its obstacle points, free space
and clutter health, and its scoring by the observer, are used in the first step at or after
that time (the step ``t`` itself with no latency). :class:`PendingFrames` holds the frames in
between, oldest first.

``repeat.perception_worker = false``: the frame is computed in the step of its scan, on the
loop's thread, and waits in the queue. ``true``: the step of its scan hands the frame to a
worker thread (a one-thread ``concurrent.futures.ThreadPoolExecutor``: frames run one at a
time, in order) and the loop steps the physics, the LiDAR, localization and the planner on;
the step that releases the frame waits there for the worker if it has not finished
(``timing_ms.perception_wait``). The detector's kernels (torch, OpenVINO, numba, OpenCV,
numpy) release the GIL, so the two run side by side on two cores.

What the worker reads is not changed by the loop meanwhile: it gets a copy of the scan and of
the poses; the frame's teach vertex is found on the loop's thread before the hand-over (the
localizer's vertex search keeps state, :meth:`sim.robot.registration.Registration.nearest_vertex`);
the detector, the map clouds and the obstacle gate are used by the worker alone until the
frame is released. So with a fixed latency a run is the same bit for bit with or without the
worker (only wall times differ). A ``"measured"`` latency is the detector's wall time, and
with the worker that is its wall time beside the loop's own work on the same cores: such runs
depend on the machine and its load in either mode, and differ between the two.

An exception of the worker is raised again, unchanged (its type, message and traceback), in
the step that releases its frame; without the worker it is raised in the step of its scan.
"""

from __future__ import annotations

import copy
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from sim.robot.perception import RELEASE_TOL_S, ChangeDetection, ChangeFrame

if TYPE_CHECKING:
    from sim.sensors.lidar import Scan


@dataclass
class FrameResult:
    """A computed perception frame and what the robot takes from it.

    t: the frame's time (its scan's end) [s]; scan: the scan it was computed on; points (K, 2)
    and heights (K,): its obstacle points, world frame [m] (:meth:`ChangeDetection.obstacles`);
    free (F, 2): its free cells [m]; detect_s: the detector's wall time [s]; context: what the
    loop handed in with it at its time (e.g. the observer's truth then); instance (K,): each
    obstacle point's instance in the detection (-1: none; None: not given).
    """

    t: float
    frame: ChangeFrame
    scan: Scan
    points: np.ndarray
    heights: np.ndarray
    free: np.ndarray
    detect_s: float
    context: Any = None
    instance: np.ndarray | None = None


@dataclass
class _Pending:
    t: float
    future: Future[FrameResult]
    started: list[float] = field(default_factory=list)  # the worker's start (perf_counter)


def use_worker(setting: bool | str, segmenter: str, method: str | None = None) -> bool:
    """Whether ``repeat.perception_worker`` = ``setting`` runs the detector on a worker.

    ``"auto"``: for LaserSAM with a segmenter other than ``geometric`` (MobileSAM, SAM: the
    loop's own work then hides behind the detector's); not for ``geometric`` (as fast as the
    loop, and both already use the two cores) nor for an outside ``--method``.
    """
    if setting == "auto":
        return method is None and segmenter != "geometric"
    return bool(setting)


def compute_frame(perception: ChangeDetection, vertex: int, scan: Scan,
                  T_world_vehicle: np.ndarray, T_end_start: np.ndarray, t: float,
                  context: Any = None, started: list[float] | None = None,
                  frame: int | None = None,
                  pose_cov: np.ndarray | None = None) -> FrameResult:
    """One frame at teach vertex ``vertex``: detect, then the obstacle gate and free space.

    ``frame``: the frame's number, named in a :class:`lasersam.detectors.DetectorError`;
    ``pose_cov``: the pose's covariance for the detector (see
    :meth:`~sim.robot.perception.ChangeDetection.detect`).
    """
    if started is not None:
        started.append(time.perf_counter())
    at_vertex = copy.copy(perception)  # the same detector, map clouds and gate; a fixed vertex
    at_vertex.nearest_vertex = _Vertex(vertex)
    t0 = time.perf_counter()
    told = {} if pose_cov is None else {"pose_cov": pose_cov}  # nothing told by default
    result = at_vertex.detect(scan, T_world_vehicle, T_end_start, frame=frame, **told)
    detect_s = time.perf_counter() - t0
    points, heights, instance = perception.obstacle_instances(result)  # off the map, world
    free = perception.free_space(result)            # only taught ground: clears
    return FrameResult(t, result, scan, points, heights, free, detect_s, context, instance)


class _Vertex:
    """``nearest_vertex`` that answers the vertex found on the loop's thread."""

    def __init__(self, k: int) -> None:
        self.k = k

    def __call__(self, xy: tuple[float, float]) -> int:
        return self.k


class PendingFrames:
    """Perception frames from their scan to their release (module docstring).

    Args:
        perception: the robot's change detection.
        latency_s: ``repeat.perception_latency_s``: a fixed latency [s] or ``"measured"``.
        worker: compute the frames on a worker thread.
        clock: wall-clock seconds (``time.perf_counter``).
    """

    def __init__(self, perception: ChangeDetection, latency_s: float | Literal["measured"],
                 worker: bool, clock: Callable[[], float] = time.perf_counter) -> None:
        self.perception = perception
        self.latency_s = latency_s
        self.clock = clock
        self._pool = (ThreadPoolExecutor(max_workers=1, thread_name_prefix="lasersam-perception")
                      if worker else None)
        self._items: deque[_Pending] = deque()
        self.wait_s = 0.0  # how long the last release() waited for the worker [s]

    @property
    def worker(self) -> bool:
        """Frames are computed on a worker thread."""
        return self._pool is not None

    def submit(self, t: float, scan: Scan, T_world_vehicle: np.ndarray,
               T_end_start: np.ndarray, context: Any = None, frame: int | None = None,
               pose_cov: np.ndarray | None = None) -> None:
        """Take the frame of ``scan`` at sim time ``t`` [s] from the estimated pose at its end.

        ``context`` comes back with the result; ``frame``: its number (for errors);
        ``pose_cov``: the pose's covariance told to the detector (None: nothing told).
        Without a worker the frame is computed now.
        """
        T_wv = np.array(T_world_vehicle, copy=True)
        vertex = self.perception.nearest_vertex((T_wv[0, 3], T_wv[1, 3]))  # on this thread
        if self._pool is None:
            done: Future[FrameResult] = Future()
            done.set_result(compute_frame(self.perception, vertex, scan, T_wv,
                                          np.array(T_end_start, copy=True), t, context,
                                          frame=frame, pose_cov=pose_cov))
            self._items.append(_Pending(t, done))
            return
        item = _Pending(t, Future())
        item.future = self._pool.submit(compute_frame, self.perception, vertex,
                                        copy.deepcopy(scan), T_wv,
                                        np.array(T_end_start, copy=True), t, context,
                                        item.started, frame, pose_cov)
        self._items.append(item)

    def release(self, t: float) -> list[FrameResult]:
        """The frames due at sim time ``t`` [s], oldest first, waiting for the worker if need be.

        Re-raises a frame's exception. With ``"measured"`` latency a frame is due at its time
        plus its detector's wall time; one still running is waited for only when its wall time
        so far could already make it due.
        """
        out: list[FrameResult] = []
        self.wait_s = 0.0
        while self._items:
            item = self._items[0]
            if self.latency_s == "measured":
                if not item.future.done() and item.started and \
                        item.t + (self.clock() - item.started[0]) > t + RELEASE_TOL_S:
                    break  # still running, and already later than t
                result = self._result(item)
                release_t = item.t + result.detect_s
            else:
                release_t = item.t + float(self.latency_s)
                if release_t > t + RELEASE_TOL_S:
                    break
                result = self._result(item)
            if release_t > t + RELEASE_TOL_S:
                break
            self._items.popleft()
            out.append(result)
        return out

    def drain(self) -> list[FrameResult]:
        """All the frames not yet released, oldest first, waiting for the worker's."""
        out = [self._result(item) for item in self._items]
        self._items.clear()
        return out

    def _result(self, item: _Pending) -> FrameResult:
        if item.future.done():
            return item.future.result()
        t0 = self.clock()
        try:
            return item.future.result()
        finally:
            self.wait_s += self.clock() - t0

    def close(self) -> None:
        """Drop the frames not released; wait for the worker's current frame (idempotent)."""
        self._items.clear()
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __len__(self) -> int:
        return len(self._items)
