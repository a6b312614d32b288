"""The detector contract at the boundary: every way a Detection can break it, one line each."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from lasersam import ChangeInstance, Detection, PointCloud
from lasersam.detectors import (
    DetectorError,
    build_checked,
    call_detect,
    check_detection,
    warm_up_checked,
)


def _det(n: int = 5, **fields) -> Detection:
    base = {"changed": np.zeros(n, bool), "in_view": np.ones(n, bool)}
    base.update(fields)
    return Detection("x", **base)


def _problem(det: object, n_live: int = 5, n_map: int = 4) -> str:
    with pytest.raises(DetectorError) as info:
        check_detection(det, n_live, n_map, "pkg.mod:make", frame=12)
    err = info.value
    assert (err.method, err.frame, err.kind) == ("pkg.mod:make", 12, "error")
    assert str(err).startswith("--method pkg.mod:make: frame 12: ") and "\n" not in str(err)
    return err.message


def test_a_detection_that_keeps_the_contract_passes() -> None:
    det = _det(off_map=np.zeros(5, bool), removed=np.zeros(4, bool),
               instances=[ChangeInstance(np.array([0, 4]))],
               removed_instances=[ChangeInstance(np.array([3]))])
    assert check_detection(det, 5, 4, "m") is det
    assert check_detection(_det(0), 0, 0, "m").changed.shape == (0,)


@pytest.mark.parametrize(("fields", "says"), [
    ({"changed": np.zeros(8, bool)}, "changed has 8 entries, the live cloud 5"),
    ({"in_view": np.ones(3, bool)}, "in_view has 3 entries, the live cloud 5"),
    ({"changed": np.zeros(5, np.int64)}, "changed has dtype int64, expected bool"),
    ({"changed": np.full(5, np.nan)}, "changed holds 5 NaN/inf entries"),
    ({"changed": [False] * 5}, "changed is a list, expected a (5,) bool numpy array"),
    ({"changed": np.zeros((5, 1), bool)}, "changed has shape (5, 1)"),
    ({"in_view": None}, "in_view is None"),
    ({"off_map": np.zeros(6, bool)}, "off_map has 6 entries, the live cloud 5"),
    ({"removed": np.zeros(5, bool)}, "removed has 5 entries, the map cloud 4"),
    ({"instances": [ChangeInstance(np.array([5]))]},
     "instances[0].points index outside the live cloud of 5 points"),
    ({"instances": [ChangeInstance(np.array([0.5]))]}, "instances[0].points must be a 1-D int"),
    ({"removed_instances": [ChangeInstance(np.array([4]))]},
     "removed_instances[0].points index outside the map cloud of 4 points"),
    ({"timings": {"total": float("nan")}}, "timings['total'] is nan"),
])
def test_each_broken_field_is_named(fields: dict, says: str) -> None:
    assert says in _problem(_det(**fields))


def test_not_a_detection() -> None:
    assert _problem({"changed": []}) == "detect returned dict, expected a lasersam.Detection"


class _Sleeper:
    def __init__(self) -> None:
        self.release = threading.Event()

    def detect(self, map_cloud, live_cloud, T_cam_map, T_cam_live, **kw):
        self.release.wait(30.0)
        return _det(len(live_cloud))


def test_call_detect_names_a_raise_and_abandons_a_stuck_call() -> None:
    live, map_ = PointCloud(np.zeros((5, 3))), PointCloud(np.zeros((4, 3)))

    class Raiser:
        def detect(self, *a, **k):
            raise KeyError("no such voxel")

    with pytest.raises(DetectorError, match=r"^--method r: boxes frame 3: detect raised "
                                            r"KeyError: 'no such voxel'$"):
        call_detect(Raiser(), "r", map_, live, np.eye(4), np.eye(4), frame=3, scenario="boxes")
    sleeper = _Sleeper()
    with pytest.raises(DetectorError, match="did not return within 0.2 s") as info:
        call_detect(sleeper, "s", map_, live, np.eye(4), np.eye(4), frame=1, timeout_s=0.2)
    assert info.value.kind == "timeout" and info.value.to_json()["frame"] == 1
    sleeper.release.set()
    # a call that returns in time is checked like any other, with kwargs passed through
    seen = {}

    class Echo:
        def detect(self, map_cloud, live_cloud, T_cam_map, T_cam_live, **kw):
            seen.update(kw)
            return _det(len(live_cloud) + 1)

    with pytest.raises(DetectorError, match="changed has 6 entries, the live cloud 5"):
        call_detect(Echo(), "e", map_, live, np.eye(4), np.eye(4), timeout_s=30.0,
                    T_world_map=np.eye(4))
    assert set(seen) == {"T_world_map"}


def test_factory_and_warm_up_failures() -> None:
    def factory():
        raise ValueError("bad voxel size")

    with pytest.raises(DetectorError, match=r"^--method f: bad voxel size$") as info:
        build_checked(factory, "f")
    assert info.value.frame is None

    class WarmUp:
        def warm_up(self):
            raise OSError("disk full")

    with pytest.raises(DetectorError, match=r"warm_up failed \(OSError: disk full\)"):
        warm_up_checked(WarmUp(), "w", "boxes")
    warm_up_checked(object(), "none")  # no warm_up: nothing to do
