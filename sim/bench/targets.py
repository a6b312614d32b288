"""The speed and quality targets of the benchmarks: one table, shown by ``lasersam bench``.

Each :class:`Target` names a figure of one benchmark's result dict and what it must reach
(``op`` and ``value``); a target without ``op`` is a figure reported only (env steps/s).
Figures are medians where the benchmark repeats a measurement (see each benchmark's module),
and a ratio of two timings taken in the same run where the target is a speed-up.
"""

from __future__ import annotations

import operator
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

Op = Literal["<=", ">=", "=="]
_OPS: dict[str, Callable[[Any, Any], bool]] = {
    "<=": operator.le,
    ">=": operator.ge,
    "==": operator.eq,
}


@dataclass(frozen=True)
class Target:
    """One figure of a benchmark and its target.

    ``benchmark``: the ``lasersam bench`` target that measures it; ``figure``: the key in its
    result dict; ``label``: what it is, for the table; ``op``/``value``: the target (None: the
    figure is reported only); ``unit``: printed after the numbers; ``segmenter``: perception
    only, the segmenter the target is for (a result names its ``segmenter``; none: geometric).
    """

    benchmark: str
    figure: str
    label: str
    op: Op | None = None
    value: float | bool | None = None
    unit: str = ""
    segmenter: str | None = None

    def applies(self, result: dict[str, Any]) -> bool:
        """Whether this target rates ``result`` (one benchmark's result dict)."""
        return self.segmenter is None or result.get("segmenter", "geometric") == self.segmenter

    def met(self, measured: Any) -> bool | None:
        """Whether ``measured`` meets the target; None if there is no target or no figure."""
        if self.op is None or measured is None:
            return None
        return bool(_OPS[self.op](measured, self.value))

    def text(self) -> str:
        """The target as text, e.g. ``<= 8 ms``; ``-`` when the figure is reported only."""
        if self.op is None:
            return "-"
        return f"{self.op} {self.value}{' ' + self.unit if self.unit else ''}"


#: ``lasersam bench localization``'s scenarios (:data:`sim.bench.localization.SCENARIOS`, kept
#: equal by a test; not imported: this table loads without the robot's modules)
LOCALIZATION_SCENARIOS: tuple[str, ...] = (
    "flat_lot", "forest", "pedestrian_triggered@19", "loc_three_poles", "loc_straight_track",
    "loc_tree_corridor", "loc_snowfield")

