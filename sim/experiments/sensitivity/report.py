"""A sweep's outputs, drawn from its records only: pooled rows, tables, one JSON, the curves.

- :func:`pool`: per combination of axis values, each method's TP/FP/FN summed over scenarios
  and frames before the ratios (as Table I pools);
- :func:`write_outputs`: ``tables/<axis=value+...>.md`` (Table I at that value),
  ``summary.md`` (pooled IoU / precision / recall of every method at every value),
  ``sensitivity.json`` (axes, settings, every record, the pooled rows) and ``curves*.png``.

Curves: IoU, precision and recall (full view) against the first axis, one line per method; the
paper's Table I figure of each method with a paper row is a dotted horizontal line in its colour
(it is one number, measured on real data without perturbation). With several axes there is one
figure per combination of the other axes' values.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from sim.experiments.paper_table import format_rows_markdown, paper_figures
from sim.experiments.sensitivity.axes import Point, point_name
from sim.experiments.table1.methods import MethodSpec
from sim.experiments.table1.tally import MethodTally
from sim.io.results import atomic_file, write_json_atomic

FIGURES = ("iou", "precision", "recall")
UNITS = {"pose_error": "sigma [m]", "lateral_offset": "[m]", "weather": "[returns/s]",
         "intensity_noise": "(blend with uniform noise)", "sensor": "(LiDAR preset)"}


def pool(records: Sequence[dict[str, Any]], points: Sequence[Point]) -> list[dict[str, Any]]:
    """``[{"axes": {...}, "scenarios": [...], "frames": n, "rows": [...]}]`` per point, in order.

    Points without any record are left out; rows follow the records' method order. A
    method that failed in any record of the point has its row's ``failed`` set (that
    failure's JSON), else None.
    """
    out = []
    for point in points:
        recs = [r for r in records if tuple(r["axes"].items()) == tuple(point)]
        if not recs:
            continue
        tallies: dict[str, tuple[MethodSpec, str, MethodTally]] = {}
        failed: dict[str, Any] = {}
        for rec in recs:
            for m in rec["methods"]:
                if m.get("failed"):
                    failed.setdefault(m["key"], m["failed"])
                t = MethodTally(counts={k: list(v) for k, v in m["counts"].items()},
                                runtimes_ms=list(m["runtimes_ms"]),
                                removed=None if m["removed"] is None else list(m["removed"]),
                                self_check=[(bool(a), float(c))
                                            for a, c in m.get("self_check") or []])
                if m["key"] not in tallies:
                    spec = MethodSpec(m["key"], m["label"], m["method"], m["prompts"])
                    tallies[m["key"]] = (spec, m["segmenter"], MethodTally())
                tallies[m["key"]][2].merge(t)
        out.append({
            "axes": dict(point),
            "scenarios": sorted(r["scenario"] for r in recs),
            "frames": sum(int(r["frames"]) for r in recs),
            "rows": [{**t.row(spec, seg), "failed": failed.get(spec.key)}
                     for spec, seg, t in tallies.values()],
        })
    return out


def format_summary(pooled: Sequence[dict[str, Any]]) -> str:
    """Markdown: one line per point, IoU / precision / recall (full view, %) per method."""
    if not pooled:
        return "(no finished points)"
    axes = list(pooled[0]["axes"])
    keys = [r["key"] for r in pooled[0]["rows"]]
    head = "| " + " | ".join(axes) + " | frames | " + " | ".join(keys) + " |"
    lines = [head, "|" + "---|" * (len(axes) + 1 + len(keys))]
    for p in pooled:
        by_key = {r["key"]: r for r in p["rows"]}
        cells = [str(v) for v in p["axes"].values()] + [str(p["frames"])]
        for k in keys:
            if k in by_key and by_key[k].get("failed"):
                cells.append("failed")
                continue
            f = by_key[k]["full"] if k in by_key else None
            cells.append("-" if f is None else " / ".join(
                "-" if f[x] is None else f"{100 * f[x]:.1f}" for x in FIGURES))
        lines.append("| " + " | ".join(cells) + " |")
    failures = sorted({r["failed"]["reason"] for p in pooled for r in p["rows"]
                       if r.get("failed")})
    notes = "".join(f"\n- failed: {f}" for f in failures)
    return "\n".join(lines) + "\n\nCells: IoU / precision / recall (full view, %), pooled " \
        "over scenarios and frames; failed: the method failed at that point." + notes + "\n"


def _is_number(v: str) -> bool:
    try:
        float(v)
    except ValueError:
        return False
    return True


def plot_curves(pooled: Sequence[dict[str, Any]], path: Path, title: str = "") -> Path:
    """IoU, precision, recall (full view) against the first axis, one line per method (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    axis = next(iter(pooled[0]["axes"]))
    values = [p["axes"][axis] for p in pooled]
    numeric = all(_is_number(v) for v in values)
    xs = [float(v) for v in values] if numeric else list(range(len(values)))
    keys = [r["key"] for r in pooled[0]["rows"]]
    labels = {r["key"]: r["label"] for r in pooled[0]["rows"]}
    fig, axs = plt.subplots(1, 3, figsize=(16, 5.2), sharey=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, fig_name in zip(axs, FIGURES, strict=True):
        drawn_refs: set[float] = set()
        for i, k in enumerate(keys):
            c = colors[i % len(colors)]
            ys = []
            for p in pooled:
                row = next((r for r in p["rows"] if r["key"] == k), None)
                y = None if row is None else row["full"][fig_name]
                ys.append(float("nan") if y is None else y)
            ax.plot(xs, ys, "o-", color=c, label=labels[k])
            ref = paper_figures(k)
            if ref is not None and ref["full"][fig_name] not in drawn_refs:
                drawn_refs.add(ref["full"][fig_name])
                ax.axhline(ref["full"][fig_name], color=c, ls=":", lw=1.2)
        ax.set_title(f"{fig_name} (full view); dotted: paper Table I")
        ax.set_xlabel(f"{axis} {UNITS.get(axis, '')}".strip())
        if not numeric:
            ax.set_xticks(xs, values)
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
    axs[0].set_ylabel("pooled over scenarios and frames")
    axs[0].legend(fontsize=7, loc="lower left")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    with atomic_file(path, "wb") as f:
        fig.savefig(f, dpi=110, format="png")
    plt.close(fig)
    return path


def write_outputs(out_dir: str | Path, axes: dict[str, tuple[str, ...]], points: Sequence[Point],
                  records: Sequence[dict[str, Any]], settings: dict[str, Any]) -> list[Path]:
    """Write the tables, summary, JSON and curves (see the module doc); returns the paths."""
    out = Path(out_dir)
    pooled = pool(records, points)
    written = []
    (out / "tables").mkdir(parents=True, exist_ok=True)
    for p in pooled:
        name = point_name(tuple(p["axes"].items()))
        md = (f"# Table I at {name}\n\n{p['frames']} frames from "
              f"{', '.join(p['scenarios'])}\n\n" + format_rows_markdown(p["rows"]) + "\n")
        path = out / "tables" / f"{name}.md"
        with atomic_file(path) as f:
            f.write(md)
        written.append(path)
    summary = out / "summary.md"
    with atomic_file(summary) as f:
        f.write(format_summary(pooled))
    written.append(summary)
    written.append(write_json_atomic(out / "sensitivity.json", {
        "axes": axes, "settings": settings, "pooled": pooled,
        "records": sorted(records, key=lambda r: (r["scenario"], list(r["axes"].items())))}))
    if pooled:
        names = list(axes)
        groups: dict[tuple[tuple[str, str], ...], list[dict[str, Any]]] = {}
        for p in pooled:
            rest = tuple((a, p["axes"][a]) for a in names[1:])
            groups.setdefault(rest, []).append(p)
        for rest, group in groups.items():
            stem = "curves" + ("" if not rest else "_" + point_name(rest))
            written.append(plot_curves(group, out / f"{stem}.png", point_name(rest)))
    return written
