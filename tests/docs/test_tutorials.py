"""The tutorials' code blocks run: every fenced block after ``<!-- runnable -->``, in order.

Each page's blocks run as one bash script in a fresh folder (``docs/`` linked in, so the
tutorials' scenario is at ``docs/tutorials/tiny_lot.toml``), with ``lasersam`` as this
checkout's ``python -m sim.cli`` and Python blocks fed to this interpreter. The teach cache is
shared by the pages, so the tutorials' scenario is taught once.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
TUTORIALS = sorted((ROOT / "docs" / "tutorials").glob("*.md"))
RUNNABLE = re.compile(r"<!--\s*runnable\s*-->\s*\n```(\w+)[^\n]*\n(.*?)\n```", re.S)


def runnable_blocks(markdown: str) -> list[tuple[str, str]]:
    """(language, code) of every block marked runnable, in page order."""
    return RUNNABLE.findall(markdown)


def page_script(blocks: list[tuple[str, str]]) -> str:
    """One bash script running ``blocks`` in order; Python blocks through this interpreter."""
    py = f'"{sys.executable}"'
    parts = ["set -euo pipefail", f'lasersam() {{ {py} -m sim.cli "$@"; }}']
    for lang, code in blocks:
        if lang == "bash":
            parts.append(code)
        elif lang == "python":
            parts.append(f"{py} - <<'LASERSAM_TUTORIAL_PY'\n{code}\nLASERSAM_TUTORIAL_PY")
        else:
            raise AssertionError(f"runnable block in {lang!r}: only bash and python run")
    return "\n".join(parts) + "\n"


def test_blocks_are_found_in_page_order():
    md = ("text\n<!-- runnable -->\n```bash\necho one\n```\n\n```bash\necho skipped\n```\n"
          "<!-- runnable -->\n```python\nprint(2)\n```\n")
    assert runnable_blocks(md) == [("bash", "echo one"), ("python", "print(2)")]
    script = page_script(runnable_blocks(md))
    assert "echo one" in script and "print(2)" in script and "skipped" not in script


@pytest.fixture(scope="session")
def tutorial_cache(tmp_path_factory):
    return tmp_path_factory.mktemp("tutorial_cache")


@pytest.mark.slow
@pytest.mark.parametrize("page", TUTORIALS, ids=lambda p: p.stem)
def test_tutorial_runs(page, tmp_path, tutorial_cache):
    blocks = runnable_blocks(page.read_text(encoding="utf-8"))
    assert blocks, f"{page.name} has no runnable block"
    (tmp_path / "docs").symlink_to(ROOT / "docs")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "LASERSAM_CACHE": str(tutorial_cache),
           "MPLBACKEND": "Agg"}
    proc = subprocess.run(["bash", "-c", page_script(blocks)], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"{page.name}:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
