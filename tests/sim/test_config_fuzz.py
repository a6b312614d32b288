"""Property-based fuzz of the scenario loader: nothing but ScenarioError ever escapes.

Documents start from the shipped scenario files and are mutated: values replaced by random
types, huge / tiny / negative numbers, NaN and inf; keys deleted; lists swapped, reversed or
grown; and, on the raw bytes, truncation, random bytes, a byte-order mark, deleted lines.
Every example must load or fail with a one-line :class:`ScenarioError` within the deadline,
and without a warning (warnings are errors here). Deterministic: ``derandomize=True``.
"""

from __future__ import annotations

import copy
import json
import math
import sys
import tempfile
import warnings
from fractions import Fraction
from pathlib import Path
from typing import Any

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sim.config import ScenarioError, load_scenario

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = sorted((ROOT / "scenarios").glob("*.toml"))
TEXTS = [p.read_bytes() for p in SHIPPED]
DOCS = [tomllib.loads(t.decode("utf-8")) for t in TEXTS]

FUZZ = settings(max_examples=1000, deadline=3000, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

SPECIAL = [0, -1, 1, 2, 2**31, 2**63 - 1, -(2**63), 10**30, 0.0, -0.0, 1e-9, 1e-300, 1e308,
           -1e308, 5e-324, math.nan, math.inf, -math.inf, True, False, "", "all", "measured",
           "../x", "a" * 300, "\u00e9", [], {}, [1.0], [0.0, 0.0], [1e308, -1e308], [[0, 0]],
           [[0.0, 0.0], [0.0, 0.0]], {"a": 1}, [True, False], ["1", "2"]]
values = st.recursive(
    st.one_of(st.sampled_from(SPECIAL), st.booleans(), st.integers(-(2**70), 2**70),
              st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8)),
    lambda inner: st.one_of(st.lists(inner, max_size=4),
                            st.dictionaries(st.text(max_size=6), inner, max_size=3)),
    max_leaves=6,
)


