"""Reference pages generated from the code: the scenario schema and the command line.

:func:`schema_markdown` walks the same models, in the same order, with the same type, unit,
default and bounds texts as ``lasersam check --explain`` (:mod:`sim.schema_doc`), so the page
cannot drift from what the loader accepts. :func:`cli_markdown` is every command's ``--help``.
"""

from __future__ import annotations

import argparse
import functools
import importlib
from typing import get_origin

from sim.schema_doc import (
    _default,
    _strip,
    bounds_of,
    iter_fields,
    type_name,
    unit_of,
)


def _cell(text: str) -> str:
    """Text for a Markdown table cell: pipes and brackets escaped (``[m]`` is not a link)."""
    for c in "|[]":
        text = text.replace(c, "\\" + c)
    return text.replace("\n", " ")


def schema_markdown() -> str:
    """The scenario schema: one table per section, then the budgets and the checks."""
    from sim.config import Scenario
    from sim.config.checks import BUDGETS, ROUTE_MARGIN_M, SEMANTIC_CHECKS

    head = "| field | type | unit | default | bounds | meaning |\n|---|---|---|---|---|---|"
    out = [f"### `[root]`\n\n{(Scenario.__doc__ or '').strip().splitlines()[0]}\n\n{head}"]
    for path, sub, info, value in iter_fields():
        if sub is not None:
            is_list = get_origin(_strip(info.annotation)[0]) is list
            title = f"[[{path}]]" if is_list else f"[{path}]"
            doc = (sub.__doc__ or "").strip().splitlines()
            out.append(f"\n### `{title}`\n\n{_cell(doc[0]) if doc else ''}\n\n{head}")
            if is_list:
                out.append(f"| `{path}` | {_cell(type_name(info.annotation))} |  | "
                           f"{_cell(_default(info, value))} | {_cell(bounds_of(info))} | "
                           f"{_cell(info.description or '')} |")
            continue
        default = _default(info, value).removeprefix("default ")
        out.append(f"| `{path}` | {_cell(type_name(info.annotation))} | "
                   f"{unit_of(path.rsplit('.', 1)[-1])} | {_cell(default)} | "
                   f"{_cell(bounds_of(info))} | {_cell(info.description or '')} |")
    out.append("\n### Budgets\n\nChecked before anything is built.\n\n"
               "| budget | at most |\n|---|---|")
    out += [f"| `{name}` | {limit:,} {_cell(what)} |" for name, (limit, what) in BUDGETS.items()]
    out.append(f"\n### Whole-scenario checks\n\nStatic geometry keeps `vehicle.width_m / 2 + "
               f"{ROUTE_MARGIN_M}` m from the route.\n")
    for check in SEMANTIC_CHECKS:
        doc = " ".join((check.__doc__ or "").split())
        if doc:
            out.append(f"- {doc}")
    return "\n".join(out) + "\n"


def cli_markdown() -> str:
    """Every ``lasersam`` command's ``--help``, at a fixed width, in ``--help`` order."""
    from sim.cli import COMMANDS

    fmt = functools.partial(argparse.RawDescriptionHelpFormatter, width=96)
    out = []
    for name, (module, help_text) in COMMANDS.items():
        p = argparse.ArgumentParser(prog=f"lasersam {name}", description=help_text,
                                    formatter_class=fmt)
        importlib.import_module(module).add_arguments(p)
        out.append(f"## `lasersam {name}`\n\n{help_text}.\n\n```text\n{p.format_help()}```\n")
    return "\n".join(out)
