"""Scenario errors in the user's words: one line, the TOML field path, a plain reason.

:class:`ScenarioError` is what every scenario problem becomes (``FILE: field.path: reason``);
:class:`FieldProblem` is what a validator raises to name a field below its model. pydantic
reports an error as a location tuple with internal tags (``function-after[...]``,
``constrained-int``, ``literal['measured']``) and an English message about Python types;
:func:`describe_validation_error` turns the first error into ``("changes[2].waypoints[1][0]",
"expected a number, got true")``: tags are dropped from the location, a FieldProblem extends
it, and each error type gets a reason that names the bound or the expected TOML type and shows
the value given (:func:`show_value`).
"""

from __future__ import annotations

import difflib
import json
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ValidationError


class ScenarioError(ValueError):
    """A scenario file is unreadable or invalid. ``str()`` is one line: file, field, reason."""

    def __init__(self, path: str | Path, field: str, reason: str) -> None:
        reason = " ".join(str(reason).split())  # one line, whatever the source
        self.path, self.field, self.reason = str(path), field, reason
        super().__init__(f"{self.path}: {field}: {reason}" if field else f"{self.path}: {reason}")


class FieldProblem(ValueError):
    """Raised by a validator to report ``reason`` for ``field``, a path relative to the model.

    The loader appends ``field`` to the model's own location, so a check in
    :class:`LidarConfig` raising ``FieldProblem("elevation_min_deg", ...)`` is reported as
    ``lidar.elevation_min_deg: ...``.
    """

    def __init__(self, field: str, reason: str) -> None:
        self.field, self.reason = field, reason
        super().__init__(f"{field}: {reason}")


def show_value(v: object, limit: int = 40, _depth: int = 0) -> str:
    """A value as TOML would spell it, shortened to ``limit`` characters (for messages)."""
    if isinstance(v, bool):
        s = "true" if v else "false"
    elif isinstance(v, str):
        s = json.dumps(v, ensure_ascii=True)
    elif isinstance(v, int) and abs(v) >= 10**15:
        digits = int(v.bit_length() * 0.30103)  # str(v) may exceed Python's digit limit
        s = f"{float(v):.3g}" if abs(v) < 10**308 else f"an integer of about {digits} digits"
    elif isinstance(v, dict):
        s = "a table"
    elif isinstance(v, (list, tuple)):
        if _depth > 3:
            return "[...]"
        s = "[" + ", ".join(show_value(x, limit, _depth + 1) for x in v[:4]) + (
            ", ...]" if len(v) > 4 else "]")
    else:
        s = str(v)
    return s if len(s) <= limit else s[: limit - 3] + "..."


_TYPE_WORDS = {
    "float_type": "a number", "float_parsing": "a number",
    "int_type": "a whole number", "int_parsing": "a whole number",
    "int_from_float": "a whole number",
    "bool_type": "true or false", "bool_parsing": "true or false",
    "string_type": "a string in quotes",
    "list_type": "a list [...]", "tuple_type": "a list [...]",
    "model_type": "a table", "model_attributes_type": "a table", "dict_type": "a table",
}


def _fmt_num(v: Any) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def _field_names(model: type[BaseModel], seen: set[type] | None = None) -> set[str]:
    """Every field name of ``model`` and of the models nested in it."""
    seen = set() if seen is None else seen
    if model in seen:
        return set()
    seen.add(model)
    names: set[str] = set()
    for name, info in model.model_fields.items():
        names.add(name)
        for sub in _nested_models(info.annotation):
            names |= _field_names(sub, seen)
    return names


def _nested_models(tp: Any) -> list[type[BaseModel]]:
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return [tp]
    out: list[type[BaseModel]] = []
    for arg in getattr(tp, "__args__", ()) or ():
        out += _nested_models(arg)
    return out


