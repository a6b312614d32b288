"""A scenario's ``[criteria]`` checked against an episode's metrics (:mod:`sim.loop.metrics`).

:func:`check_criteria` words one line per failed criterion. The criteria are checked in groups
(outcome, perception, evasions, path, time and end, per change), always in this order, so a
result's failure list is stable. :func:`verdict_text` words the verdict as ``lasersam run``
prints it (also the pytest plugin's failures and ``lasersam sweep --junit-xml``'s).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from sim.loop.metrics import false_evasions_beyond

_MISSING = object()


class _Reader:
    """The metrics being checked and the failures found so far."""

    def __init__(self, metrics: dict) -> None:
        self.metrics = metrics
        self.fails: list[str] = []

    def need(self, *keys: str) -> Any:
        """The metric at ``keys``, or :data:`_MISSING` (a failure) when the results lack it."""
        d: Any = self.metrics
        for k in keys:
            if not isinstance(d, dict) or k not in d:
                self.fails.append(f"metric {'.'.join(keys)} missing from the results")
                return _MISSING
            d = d[k]
        return d


def _fmt(v: object) -> str:
    return "undefined" if v is None else (f"{v:.3f}" if isinstance(v, float) else str(v))


def _outcome(r: _Reader, c: Any) -> None:
    """success, reached_goal, max_collisions, min_changes_avoided."""
    m, fails, need = r.metrics, r.fails, r.need
    reached = c.reached_goal if c.reached_goal is not None else c.success
    end = m.get("end_reason")
    if c.success and not m.get("success"):
        fails.append(f"success expected, got end_reason={end!r}, "
                     f"collisions={m.get('collisions')}")
    if reached and not m.get("reached_goal"):
        fails.append(f"goal not reached (end_reason={end!r})")
    if not reached and m.get("reached_goal"):
        fails.append("goal reached but the scenario expects the robot not to reach it")
    if (n := need("collisions")) is not _MISSING and n > c.max_collisions:
        fails.append(f"collisions {n} > {c.max_collisions}")
    ch = need("changes")
    if ch is not _MISSING:
        want = ch["total"] if c.min_changes_avoided == "all" else c.min_changes_avoided
        if ch["avoided"] < want:
            fails.append(f"changes avoided {ch['avoided']} < {want} (of {ch['total']})")


#: (criterion, label, metric keys) of the lower bounds on perception scores.
_PERCEPTION_BOUNDS = (
    ("min_perception_iou", "perception IoU", ("perception", "iou")),
    ("min_perception_recall", "perception recall", ("perception", "recall")),
    ("min_perception_precision", "perception precision", ("perception", "precision")),
    ("min_corridor_iou", "corridor IoU", ("perception", "corridor", "iou")),
    ("min_corridor_precision", "corridor precision", ("perception", "corridor", "precision")),
)


def _perception(r: _Reader, c: Any) -> None:
    """The min_perception_* and min_corridor_* bounds (0: not checked)."""
    for name, label, keys in _PERCEPTION_BOUNDS:
        bound = getattr(c, name)
        if bound > 0 and (v := r.need(*keys)) is not _MISSING and (v is None or v < bound):
            r.fails.append(f"{label} {_fmt(v)} < {bound}")


def _evasions(r: _Reader, c: Any) -> None:
    """max_false_evasions, no_evasion_beyond_m, must_not_evade, max_evasions."""
    fails, need = r.fails, r.need
    if (n := need("false_evasions")) is not _MISSING and n > c.max_false_evasions:
        fails.append(f"false evasions {n} > {c.max_false_evasions}")
    if c.no_evasion_beyond_m is not None and need("evasion_change_distance_m") is not _MISSING:
        n = false_evasions_beyond(r.metrics, c.no_evasion_beyond_m)
        if n:
            fails.append(f"{n} evasion{'s' * (n != 1)} with no change within "
                         f"{c.no_evasion_beyond_m:g} m of the robot")
    ev = need("evasions") if c.must_not_evade or c.max_evasions is not None else _MISSING
    if ev is not _MISSING:
        if c.must_not_evade and ev > 0:
            fails.append(f"{ev} evasion{'s' * (ev != 1)} (|q| > 0.5 m) but the scenario "
                         f"expects none")
        if c.max_evasions is not None and ev > c.max_evasions:
            fails.append(f"evasions {ev} > {c.max_evasions}")


def _path(r: _Reader, c: Any) -> None:
    """min_clearance_m, max_lateral_deviation_m, min_stops, max_stops."""
    fails, need = r.fails, r.need
    if c.min_clearance_m is not None and (v := need("min_clearance_m")) is not _MISSING \
            and (v is None or v < c.min_clearance_m):
        fails.append(f"min clearance {_fmt(v)} m < {c.min_clearance_m} m")
    if (v := need("max_lateral_deviation_m")) is not _MISSING and v > c.max_lateral_deviation_m:
        fails.append(f"max lateral deviation {v:.2f} m > {c.max_lateral_deviation_m} m")
    stops = need("stops") if c.min_stops or c.max_stops is not None else _MISSING
    if stops is not _MISSING:
        if stops < c.min_stops:
            fails.append(f"stops {stops} < {c.min_stops}")
        if c.max_stops is not None and stops > c.max_stops:
            fails.append(f"stops {stops} > {c.max_stops}")


def _time_and_end(r: _Reader, c: Any) -> None:
    """max_time_s, max_localization_error_m, end_reason."""
    if c.max_time_s is not None and (t := r.need("sim_time_s")) is not _MISSING \
            and t > c.max_time_s:
        r.fails.append(f"episode took {t:.1f} s > max_time_s {c.max_time_s:g} s")
    if c.max_localization_error_m is not None \
            and (e := r.need("localization", "max_error_m")) is not _MISSING \
            and e > c.max_localization_error_m:
        r.fails.append(f"localization error {e:.3f} m > {c.max_localization_error_m} m")
    end = r.metrics.get("end_reason")
    if c.end_reason is not None and end != c.end_reason:
        r.fails.append(f"end_reason {end!r} != {c.end_reason!r}")


def _per_change(r: _Reader, c: Any) -> None:
    """Each ``[[criteria.changes]]`` entry: must_avoid, min_clearance_m."""
    per = r.need("changes", "per_change") if c.changes else []
    if per is _MISSING:
        return
    fails = r.fails
    by_index = {int(d["index"]): d for d in per}
    for cc in c.changes:
        d = by_index.get(cc.index)
        if d is None:
            fails.append(f"change {cc.index}: not in the results")
            continue
        if cc.must_avoid and not d["avoided"]:
            why = "touched" if d["contact"] else "not passed"
            fails.append(f"change {cc.index}: must be avoided, but was {why}")
        v = d["min_clearance_m"]
        if cc.min_clearance_m is not None and (v is None or v < cc.min_clearance_m):
            fails.append(f"change {cc.index}: min clearance {_fmt(v)} m < "
                         f"{cc.min_clearance_m} m")


_GROUPS: tuple[Callable[[_Reader, Any], None], ...] = (
    _outcome, _perception, _evasions, _path, _time_and_end, _per_change)


def check_criteria(metrics: dict, criteria: object) -> list[str]:
    """Compare metrics with a scenario's ``[criteria]`` (a ``CriteriaConfig``).

    Returns one human-readable line per failed criterion (empty list = pass). A metric the
    criterion needs that ``metrics`` lacks (a result of an older version) is a failure too.
    """
    r = _Reader(metrics)
    for group in _GROUPS:
        group(r, criteria)
    return r.fails


def verdict_text(failures: Sequence[str], scenario_name: str) -> str:
    """The verdict as ``lasersam run`` prints it, from :func:`check_criteria`'s lines.

    ``criteria: held (NAME's [criteria])``, or ``criteria: FAILED (N of NAME's [criteria])``
    followed by one indented ``  - reason`` line per failure.
    """
    if not failures:
        return f"criteria: held ({scenario_name}'s [criteria])"
    return "\n".join([f"criteria: FAILED ({len(failures)} of {scenario_name}'s [criteria])",
                      *(f"  - {f}" for f in failures)])
