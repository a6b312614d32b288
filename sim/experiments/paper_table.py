"""Table I writers: our point-wise figures beside the paper's, as Markdown and JSON.

The paper's Table I (``paper/lasersam.tex``, "Point-Wise Comparison of LaserSAM to Change
Detection Baseline Algorithms") is held in :data:`PAPER_TABLE_I`; figures are fractions in
[0, 1] and run times in milliseconds (mean, std). The paper's LaserSAM rows use SAM on its
authors' hardware and data; ours use the segmenter named in each row, on simulated scans.

An evaluation result (what :func:`sim.experiments.table1.evaluate` returns and ``table.json``
holds) is a plain dict::

    {"rows": [row, ...], "scenarios": {name: {"frames": n, "rows": [row, ...]}},
     "frames": n_total, "settings": {...}, "notes": [str, ...]}

    row = {"key": "lasersam_3d", "label": str, "method": str, "prompts": "3d" | "pixel",
           "segmenter": str, "frames": n,
           "full": {"iou", "precision", "recall", "tp", "fp", "fn"},
           "corridor": {"iou", "precision", "recall", "tp", "fp", "fn"},
           "runtime_ms": {"mean", "std", "n"},
           "removed": {"iou", "precision", "recall", "tp", "fp", "fn"} | None}

``removed`` scores removed-object detection over map points (LaserSAM rows that report
removed objects, on frames with removed-object truth); None ("n/a") without such truth.
``failed``: None, or the method's failure (``{"method", "scenario", "frame", "kind",
"message", "reason"}``, :class:`lasersam.detectors.DetectorError`): the row's figures are then
those of the frames before it, and the Markdown shows the row as failed, its reason listed
under "Failed rows"; the result's ``failed`` lists every failure.

Figures that are undefined (no positive prediction for a precision, say) are None.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

from sim.io.results import to_jsonable, write_json_atomic, write_text_atomic


class PaperRow(NamedTuple):
    """One row of the paper's Table I: fractions in [0, 1]; run time mean and std in ms."""

    label: str
    full: tuple[float, float, float]  # IoU, precision, recall over the full field of view
    corridor: tuple[float, float, float]  # IoU, precision, recall, corridor filtered
    runtime_ms: tuple[float, float]  # mean, std


# Paper, Table I (tab:quantResults). Keys are the method keys used by sim.experiments.table1.
PAPER_TABLE_I: dict[str, PaperRow] = {
    "pixel_baseline": PaperRow(
        "Pixel Difference Baseline", (0.137, 0.153, 0.559), (0.215, 0.280, 0.480), (5.7, 1.2)
    ),
    "lasersam_pixel": PaperRow(
        "LaserSAM with Pixel Difference Prompts",
        (0.282, 0.397, 0.494),
        (0.471, 0.680, 0.605),
        (281.3, 27.9),
    ),
    "3d_baseline": PaperRow(
        "3D Difference Baseline", (0.565, 0.955, 0.580), (0.586, 0.970, 0.597), (80.6, 13.2)
    ),
    "lasersam_3d": PaperRow(
        "LaserSAM with 3D Difference Prompts",
        (0.733, 0.865, 0.828),
        (0.804, 0.944, 0.845),
        (356.2, 30.9),
    ),
}

# Our row key -> the paper row it is compared with (SAM rows compare with the LaserSAM rows).
PAPER_ROW_FOR: dict[str, str] = {
    "pixel_baseline": "pixel_baseline",
    "lasersam_pixel": "lasersam_pixel",
    "3d_baseline": "3d_baseline",
    "lasersam_3d_paper": "lasersam_3d",
    "lasersam_3d": "lasersam_3d",
    "lasersam_sam_pixel": "lasersam_pixel",
    "lasersam_sam_3d": "lasersam_3d",
}

_FIGURES = ("iou", "precision", "recall")


def paper_figures(key: str) -> dict[str, Any] | None:
    """The paper's figures for our row ``key`` as a JSON dict, or None if it has no paper row."""
    ref = PAPER_ROW_FOR.get(key)
    if ref is None:
        return None
    row = PAPER_TABLE_I[ref]
    return {
        "label": row.label,
        "full": dict(zip(_FIGURES, row.full, strict=True)),
        "corridor": dict(zip(_FIGURES, row.corridor, strict=True)),
        "runtime_ms": {"mean": row.runtime_ms[0], "std": row.runtime_ms[1]},
    }


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.1f}%"


def _ms(r: dict[str, Any] | None) -> str:
    if not r or r.get("mean") is None:
        return "-"
    std = r.get("std")
    return f"{r['mean']:.1f}" if std is None else f"{r['mean']:.1f} ± {std:.1f}"


