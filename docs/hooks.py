"""MkDocs hook: expand the ``<!-- lasersam:... -->`` markers of each page (:mod:`sim.docs.render`).

Results come from the records in ``docs/results/records/``, the schema and CLI pages from the
code, at every build; a missing record or unknown marker fails the build.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # build this checkout's manual, not another installed copy
    sys.path.insert(0, str(ROOT))

from sim.docs.render import render_page  # noqa: E402


def on_page_markdown(markdown, page, config, files):  # noqa: D103, ARG001 - MkDocs' signature
    return render_page(markdown, where=page.file.src_uri)
