"""Detectors that misbehave, each in one way: the tests of the detector contract's boundary.

Used by import spec (``bad_detectors:raises[at=2]``) with ``tests/plugins`` on ``sys.path`` and
``PYTHONPATH``. Each detector answers "nothing changed" (``changed`` all False, ``in_view``
the camera's view) until its misbehaviour starts:

- options ``at`` (default 0): the 0-based ``detect`` call from which it misbehaves;
  ``seed``: misbehave only in the episode of this seed (the context's), else never;
- ``long_changed``: ``changed`` three entries longer than the live cloud;
- ``int_changed``: ``changed`` as int64 0/1 (an index array, not a mask);
- ``nan_changed``: ``changed`` as float64 with NaN;
- ``raises``: ``RuntimeError`` from ``detect``;
- ``sleeps``: ``detect`` sleeps ``sleep_s`` seconds (default 30) before answering;
- ``factory_fails``: the factory raises once it is given teach keyframes (a check without a
  teach passes, as a detector that reads its keyframes at construction);
- ``warm_up_fails``: ``warm_up`` raises.
"""

from __future__ import annotations

import time

import numpy as np

from lasersam import Detection
from lasersam.detectors import DetectorContext, camera_view


class Quiet:
    """Nothing changed, until call ``at`` (in the episode of ``seed``, if given)."""

    method = "bad"

    def __init__(self, context: DetectorContext, how: str) -> None:
        opts = dict(context.options)
        self.perception, self.how = context.perception, how
        self.at = int(opts.get("at", 0))
        self.sleep_s = float(opts.get("sleep_s", 30.0))
        self.armed = "seed" not in opts or int(opts["seed"]) == context.seed
        self.calls = 0

    def detect(self, map_cloud, live_cloud, T_cam_map, T_cam_live, **_):
        """All False; from call ``at`` on, the misbehaviour named by ``how``."""
        call, self.calls = self.calls, self.calls + 1
        n = len(live_cloud)
        in_view = camera_view(self.perception, live_cloud, T_cam_live)
        changed = np.zeros(n, bool)
        if not self.armed or call < self.at:
            return Detection(self.method, changed, in_view)
        if self.how == "raises":
            raise RuntimeError(f"boom on call {call}")
        if self.how == "sleeps":
            time.sleep(self.sleep_s)
        if self.how == "long_changed":
            changed = np.zeros(n + 3, bool)
        if self.how == "int_changed":
            changed = changed.astype(np.int64)
        if self.how == "nan_changed":
            changed = np.full(n, np.nan)
        return Detection(self.method, changed, in_view)


class FailsWarmUp(Quiet):
    """``warm_up`` raises."""

    def warm_up(self) -> None:
        raise RuntimeError("no map for me")


def long_changed(context: DetectorContext) -> Quiet:
    return Quiet(context, "long_changed")


def int_changed(context: DetectorContext) -> Quiet:
    return Quiet(context, "int_changed")


def nan_changed(context: DetectorContext) -> Quiet:
    return Quiet(context, "nan_changed")


def raises(context: DetectorContext) -> Quiet:
    return Quiet(context, "raises")


def sleeps(context: DetectorContext) -> Quiet:
    return Quiet(context, "sleeps")


def quiet(context: DetectorContext) -> Quiet:
    return Quiet(context, "quiet")


def factory_fails(context: DetectorContext) -> Quiet:
    if len(context.keyframes):
        raise ValueError(f"cannot use {len(context.keyframes)} keyframes")
    return Quiet(context, "quiet")


def warm_up_fails(context: DetectorContext) -> FailsWarmUp:
    return FailsWarmUp(context, "quiet")
