"""The detector contract checked where the project receives a detector's work.

Every :class:`~lasersam.detection.Detection` a detector returns is checked here before the
project uses it (:func:`check_detection`), and every call of a detector goes through
:func:`call_detect` (the frame's ``detect``), :func:`build_checked` (its factory) or
:func:`warm_up_checked` (its ``warm_up``). Whatever goes wrong (the detector raises, returns
something that breaks the contract, or does not return within ``timeout_s``) becomes one
:class:`DetectorError` naming the method, the frame and the field, e.g.
``--method X: frame 12: changed has 8555 entries, the live cloud 8552``; the loop ends the
episode with ``end_reason = "detector_error"``, the evaluation marks the method's row failed,
a sweep records the episode failed.

What is checked (the fields the project reads):

- the result is a ``lasersam.Detection``;
- ``changed`` and ``in_view``: numpy arrays of dtype bool, shape (N_live,) of the live cloud
  handed in (a float array with NaN is named as such);
- ``off_map``: None or (N_live,) bool; ``removed``: None or (N_map,) bool of the map cloud;
- ``instances`` and ``removed_instances``: their ``points`` integer indices into the live
  (map) cloud;
- ``map_view``: None or a view whose ``in_view`` is (N_map,) bool (the evaluation scores
  removed objects over it); ``timings``: finite numbers;
- ``tracks`` (optional): None or a list of :class:`~lasersam.detection.TrackedInstance`-like
  items, ids unique integers >= 1, ``instance`` -1 or an index into ``instances``,
  ``centroid`` / ``velocity`` (and ``heading``, when given) 2 finite numbers. The loop then
  takes its moving obstacles from these tracks (:mod:`sim.robot.perception`); a detector
  without them is tracked by the loop from its obstacle points.

Timeout (``timeout_s``, ``--detector-timeout-s``): the call runs on a daemon thread and this
thread waits at most ``timeout_s`` for it. A call still running then is *abandoned*, not
killed (Python cannot stop a thread): it goes on in the background until it returns, and its
result is dropped; the detector is not called again. This stops a detector that sleeps,
waits or loops in Python code; one stuck in native code that holds the GIL would stall the
waiting thread too (stop the command). Without ``timeout_s`` the call runs on the caller's
thread, as before.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np

from lasersam.detection import Detection

T = TypeVar("T")


class DetectorError(RuntimeError):
    """A detector failed: it raised, broke the contract or did not return in time.

    Attributes:
        method: the method (its ``--method`` spec, or a built-in row's name).
        message: what went wrong, one line.
        frame: the frame it happened on (None: before the first frame, e.g. the factory).
        scenario: the scenario's name where the caller knows it (the evaluation), else None.
        kind: ``"error"`` (raised or broke the contract) or ``"timeout"``.
    """

    def __init__(self, method: str, message: str, frame: int | None = None,
                 scenario: str | None = None, kind: str = "error") -> None:
        self.method = str(method)
        self.message = " ".join(str(message).split())
        self.frame = frame
        self.scenario = scenario
        self.kind = kind
        super().__init__(str(self))

    def __str__(self) -> str:
        where = " ".join(p for p in (self.scenario, None if self.frame is None
                                     else f"frame {self.frame}") if p)
        return f"--method {self.method}: " + (f"{where}: " if where else "") + self.message

    def to_json(self) -> dict[str, Any]:
        """``{"method", "frame", "scenario", "kind", "message", "reason"}`` (reason: one line)."""
        return {"method": self.method, "frame": self.frame, "scenario": self.scenario,
                "kind": self.kind, "message": self.message, "reason": str(self)}


def _raised(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"


def _bool_array(name: str, value: object, n: int, of: str, optional: bool = False) -> str | None:
    """None if ``value`` is an (n,) bool array (or None when ``optional``), else the problem."""
    if value is None:
        return None if optional else f"{name} is None, expected ({n},) bool"
    if not isinstance(value, np.ndarray):
        return f"{name} is a {type(value).__name__}, expected a ({n},) bool numpy array"
    if value.dtype.kind == "f" and value.size and not np.isfinite(value).all():
        bad = int(np.count_nonzero(~np.isfinite(value)))
        return f"{name} holds {bad} NaN/inf entries (dtype {value.dtype}), expected ({n},) bool"
    if value.ndim != 1:
        return f"{name} has shape {value.shape}, expected ({n},) for {of}"
    if len(value) != n:
        return f"{name} has {len(value)} entries, {of} {n}"
    if value.dtype != np.bool_:
        return f"{name} has dtype {value.dtype}, expected bool"
    return None


def _instances(name: str, items: object, n: int, of: str) -> str | None:
    if not isinstance(items, (list, tuple)):
        return f"{name} is a {type(items).__name__}, expected a list of ChangeInstance"
    for i, inst in enumerate(items):
        pts = getattr(inst, "points", None)
        if not isinstance(pts, np.ndarray) or pts.ndim != 1 or pts.dtype.kind not in "iu":
            return f"{name}[{i}].points must be a 1-D integer array"
        if pts.size and (int(pts.min()) < 0 or int(pts.max()) >= n):
            return f"{name}[{i}].points index outside {of} of {n} points"
    return None


def _tracks(items: object, n_instances: int) -> str | None:
    """The optional ``tracks`` output: None, or TrackedInstance-like items."""
    if items is None:
        return None
    if not isinstance(items, (list, tuple)):
        return f"tracks is a {type(items).__name__}, expected None or a list of TrackedInstance"
    ids = set()
    for i, k in enumerate(items):
        tid, inst = getattr(k, "id", None), getattr(k, "instance", None)
        if not isinstance(tid, (int, np.integer)) or tid < 1 or tid in ids:
            return f"tracks[{i}].id must be a unique integer >= 1, got {tid!r}"
        ids.add(int(tid))
        if not isinstance(inst, (int, np.integer)) or not -1 <= inst < n_instances:
            return f"tracks[{i}].instance must be -1 or index the {n_instances} instances"
        for name in ("centroid", "velocity") + (("heading",) if hasattr(k, "heading") else ()):
            try:
                v = np.asarray(getattr(k, name, None), np.float64)
            except (TypeError, ValueError):
                v = np.zeros(0)
            if v.shape != (2,) or not np.all(np.isfinite(v)):
                return f"tracks[{i}].{name} must be 2 finite numbers"
    return None


def contract_problem(det: object, n_live: int, n_map: int) -> str | None:
    """The first way ``det`` breaks the contract for these cloud sizes, or None."""
    if not isinstance(det, Detection):
        return f"detect returned {type(det).__name__}, expected a lasersam.Detection"
    live, map_ = "the live cloud", "the map cloud"
    checks = (
        lambda: _bool_array("changed", det.changed, n_live, live),
        lambda: _bool_array("in_view", det.in_view, n_live, live),
        lambda: _bool_array("off_map", det.off_map, n_live, live, optional=True),
        lambda: _bool_array("removed", det.removed, n_map, map_, optional=True),
        lambda: _instances("instances", det.instances, n_live, live),
        lambda: _instances("removed_instances", det.removed_instances, n_map, map_),
        lambda: None if det.map_view is None else _bool_array(
            "map_view.in_view", getattr(det.map_view, "in_view", None), n_map, map_),
        lambda: _timings(det.timings),
        lambda: _tracks(getattr(det, "tracks", None), len(det.instances)),
    )
    for check in checks:
        problem = check()
        if problem is not None:
            return problem
    return None


def _timings(timings: object) -> str | None:
    if not isinstance(timings, dict):
        return f"timings is a {type(timings).__name__}, expected a dict of ms"
    for k, v in timings.items():
        if isinstance(v, bool) or not isinstance(v, (int, float, np.number)) \
                or not np.isfinite(v):
            return f"timings[{k!r}] is {v!r}, expected a finite number of ms"
    return None


def check_detection(det: object, n_live: int, n_map: int, method: str,
                    frame: int | None = None, scenario: str | None = None) -> Detection:
    """``det`` if it keeps the contract for these cloud sizes, else :class:`DetectorError`."""
    problem = contract_problem(det, n_live, n_map)
    if problem is not None:
        raise DetectorError(method, problem, frame, scenario)
    return det  # type: ignore[return-value]


def _run(fn: Callable[[], T], timeout_s: float | None) -> tuple[bool, T | None]:
    """(finished, value) of ``fn()``; with ``timeout_s`` on a daemon thread (module doc)."""
    if timeout_s is None:
        return True, fn()
    box: dict[str, Any] = {}
    done = threading.Event()

    def target() -> None:
        try:
            box["value"] = fn()
        except BaseException as exc:  # handed back to the caller's thread
            box["error"] = exc
        finally:
            done.set()

    threading.Thread(target=target, name="lasersam-detector", daemon=True).start()
    if not done.wait(timeout_s):
        return False, None
    if "error" in box:
        raise box["error"]
    return True, box["value"]


def call_detect(detector: Any, method: str, map_cloud: Any, live_cloud: Any,
                T_cam_map: Any, T_cam_live: Any, *, frame: int | None = None,
                scenario: str | None = None, timeout_s: float | None = None,
                **kwargs: Any) -> Detection:
    """``detector.detect(...)``, checked (module docstring); :class:`DetectorError` if not.

    ``kwargs`` go to ``detect`` (``no_return_dirs``, ``T_world_map``, ...).
    """
    def call() -> Any:
        return detector.detect(map_cloud, live_cloud, T_cam_map, T_cam_live, **kwargs)

    try:
        finished, det = _run(call, timeout_s)
    except Exception as exc:  # the detector's own error, as one line
        raise DetectorError(method, f"detect raised {_raised(exc)}", frame, scenario) from exc
    if not finished:
        raise DetectorError(method, f"detect did not return within {timeout_s:g} s "
                            "(--detector-timeout-s; the call was abandoned)", frame, scenario,
                            kind="timeout")
    return check_detection(det, len(live_cloud), len(map_cloud), method, frame, scenario)


def build_checked(build: Callable[[], T], method: str, scenario: str | None = None) -> T:
    """``build()`` (a factory call); its exception as a :class:`DetectorError` (frame None).

    A :class:`DetectorError` from ``build`` passes unchanged; other errors of the spec
    (``DetectorSpecError``: the factory failed, or returned no detector) become one.
    """
    try:
        return build()
    except DetectorError:
        raise
    except Exception as exc:
        raise DetectorError(method, str(exc).removeprefix(f"--method {method!r}: "),
                            None, scenario) from exc


def warm_up_checked(detector: object, method: str, scenario: str | None = None) -> None:
    """The detector's optional ``warm_up()``; a failure as a :class:`DetectorError` (frame None).

    Not bounded by a timeout: once-per-teach work may take far longer than a frame.
    """
    fn = getattr(detector, "warm_up", None)
    if not callable(fn):
        return
    try:
        fn()
    except Exception as exc:
        raise DetectorError(method, f"warm_up failed ({_raised(exc)})", None, scenario) from exc
