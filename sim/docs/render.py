"""Markers in the manual's pages, expanded into Markdown from records and from the code.

A page of ``docs/`` holds HTML comments that MkDocs would drop; the hook ``docs/hooks.py``
(and ``python3 -m sim.docs render``) replaces each with generated Markdown:

- ``<!-- lasersam:record NAME [VIEW] -->``: the record ``docs/results/records/NAME.json``
  rendered by its kind's renderer (:data:`RENDERERS`), followed by its provenance line
  (command, date, machine, CPU, load, commit). ``VIEW`` picks a rendering of that kind
  (``figures`` works for every kind: every number of the record's data);
- ``<!-- lasersam:records -->``: a table of every record;
- ``<!-- lasersam:schema -->``: the scenario schema (:func:`sim.docs.reference.schema_markdown`);
- ``<!-- lasersam:cli -->``: every command's ``--help`` (:func:`sim.docs.reference.cli_markdown`).

A missing or malformed record, an unknown view or marker raises :class:`RecordError`, so the
strict build fails on it. A new kind of record is one more function in :data:`RENDERERS`.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

from sim.docs import RECORDS_DIR

MARKER = re.compile(r"<!--\s*lasersam:([a-z-]+)((?:\s+[^\s>]+)*)\s*-->")
FENCE = re.compile(r"^\s*(`{3,}|~{3,})")
REQUIRED = ("format", "kind", "command", "date", "machine", "load_average", "git", "data")
#: The CPU flags a provenance line names (SIMD and matrix units), when the CPU has them.
SIMD_FLAGS = ("sse4_2", "avx", "avx2", "fma", "f16c", "avx512f", "avx512_vnni", "avx_vnni",
              "avx512_bf16", "amx_bf16", "amx_int8", "asimd", "sve")


class RecordError(ValueError):
    """A record or marker the manual cannot render: one line naming the file and the reason."""


def load_record(name: str, records_dir: Path = RECORDS_DIR) -> dict[str, Any]:
    """Read and check the record ``records_dir/NAME.json``."""
    path = records_dir / f"{name}.json"
    try:
        rec = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise RecordError(f"{path}: no such record") from None
    except (OSError, json.JSONDecodeError) as exc:
        raise RecordError(f"{path}: not a readable JSON record ({exc})") from None
    missing = [k for k in REQUIRED if not isinstance(rec, dict) or k not in rec]
    if missing:
        raise RecordError(f"{path}: not a record: missing {', '.join(missing)}")
    if rec["kind"] not in RENDERERS:
        raise RecordError(f"{path}: unknown kind {rec['kind']!r} "
                          f"(known: {', '.join(sorted(RENDERERS))})")
    return rec


def number(v: Any) -> str:
    """A figure as a table cell: 4 significant digits below 1000, integers as they are."""
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}" if abs(v) < 1000 else f"{v:.1f}"
    return str(v)


def table(header: tuple[str, ...], rows: list[tuple[str, ...]]) -> str:
    """A Markdown table; ``|`` inside cells is escaped."""
    def line(cells: tuple[str, ...]) -> str:
        return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"

    return "\n".join([line(header), "|" + "---|" * len(header), *map(line, rows)])


def flatten(data: Any, prefix: str = "") -> list[tuple[str, Any]]:
    """(dotted key, value) of every number, bool or string in nested dicts (lists skipped)."""
    out: list[tuple[str, Any]] = []
    if isinstance(data, dict):
        for k, v in data.items():
            out += flatten(v, f"{prefix}{k}.")
    elif isinstance(data, (int, float, str, bool)) or data is None:
        out.append((prefix[:-1], data))
    return out


def render_figures(rec: dict[str, Any]) -> str:
    """Every number, flag and word of the record's data, one row each."""
    rows = [(f"`{k}`", number(v)) for k, v in flatten(rec["data"]) if k != "targets"]
    if not rows:
        raise RecordError(f"record of {rec['command']!r} holds no figures")
    return table(("figure", "value"), rows)


