"""Loading a scenario file: read (size, encoding, BOM), parse TOML, validate, check."""

from __future__ import annotations

import sys
from pathlib import Path

from pydantic import ValidationError

from sim.config.errors import ScenarioError, describe_validation_error
from sim.config.scenario import Scenario

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

#: Scenario files larger than this are refused before parsing [bytes].
MAX_FILE_BYTES = 1 << 20


def parse_scenario(data: dict, path: str | Path = "<scenario>", *, checks: bool = True
                   ) -> Scenario:
    """Validate a scenario dict; raise :class:`ScenarioError` naming the first bad field.

    With ``checks`` (default) the whole-scenario checks of :mod:`sim.config.checks` (memory
    budgets, placements, semantics) run too.
    """
    try:
        sc = Scenario.model_validate(data)
    except ValidationError as exc:
        field, reason = describe_validation_error(exc)
        raise ScenarioError(path, field, reason) from None
    except RecursionError:
        raise ScenarioError(path, "", "values are nested too deeply") from None
    if checks:
        # lazily: the checks import sim.world, whose modules import sim.config (a cycle)
        from sim.config.checks import first_problem

        problem = first_problem(sc)
        if problem is not None:
            raise ScenarioError(path, *problem)
    return sc


def read_scenario_text(path: str | Path) -> str:
    """The file's text: at most :data:`MAX_FILE_BYTES`, UTF-8, a byte-order mark dropped."""
    path = Path(path)
    try:
        if not path.is_file():
            raise ScenarioError(path, "", "cannot read file (no such file)" if not path.exists()
                                else "cannot read file (not a regular file)")
        with path.open("rb") as fh:
            raw = fh.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ScenarioError(path, "", f"cannot read file ({exc.strerror or exc})") from None
    if len(raw) > MAX_FILE_BYTES:
        raise ScenarioError(path, "", f"file is larger than {MAX_FILE_BYTES // 1024} KiB; "
                                      f"is it a scenario file?")
    raw = raw.removeprefix(b"\xef\xbb\xbf")
    nul = raw.find(b"\x00")
    if nul >= 0:
        raise ScenarioError(path, "", f"not a text file (a NUL byte at offset {nul})")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(path, "", f"not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset "
                                      f"{exc.start})") from None


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file; raise :class:`ScenarioError` on any problem.

    Every command that reads a scenario (run, check, teach, eval, sweep, the gym env) comes
    here first, so a bad file fails in one line before any world is built.
    """
    text = read_scenario_text(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(path, "", f"not valid TOML: {exc}") from None
    except ValueError:  # tomllib's int() of a literal beyond Python's digit limit
        raise ScenarioError(path, "", "not valid TOML: a number has too many digits") from None
    except RecursionError:
        raise ScenarioError(path, "", "not valid TOML: values are nested too deeply") from None
    return parse_scenario(data, path)
