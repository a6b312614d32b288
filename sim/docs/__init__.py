"""The manual's generated parts: results rendered from records, the schema and CLI reference.

- :mod:`sim.docs.render`: ``<!-- lasersam:... -->`` markers in ``docs/*.md`` expanded into
  Markdown (a record's table, the records index, the scenario schema, the CLI's help); the
  MkDocs hook ``docs/hooks.py`` expands them at build time;
- :mod:`sim.docs.schema`: the scenario schema as Markdown tables, from the same walk of the
  models as ``lasersam check --explain``;
- ``python3 -m sim.docs record NAME -- COMMAND...``: run a command and keep its output as the
  record ``docs/results/records/NAME.json`` (:func:`sim.io.records.record`);
- ``python3 -m sim.docs render PAGE.md`` prints a page with its markers expanded;
  ``python3 -m sim.docs check`` expands every page and validates every record.
"""

from pathlib import Path

#: The project's root and its manual's folders.
ROOT = Path(__file__).resolve().parents[2]
DOCS_DIR = ROOT / "docs"
RECORDS_DIR = DOCS_DIR / "results" / "records"