def render_bench(rec: dict[str, Any], view: str = "targets") -> str:
    """``lasersam bench ... --json``: its targets (figure, measured, target, met) or figures."""
    if view == "figures":
        return render_figures(rec)
    if view != "targets":
        raise RecordError(f"bench records have the views targets and figures, not {view!r}")
    rows = rec["data"].get("targets") if isinstance(rec["data"], dict) else None
    if not rows:
        return render_figures(rec)
    verdict = {True: "met", False: "not met", None: "reported"}

    def measured(r: dict[str, Any]) -> str:
        v, unit = r["measured"], r.get("unit")
        return number(v) + (f" {unit}" if unit and v is not None and not isinstance(v, bool)
                            else "")

    return table(("figure", "measured", "target", "met"), [
        (r["label"], measured(r), r["target"],
         "missing" if r["measured"] is None else verdict[r["met"]]) for r in rows])


def render_eval(rec: dict[str, Any], view: str = "table") -> str:
    """``lasersam eval`` (``table.json``): Table I pooled (``table``) or IoU per ``scenarios``."""
    from sim.experiments.paper_table import format_rows_markdown

    data = rec["data"]
    if view == "figures":
        return render_figures(rec)
    if view == "table":
        return format_rows_markdown(data["rows"])
    if view != "scenarios":
        raise RecordError(f"eval records have the views table, scenarios and figures, "
                          f"not {view!r}")
    keys = [r["key"] for r in data["rows"]]
    rows = []
    for name, s in data["scenarios"].items():
        by_key = {r["key"]: r for r in s["rows"]}
        cells = [name, str(s["frames"])]
        for k in keys:
            r = by_key.get(k)
            cells.append("-" if r is None else " / ".join(
                "-" if r[v]["iou"] is None else f"{100 * r[v]['iou']:.1f}%"
                for v in ("full", "corridor")))
        rows.append(tuple(cells))
    return table(("scenario", "frames", *(f"{k} IoU full / corridor" for k in keys)), rows)


def render_sweep(rec: dict[str, Any], view: str = "aggregate") -> str:
    """``lasersam sweep`` (``aggregate.json``): the aggregate table the sweep prints."""
    from sim.experiments.sweep.report import format_aggregate

    if view == "figures":
        return render_figures(rec)
    if view != "aggregate":
        raise RecordError(f"sweep records have the views aggregate and figures, not {view!r}")
    return "```text\n" + format_aggregate(rec["data"]) + "\n```"


def render_sensitivity(rec: dict[str, Any], view: str = "summary") -> str:
    """``lasersam eval --vary`` (``sensitivity.json``): the summary table, or its ``curves``.

    ``curves`` is the sweep's own figure (IoU, precision, recall against the first axis),
    drawn from the record at build time and inlined as a PNG.
    """
    import base64
    import tempfile

    from sim.experiments.sensitivity.report import format_summary, plot_curves

    if view == "figures":
        return render_figures(rec)
    if view == "summary":
        return format_summary(rec["data"]["pooled"]).rstrip()
    if view != "curves":
        raise RecordError(f"sensitivity records have the views summary, curves and figures, "
                          f"not {view!r}")
    with tempfile.TemporaryDirectory() as tmp:
        png = plot_curves(rec["data"]["pooled"], Path(tmp) / "curves.png").read_bytes()
    axes = ", ".join(rec["data"]["axes"])
    return (f"![IoU, precision and recall against {axes}]"
            f"(data:image/png;base64,{base64.b64encode(png).decode()})")


def render_run(rec: dict[str, Any], view: str = "figures") -> str:
    """``lasersam run`` (``metrics.json``): its figures."""
    if view != "figures":
        raise RecordError(f"run records have the view figures, not {view!r}")
    return render_figures(rec)


def render_tracking(rec: dict[str, Any], view: str = "table") -> str:
    """``lasersam eval --sequence`` (``tracking.json``): the tracking table, or its figures."""
    from sim.experiments.table1.sequence import tracking_markdown

    if view == "figures":
        return render_figures(rec)
    if view != "table":
        raise RecordError(f"tracking records have the views table and figures, not {view!r}")
    data = rec["data"]
    frames = ", ".join(f"{k} {v}" for k, v in sorted(data.get("scenarios", {}).items()))
    return tracking_markdown(data).rstrip() + (f"\n\nFrames per scenario: {frames}; HOTA: "
                                               f"{data['settings'].get('hota')}."
                                               if frames else "")


RENDERERS: dict[str, Callable[..., str]] = {
    "bench": render_bench, "eval": render_eval, "sweep": render_sweep, "run": render_run,
    "sensitivity": render_sensitivity, "tracking": render_tracking,
}