def format_path(parts: list[int | str]) -> str:
    """``["changes", 2, "waypoints", 1]`` -> ``"changes[2].waypoints[1]"``."""
    out = ""
    for part in parts:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _model_at(root: type[BaseModel], parts: list[int | str]) -> type[BaseModel] | None:
    """The model that holds the field at ``parts`` (for listing its known fields)."""
    model: type[BaseModel] | None = root
    for part in parts:
        if model is None or isinstance(part, int):
            continue
        info = model.model_fields.get(part)
        subs = _nested_models(info.annotation) if info else []
        model = subs[0] if subs else None
    return model


def _reason(err: dict[str, Any], root: type[BaseModel], parts: list[int | str]) -> str:
    kind, ctx, value = err["type"], err.get("ctx") or {}, err.get("input")
    if kind == "missing":
        if parts and isinstance(parts[-1], int) and isinstance(value, (list, tuple)):
            parts.pop()  # a tuple item: the list is too short
            return f"too few values, got {show_value(value)}"
        return "is required but missing"
    if kind == "extra_forbidden":
        model = _model_at(root, parts[:-1])
        known = sorted(model.model_fields) if model else []
        close = difflib.get_close_matches(str(parts[-1]), known, n=1)
        hint = f"; did you mean '{close[0]}'?" if close else ""
        return f"unknown field{hint} (known: {', '.join(known)})" if known else "unknown field"
    if kind in _TYPE_WORDS:
        if kind == "float_type" and isinstance(value, int) and not isinstance(value, bool):
            return f"number too large, got {show_value(value)}"
        return f"expected {_TYPE_WORDS[kind]}, got {show_value(value)}"
    bounds = {"greater_than": ("gt", "must be > {}"), "greater_than_equal": ("ge", "must be >= {}"),
              "less_than": ("lt", "must be < {}"), "less_than_equal": ("le", "must be at most {}")}
    if kind in bounds:
        key, text = bounds[kind]
        return f"{text.format(_fmt_num(ctx.get(key)))}, got {show_value(value)}"
    if kind == "finite_number":
        return f"must be a finite number, got {show_value(value)}"
    if kind == "literal_error":
        expected = str(ctx.get("expected", "")).replace("'", '"')
        return f"must be one of {expected}, got {show_value(value)}"
    if kind in ("too_short", "too_long"):
        n = ctx.get("actual_length")
        if ctx.get("field_type") == "Tuple":
            want = ctx.get("min_length", ctx.get("max_length"))
            return f"expected {want} values, got {n}"
        if kind == "too_short":
            return f"needs at least {ctx.get('min_length')} items, got {n}"
        return f"may have at most {ctx.get('max_length')} items, got {n}"
    if kind == "string_too_long":
        return f"may be at most {ctx.get('max_length')} characters long"
    if kind == "string_too_short":
        return "must not be empty"
    if kind == "value_error":
        return str(err["msg"]).removeprefix("Value error, ")
    return str(err["msg"])


def describe_validation_error(exc: ValidationError) -> tuple[str, str]:
    """(field path as written in TOML, plain reason) of the first error of ``exc``.

    The model is taken from the error's title (the root model that was validated).
    """
    from sim import config  # lazily: the sim.config package imports this module

    root: type[BaseModel] = getattr(config, str(exc.title), config.Scenario)
    names = _field_names(root)
    err = exc.errors()[0]
    loc = list(err["loc"])
    parts: list[int | str] = []
    for i, part in enumerate(loc):
        last_extra = err["type"] == "extra_forbidden" and i == len(loc) - 1
        if isinstance(part, int) or part in names or last_extra:
            parts.append(part)
    reason = _reason(err, root, parts)
    problem = (err.get("ctx") or {}).get("error")
    if isinstance(problem, FieldProblem):
        parts.append(problem.field)
        reason = problem.reason
    more = len(exc.errors()) - 1
    if more:
        reason += f" (and {more} more problem{'s' if more > 1 else ''})"
    return format_path(parts) or "<root>", reason