# --------------------------------------------------------------------------- TOML writer
def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):  # TOML has no surrogate-pair escapes: write astral characters raw
        return json.dumps(v, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_value(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def to_toml(doc: dict[str, Any]) -> bytes:
    """A document as TOML, one root-level ``key = value`` line per key (inline tables)."""
    return "".join(f"{_toml_value(k)} = {_toml_value(v)}\n" for k, v in doc.items()).encode()


# --------------------------------------------------------------------------- mutations
def _containers(node: Any, path: tuple = ()) -> list[tuple]:
    out = [path]
    items = node.items() if isinstance(node, dict) else (
        enumerate(node) if isinstance(node, list) else ())
    for k, child in items:
        if isinstance(child, (dict, list)):
            out += _containers(child, (*path, k))
    return out


def _get(doc: Any, path: tuple) -> Any:
    for k in path:
        doc = doc[k]
    return doc


def _draw_value(data: st.DataObject) -> Any:
    """A fresh random value (a copy: SPECIAL's lists must not be edited in place)."""
    return copy.deepcopy(data.draw(values))


FACTORS = [-1.0, 0.0, 1e-9, 0.01, 0.3, 0.9, 1.1, 3.0, 10.0, 1e3, 1e6, 1e300]


def _scaled(v: Any, f: float) -> Any:
    """Every number in ``v`` times ``f``, keeping ints ints (bools and strings untouched)."""
    if isinstance(v, bool) or isinstance(v, str):
        return v
    if isinstance(v, int):
        return int(v * Fraction(f))  # exact: v may be far beyond float range
    if isinstance(v, float):
        return v * f
    if isinstance(v, list):
        return [_scaled(x, f) for x in v]
    if isinstance(v, dict):
        return {k: _scaled(x, f) for k, x in v.items()}
    return v


def _numbers(node: Any, path: tuple = ()) -> list[tuple]:
    """Paths of every int or float leaf (not bools)."""
    items = node.items() if isinstance(node, dict) else (
        enumerate(node) if isinstance(node, list) else ())
    out: list[tuple] = []
    for k, child in items:
        if isinstance(child, (int, float)) and not isinstance(child, bool):
            out.append((*path, k))
        elif isinstance(child, (dict, list)):
            out += _numbers(child, (*path, k))
    return out


xy = st.lists(st.floats(-40, 40), min_size=2, max_size=2)
EXTRA = st.one_of(  # well-typed additions: they reach the geometric checks
    st.fixed_dictionaries({"center": xy, "size_m": st.lists(st.floats(0.5, 20), min_size=3,
                                                            max_size=3)}).map(
        lambda b: ("world", "buildings", b)),
    st.fixed_dictionaries({"start": xy, "end": xy}).map(lambda w: ("world", "walls", w)),
    st.fixed_dictionaries({"type": st.sampled_from(["cone", "tree", "barrel"]),
                           "position": xy}).map(lambda o: ("world", "objects", o)),
    st.fixed_dictionaries({"type": st.just("pedestrian"), "position": xy,
                           "waypoints": st.lists(xy, min_size=1, max_size=3)}).map(
        lambda c: ("changes", None, c)),
)


def _nudge(data: st.DataObject, doc: dict[str, Any]) -> None:
    """Set one number to a moderate value of the same type (bounds and semantics, not types)."""
    paths = _numbers(doc)
    if not paths:
        return
    path = data.draw(st.sampled_from(paths))
    parent = _get(doc, path[:-1])
    old = parent[path[-1]]
    parent[path[-1]] = (data.draw(st.integers(-3, 200)) if isinstance(old, int)
                        else data.draw(st.floats(-50, 50)))


def _add(data: st.DataObject, doc: dict[str, Any]) -> None:
    section, key, item = data.draw(EXTRA)
    target = doc.setdefault(section, {} if key else [])
    if key is not None:
        target = target.setdefault(key, []) if isinstance(target, dict) else []
    if isinstance(target, list):
        target.append(item)


def mutate(data: st.DataObject, doc: dict[str, Any]) -> dict[str, Any]:
    """Apply 1-3 random edits to a deep copy of ``doc``."""
    doc = json.loads(json.dumps(doc))
    for _ in range(data.draw(st.integers(1, 3))):
        kind = data.draw(st.sampled_from(["any", "any", "nudge", "add"]))
        if kind == "nudge":
            _nudge(data, doc)
            continue
        if kind == "add":
            _add(data, doc)
            continue
        paths = _containers(doc)
        node = _get(doc, data.draw(st.sampled_from(paths)))
        keys = list(node) if isinstance(node, dict) else list(range(len(node)))
        action = data.draw(st.sampled_from(["set", "set", "scale", "scale", "scale", "delete",
                                            "reverse", "swap", "grow", "new_key"]))
        if action == "new_key" or not keys:
            key = data.draw(st.sampled_from(["x", "extra", "name", "seed", "count", "type"]))
            if isinstance(node, dict):
                node[key] = _draw_value(data)
            else:
                node.append(_draw_value(data))
            continue
        k = data.draw(st.sampled_from(keys))
        if action == "scale":  # same type, another magnitude: reaches bounds and semantics
            node[k] = _scaled(node[k], data.draw(st.sampled_from(FACTORS)))
        elif action == "set":
            node[k] = _draw_value(data)
        elif action == "delete":
            del node[k]
        elif action == "reverse" and isinstance(node[k], list):
            node[k] = node[k][::-1]
        elif action == "swap" and len(keys) > 1:
            j = data.draw(st.sampled_from(keys))
            node[k], node[j] = node[j], node[k]
        elif action == "grow" and isinstance(node[k], list):
            node[k] = node[k] * data.draw(st.integers(2, 3))
        else:
            node[k] = _draw_value(data)
    return doc


def _load_bytes(raw: bytes) -> None:
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "fuzz.toml"
        path.write_bytes(raw)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            try:
                load_scenario(path)
            except ScenarioError as exc:
                assert "\n" not in str(exc)
                assert str(exc).startswith(str(path))
                for internal in ("constrained-", "function-", "literal[", "Input should"):
                    assert internal not in str(exc), str(exc)


@FUZZ
@given(data=st.data())
def test_mutated_documents_load_or_fail_with_one_line(data: st.DataObject) -> None:
    doc = mutate(data, data.draw(st.sampled_from(DOCS)))
    _load_bytes(to_toml(doc))


@settings(FUZZ, max_examples=300)
@given(data=st.data())
def test_mutated_bytes_load_or_fail_with_one_line(data: st.DataObject) -> None:
    raw = bytearray(data.draw(st.sampled_from(TEXTS)))
    for _ in range(data.draw(st.integers(1, 3))):
        action = data.draw(st.sampled_from(["truncate", "insert", "replace", "bom",
                                            "drop_line", "dup_line", "digits"]))
        pos = data.draw(st.integers(0, max(len(raw) - 1, 0)))
        if action == "truncate":
            del raw[pos:]
        elif action == "insert":
            raw[pos:pos] = data.draw(st.binary(min_size=1, max_size=8))
        elif action == "replace" and raw:
            raw[pos] = data.draw(st.integers(0, 255))
        elif action == "digits":  # beyond Python's int() digit limit
            raw[pos:pos] = b"9" * data.draw(st.sampled_from([20, 400, 5000]))
        elif action == "bom":
            raw[0:0] = b"\xef\xbb\xbf"
        else:
            lines = bytes(raw).split(b"\n")
            i = data.draw(st.integers(0, len(lines) - 1))
            lines[i:i + 1] = [] if action == "drop_line" else [lines[i], lines[i]]
            raw = bytearray(b"\n".join(lines))
    _load_bytes(bytes(raw))


def test_the_writer_round_trips_the_shipped_files() -> None:
    for doc in DOCS:
        assert tomllib.loads(to_toml(doc).decode()) == doc


@settings(FUZZ, max_examples=60)
@given(data=st.data())
def test_well_typed_mutations_that_load_also_build(data: st.DataObject) -> None:
    # `lasersam check` builds both worlds: a file the loader accepts must build, or fail in
    # one line, never with a traceback from the builder or MuJoCo
    from sim.commands.check import check_file

    doc = json.loads(json.dumps(data.draw(st.sampled_from(DOCS))))
    for _ in range(data.draw(st.integers(1, 3))):
        (_nudge if data.draw(st.booleans()) else _add)(data, doc)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "fuzz.toml"
        path.write_bytes(to_toml(doc))
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            try:
                check_file(str(path))
            except ScenarioError as exc:
                assert "\n" not in str(exc)
