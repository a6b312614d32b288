"""The sweep aggregate as a plain-text table (what ``lasersam sweep`` prints)."""

from __future__ import annotations

from typing import Any


def _fmt_rate(r: dict[str, Any]) -> str:
    if r["rate"] is None:
        return "-"
    lo, hi = r["ci"]
    return f"{100 * r['rate']:.0f}% [{100 * lo:.0f}-{100 * hi:.0f}] ({r['k']}/{r['n']})"


def _fmt_mean(m: dict[str, Any], scale: float = 1.0, unit: str = "") -> str:
    if m["mean"] is None:
        return "-"
    if m["ci"] is None:
        return f"{scale * m['mean']:.2f}{unit}"
    lo, hi = m["ci"]
    return f"{scale * m['mean']:.2f}{unit} [{scale * lo:.2f}-{scale * hi:.2f}]"


def _fmt_per_km(r: dict[str, Any]) -> str:
    if r["rate"] is None:
        return "-"
    lo, hi = r["ci"]
    return f"{r['rate']:.2f} [{lo:.2f}-{hi:.2f}] ({r['k']})"


def format_aggregate(agg: dict[str, Any]) -> str:
    """A plain-text table of the aggregate: one row per scenario and one overall row.

    "criteria held": the episodes whose scenario's own ``[criteria]`` held (a ``blocked``
    scenario that must stop holds its criteria with 0% success). "static avoided": changes
    other than pedestrians; "detected hit": collisions with a change the obstacle memory held
    for at least the stopping time; per km (false evasions, safety stops, yields to crossing
    traffic): over the distance driven, exact Poisson intervals. "n": the episodes in the
    figures; "failed": the episodes whose detector failed (left out of the figures; their
    reasons are listed under the table).
    """
    header = ("scenario", "n", "criteria held", "success", "static avoided", "collisions/ep",
              "detected hit", "false ev/km", "stops/km", "yields/km", "IoU", "failed")
    rows = [header]
    items = [*agg["scenarios"].items(), ("overall", agg["overall"])]
    for name, s in items:
        rows.append(
            (
                name,
                str(s["episodes"]),
                _fmt_rate(s["criteria_held"]) if "criteria_held" in s else "-",
                _fmt_rate(s["success"]),
                _fmt_rate(s["static_changes_avoided"]) if "static_changes_avoided" in s
                else _fmt_rate(s["changes_avoided"]),
                _fmt_mean(s["collisions"]),
                str(s["collisions_by_kind"]["detected_object"]["count"])
                if "collisions_by_kind" in s else "-",
                _fmt_per_km(s["per_km"]["false_evasions"]) if "per_km" in s else "-",
                _fmt_per_km(s["per_km"]["safety_stops"]) if "per_km" in s else "-",
                _fmt_per_km(s["per_km"]["yields"]) if "per_km" in s else "-",
                _fmt_mean(s["iou"]),
                str(s.get("failed", 0)),
            )
        )
    widths = [max(len(r[i]) for r in rows) for i in range(len(header))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    note = f"{int(100 * agg['confidence'])}% intervals in brackets ({agg['intervals']})"
    kinds = agg["overall"].get("collisions_by_kind")
    if kinds:
        note += "\ncollisions by kind: " + ", ".join(
            f"{k} {v['count']}" for k, v in kinds.items())
    for name, f in (agg.get("failures") or {}).items():
        note += f"\nfailed in {name}: " + "; ".join(
            f"seed {seed}: {reason}" for seed, reason in zip(f["seeds"], f["reasons"],
                                                              strict=True))
    warned = agg["overall"].get("warnings") or {}
    if warned.get("count"):
        note += (f"\nwarnings: {warned['count']} in {warned['episodes']} episode(s), in their "
                 "records (episodes/<scenario>/seed_<n>.json: warnings)")
    if agg["missing"]:
        note += f"; {len(agg['missing'])} of {agg['expected']} episodes missing (rerun to resume)"
    return "\n".join([*lines, note])