def provenance_line(rec: dict[str, Any], name: str) -> str:
    """Where a record came from, in one sentence (rendered under its table)."""
    m, load, git = rec["machine"], rec["load_average"], rec["git"]
    flags = [f for f in SIMD_FLAGS if f in (m.get("cpu_flags") or [])]

    def avg(la: list[float] | None) -> str:
        return "-" if not la else " / ".join(f"{x:.2f}" for x in la)

    commit = (git.get("commit") or "unknown")[:10] + (" (uncommitted changes)"
                                                     if git.get("dirty") else "")
    wall = f", {rec['wall_s']:.0f} s" if rec.get("wall_s") is not None else ""
    simd = " ".join(flags) or "no SIMD flags"
    return (f"*Record `{name}`: `{rec['command']}`, {rec['date']}{wall}; "
            f"{m.get('cpu_model')} ({m.get('cpu_count')} CPUs; {simd}), "
            f"{m.get('system')}, Python {m.get('python')}; load average (1/5/15 min) "
            f"{avg(load.get('start'))} at the start, {avg(load.get('end'))} at the end; "
            f"commit `{commit}`.*")


def render_record(name: str, view: str | None = None, records_dir: Path = RECORDS_DIR) -> str:
    """The record's rendering (its kind's default view, or ``view``) and its provenance."""
    rec = load_record(name, records_dir)
    render = RENDERERS[rec["kind"]]
    try:
        body = render(rec) if view is None else render(rec, view)
    except (KeyError, TypeError) as exc:
        raise RecordError(f"{records_dir / (name + '.json')}: its data does not fit a "
                          f"{rec['kind']} record ({exc!r})") from None
    return f"{body}\n\n{provenance_line(rec, name)}"


def render_index(records_dir: Path = RECORDS_DIR) -> str:
    """One row per record: name, kind, command, date, CPU, commit."""
    rows = []
    for path in sorted(records_dir.glob("*.json")):
        rec = load_record(path.stem, records_dir)
        rows.append((f"`{path.stem}`", rec["kind"], f"`{rec['command']}`", rec["date"],
                     str(rec["machine"].get("cpu_model")),
                     f"`{(rec['git'].get('commit') or 'unknown')[:10]}`"))
    if not rows:
        return "*No records yet.*"
    return table(("record", "kind", "command", "date", "CPU", "commit"), rows)


def expand(kind: str, args: list[str], records_dir: Path) -> str:
    """One marker's Markdown."""
    from sim.docs import reference

    if kind == "record":
        if not 1 <= len(args) <= 2:
            raise RecordError("lasersam:record takes NAME [VIEW]")
        return render_record(args[0], args[1] if len(args) == 2 else None, records_dir)
    if args:
        raise RecordError(f"lasersam:{kind} takes no arguments")
    if kind == "records":
        return render_index(records_dir)
    if kind == "schema":
        return reference.schema_markdown()
    if kind == "cli":
        return reference.cli_markdown()
    raise RecordError(f"unknown marker lasersam:{kind} (known: record, records, schema, cli)")


def render_page(markdown: str, *, where: str = "<page>",
                records_dir: Path = RECORDS_DIR) -> str:
    """``markdown`` with its markers expanded (not those in code blocks); errors name ``where``."""
    def one(m: re.Match[str]) -> str:
        try:
            return expand(m.group(1), m.group(2).split(), records_dir)
        except RecordError as exc:
            raise RecordError(f"{where}: {exc}") from None

    out, fence = [], None  # the open code fence (``` or ~~~), if any
    for line in markdown.splitlines(keepends=True):
        m = FENCE.match(line)
        if fence is None:
            fence = m.group(1) if m else None
            out.append(line if m else MARKER.sub(one, line))
            continue
        if m and m.group(1).startswith(fence) and not line.strip().strip(fence[0]):
            fence = None
        out.append(line)
    return "".join(out)


def check_all(docs_dir: Path, records_dir: Path = RECORDS_DIR) -> list[str]:
    """Expand every page under ``docs_dir`` and load every record; one line per problem."""
    problems = []
    for page in sorted(docs_dir.rglob("*.md")):
        try:
            render_page(page.read_text(encoding="utf-8"), where=str(page),
                        records_dir=records_dir)
        except RecordError as exc:
            problems.append(str(exc))
    for path in sorted(records_dir.glob("*.json")):
        try:
            load_record(path.stem, records_dir)
        except RecordError as exc:
            problems.append(str(exc))
    return problems