def _cell(ours: str, paper: str | None) -> str:
    return ours if paper is None else f"{ours} ({paper})"


def format_rows_markdown(
    rows: Sequence[dict[str, Any]], *, with_paper: bool = True, counts: bool = False
) -> str:
    """A Markdown table of ``rows``: each cell "ours (paper)" where the paper has the figure.

    ``counts`` adds a column with the pooled point counts TP / FP / FN of the full view.
    """
    head = (
        "| Method | Segmenter | Frames | IoU | Precision | Recall "
        "| Corridor IoU | Corridor precision | Corridor recall | Run time (ms) |"
    )
    if counts:
        head += " TP / FP / FN |"
    lines = [head, "|" + "---|" * (11 if counts else 10)]
    for row in rows:
        paper = paper_figures(row["key"]) if with_paper else None
        cells = [row["label"], row.get("segmenter", "-"), str(row.get("frames", "-"))]
        if row.get("failed"):  # no figures for a method that did not finish
            cells[0] += " **(failed)**"
            cells += ["failed"] * 7 + (["-"] if counts else [])
            lines.append("| " + " | ".join(cells) + " |")
            continue
        for view in ("full", "corridor"):
            for fig in _FIGURES:
                ref = _pct(paper[view][fig]) if paper else None
                cells.append(_cell(_pct(row[view][fig]), ref))
        cells.append(_cell(_ms(row.get("runtime_ms")), _ms(paper["runtime_ms"]) if paper else None))
        if counts:
            f = row["full"]
            cells.append(f"{f['tp']} / {f['fp']} / {f['fn']}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def format_removed_markdown(rows: Sequence[dict[str, Any]]) -> str:
    """Removed-object detection (map points) of the rows that report removed objects.

    A row without removed-object truth (no removed objects in the scenarios, or no truth for
    them) shows "n/a".
    """
    lines = ["| Method | IoU | Precision | Recall | TP / FP / FN |", "|---|---|---|---|---|"]
    for row in rows:
        if row.get("method") != "lasersam" or row["key"] == "lasersam_3d_paper":
            continue
        r = row.get("removed")
        if r is None:
            lines.append(f"| {row['label']} | n/a | n/a | n/a | n/a |")
        else:
            cells = [_pct(r[f]) for f in _FIGURES] + [f"{r['tp']} / {r['fp']} / {r['fn']}"]
            lines.append(f"| {row['label']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def format_markdown(result: dict[str, Any]) -> str:
    """The whole ``table.md``: pooled table, per-scenario tables, settings and notes."""
    settings = result.get("settings", {})
    parts = [
        "# Table I: point-wise change detection, ours (paper)",
        "",
        f"Open-loop evaluation over {result.get('frames', 0)} repeat frames of "
        f"{len(result.get('scenarios', {}))} scenario(s); figures pooled over all frames "
        "(point-wise TP/FP/FN summed, then IoU = TP/(TP+FP+FN)). In brackets: the paper's "
        "Table I, measured with SAM on real Warthog data.",
        "",
        format_rows_markdown(result["rows"]),
        "",
        "Removed objects (map points of teach objects gone in the repeat; n/a: no truth):",
        "",
        format_removed_markdown(result["rows"]),
    ]
    for name, sc in result.get("scenarios", {}).items():
        parts += ["", f"## {name} ({sc.get('frames', 0)} frames)", ""]
        parts.append(format_rows_markdown(sc["rows"], with_paper=False, counts=True))
    failed = result.get("failed") or []
    if failed:
        parts += ["", "## Failed rows", ""]
        parts += [f"- {f['reason']}" for f in failed]
    if settings:
        parts += ["", "## Settings", ""]
        parts += [f"- {k}: {v}" for k, v in settings.items()]
    notes = result.get("notes", [])
    if notes:
        parts += ["", "## Notes", ""]
        parts += [f"- {n}" for n in notes]
    return "\n".join(parts) + "\n"


def write_tables(result: dict[str, Any], out_dir: str | Path) -> tuple[Path, Path]:
    """Write ``table.md`` and ``table.json`` (with the paper's figures beside each row).

    Both are written atomically. Returns (markdown path, json path).
    """
    out = Path(out_dir)
    data = to_jsonable(result)
    for row in data["rows"]:
        row["paper"] = paper_figures(row["key"])
    md = write_text_atomic(out / "table.md", format_markdown(result))
    js = write_json_atomic(out / "table.json", data)
    return md, js