TARGETS: tuple[Target, ...] = (
    Target("lidar", "lidar_scan_ms", "LiDAR scan, 128 x 1024, noise, intensity, motion", "<=", 8.0,
           "ms"),
    Target("lidar", "scan_speedup_vs_mujoco", "LiDAR scan vs MuJoCo mj_multiRay, same run", ">=",
           50.0, "x"),
    Target("tracking", "lateral_median_m_at_1.0", "tracking error on detours at 1.0 m/s, median",
           "<=", 0.15, "m"),
    Target("tracking", "lateral_p95_m_at_1.0", "tracking error on detours at 1.0 m/s, p95", "<=",
           0.35, "m"),
    # measured over 50 episodes, or projected from the trend of fewer (bench all: 15)
    Target("memory", "growth_50_mb", "resident memory growth over 50 episodes, one process",
           "<=", 50.0, "MB"),
    Target("lidar", "agreement", "LiDAR rays agreeing with mj_multiRay (1 cm)", ">=", 0.995),
    Target("perception", "total_ms", "perception (geometric) per frame", "<=", 20.0, "ms",
           segmenter="geometric"),
    # LaserSAM's own map-to-live registration before rendering (lasersam.align), per frame
    Target("perception", "self_check_ms", "self-check (map-to-live GICP) per frame", "<=", 3.0,
           "ms", segmenter="geometric"),
    Target("perception", "self_check_map_ms", "self-check's map target, once per map", unit="ms",
           segmenter="geometric"),
    # 3 Hz LaserSAM frames (both views, the frame's prompts) on a 2-core CPU
    Target("perception", "tracking_ms", "temporal LaserSAM's tracking per frame (geometric)",
           "<=", 3.0, "ms", segmenter="geometric"),
    Target("perception", "temporal_overhead_ms",
           "temporal frame less single-frame (track prompts' segmentation included)", unit="ms",
           segmenter="geometric"),
    Target("perception", "total_ms", "perception (mobile_sam) per frame", "<=", 330.0, "ms",
           segmenter="mobile_sam"),
    Target("planner", "replan_ms_median", "planner replan, median", "<=", 30.0, "ms"),
    Target("planner", "replan_ms_p90", "planner replan, p90", "<=", 60.0, "ms"),
    Target("planner", "success_rate", "planner success over seeded layouts", ">=", 0.98),
    Target("planner", "dense_replan_ms_median", "planner replan in dense fields, median", "<=",
           20.0, "ms"),
    Target("planner", "dense_replan_ms_p90", "planner replan in dense fields, p90", "<=", 40.0,
           "ms"),
    Target("planner", "dense_success_rate", "planner drives through seeded dense fields", ">=",
           0.95),
    Target("env", "steps_per_s_random", "gym env steps/s, random actions", unit="/s"),
    Target("env", "steps_per_s_reference", "gym env steps/s, reference policy", unit="/s"),
    Target("sweep", "speedup", "sweep, 2 workers vs 1, same episodes", ">=", 1.8, "x"),
    Target("declutter", "declutter_ms", "weather pre-filter (default) per 131k-point scan", "<=",
           3.0, "ms"),
    Target("localization", "icp_max_m",
           "localization error (default icp), max over scans, single shot", "<=", 0.3, "m"),
    Target("localization", "icp_p95_minus_best_peer_m",
           "localization p95, default icp minus the best peer, single shot", "<=", 0.0, "m"),
    Target("localization", "icp_ms", "localization (default icp) per scan, median, single shot",
           "<=", 10.0, "ms"),
    Target("localization", "icp_cpu_ms",
           "localization (default icp) per scan, median process CPU, single shot", unit="ms"),
    Target("localization", "kiss_icp_p95_m", "localization p95, KISS-ICP registration, single shot",
           unit="m"),
    Target("localization", "genz_icp_p95_m", "localization p95, GenZ-ICP registration, single shot",
           unit="m"),
    Target("localization", "seq_icp_max_m",
           "localization error (default icp), max over frames, sequence", "<=", 0.3, "m"),
    Target("localization", "seq_icp_p95_minus_best_peer_m",
           "localization p95, default icp minus the best peer, sequence", "<=", 0.0, "m"),
    Target("localization", "seq_icp_ms", "localization (default icp) per scan, median, sequence",
           "<=", 10.0, "ms"),
    Target("localization", "seq_icp_cpu_ms",
           "localization (default icp) per scan, median process CPU, sequence", unit="ms"),
    Target("localization", "seq_kiss_icp_p95_m", "localization p95, KISS-ICP, sequence",
           unit="m"),
    Target("localization", "seq_genz_icp_p95_m", "localization p95, GenZ-ICP, sequence",
           unit="m"),
    Target("sweep", "identical_results", "sweep results identical on 1 and 2 workers", "==", True),
    Target("localization", "seq_icp_nees_inside",
           "scenarios whose mean NEES (default icp covariance) is inside its 95 % bounds",
           ">=", len(LOCALIZATION_SCENARIOS)),
    Target("localization", "seq_icp_nees_inside_eff",
           "scenarios whose mean NEES (default icp covariance) is inside its 95 % bounds for "
           "correlated frames (effective sample size)", ">=", len(LOCALIZATION_SCENARIOS)),
    Target("localization", "seq_odometry_nees_inside_eff",
           "the same for dead reckoning, whose covariance is its exact noise model (the "
           "yardstick's check)", ">=", len(LOCALIZATION_SCENARIOS)),
    Target("localization", "seq_icp_nees",
           "mean NEES, default icp covariance, sequence, every frame (3 DOF: ~3)"),
    Target("localization", "seq_icp_nees_pooled_inside",
           "mean NEES over every frame inside its 95 % chi-square bounds, sequence", "==", True),
    Target("localization", "icp_nees",
           "mean NEES, default icp covariance, single shot (independent scans)"),
    Target("localization", "icp_nees_pooled_inside",
           "mean NEES over every scan inside its 95 % chi-square bounds, single shot", "==",
           True),
    *(Target("localization", f"seq_icp_nees@{s}",
             f"mean NEES, default icp covariance, sequence, {s} (3 DOF: ~3)", unit="")
      for s in LOCALIZATION_SCENARIOS),
    *(Target("localization", f"seq_icp_nees_inside@{s}",
             f"mean NEES inside its 95 % chi-square bounds, sequence, {s}", "==", True)
      for s in LOCALIZATION_SCENARIOS),
    *(Target("localization", f"seq_icp_nees_inside_eff@{s}",
             f"mean NEES inside its 95 % bounds for correlated frames, sequence, {s}", "==",
             True)
      for s in LOCALIZATION_SCENARIOS),
    # bench scale (not in bench all): the longest route against the shortest, worse kind
    Target("scale", "peak_rss_ratio", "peak memory, longest route / shortest", "<=", 1.3, "x"),
    Target("scale", "wall_per_m_ratio", "wall time per metre, slowest length / fastest", "<=",
           1.2, "x"),
    Target("scale", "record_mb_per_km_max", "teach record size per km of route, largest", "<=",
           100.0, "MB"),
    Target("scale", "peak_rss_mb_max", "peak memory (RSS high-water) of a repeat, largest",
           unit="MiB"),
    Target("scale", "realtime_factor_min", "repeat real-time factor, smallest", unit="x"),
)


def target_rows(results: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per target of the benchmarks in ``results`` (benchmark name -> result dict).

    Row: ``benchmark``, ``figure``, ``label``, ``measured`` (None if the result lacks it),
    ``target`` (text), ``met`` (True/False, None when reported only).
    """
    rows = []
    for t in TARGETS:
        if t.benchmark not in results or not t.applies(results[t.benchmark]):
            continue
        measured = results[t.benchmark].get(t.figure)
        rows.append({
            "benchmark": t.benchmark,
            "figure": t.figure,
            "label": t.label,
            "measured": measured,
            "unit": t.unit,
            "target": t.text(),
            "met": t.met(measured),
        })
    return rows


def format_target_table(rows: list[dict[str, Any]]) -> str:
    """The rows of :func:`target_rows` as a plain-text table: figure, measured, target, met."""
    def cell(v: Any, unit: str) -> str:
        if v is None:
            return "-"
        text = f"{v}"
        if isinstance(v, float):  # 4 significant digits below 1, 3 decimals at most above
            text = f"{v:.4g}" if abs(v) < 1 else f"{round(v, 3)}"
        return f"{text}{' ' + unit if unit and not isinstance(v, bool) else ''}"

    def verdict(r: dict[str, Any]) -> str:
        if r["measured"] is None:
            return "missing"  # the benchmark did not report this figure
        return {True: "met", False: "NOT MET", None: "reported"}[r["met"]]

    table = [("figure", "measured", "target", "met")]
    table += [(r["label"], cell(r["measured"], r["unit"]), r["target"], verdict(r)) for r in rows]
    widths = [max(len(r[i]) for r in table) for i in range(4)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip()
             for r in table]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)
