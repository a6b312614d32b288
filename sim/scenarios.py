"""Find scenario files: by path, or by name in the repository's ``scenarios/`` folder."""

from __future__ import annotations

from pathlib import Path

from sim.config import ScenarioError

#: The scenario ``lasersam run`` uses when none is given.
DEFAULT_SCENARIO = "flat_lot"

#: The shipped suite: ``<repo>/scenarios/*.toml``.
SCENARIOS_DIR = Path(__file__).resolve().parent.parent / "scenarios"


def list_scenarios(directory: str | Path | None = None) -> list[Path]:
    """All ``*.toml`` files of the suite (or of ``directory``), sorted by name."""
    d = Path(directory) if directory is not None else SCENARIOS_DIR
    return sorted(d.glob("*.toml"))


def find_scenario(name_or_path: str | Path) -> Path:
    """Resolve a scenario argument to an existing file.

    A path that exists is returned as is; otherwise ``NAME`` or ``NAME.toml`` is looked up in
    :data:`SCENARIOS_DIR`. Raises :class:`~sim.config.ScenarioError` (one line, listing the known
    names) when nothing matches.
    """
    p = Path(name_or_path)
    if p.is_file():
        return p
    stem = p.name.removesuffix(".toml")
    cand = SCENARIOS_DIR / f"{stem}.toml"
    if p.parent == Path(".") and cand.is_file():
        return cand
    known = ", ".join(f.stem for f in list_scenarios()) or "none"
    raise ScenarioError(p, "", f"no such scenario file or name (known names: {known})")
