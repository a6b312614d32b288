from sim.docs.reference import cli_markdown, schema_markdown
from sim.schema_doc import iter_fields


def test_schema_has_a_row_per_field():
    md = schema_markdown()
    for path, sub, _, _ in iter_fields():
        if sub is None:
            assert f"| `{path}` |" in md, path
    assert ("| `world.extent_m` | \\[number, number\\] | m | \\[100.0, 100.0\\] | "
            "each >= 5, <= 2000 |") in md
    assert "### `[[changes]]`" in md and "### Budgets" in md


def test_cli_has_every_command():
    from sim.cli import COMMANDS

    md = cli_markdown()
    for name in COMMANDS:
        assert f"## `lasersam {name}`" in md and f"usage: lasersam {name}" in md
