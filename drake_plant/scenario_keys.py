"""The key types of scenario files: a kind, a physical range, one message per problem.

Each key of a scenario section (:mod:`drake_plant.scenario`) is declared with
:func:`key`: its kind as the key tables show it (float, int, bool, str, vec, vec3, list,
table), its bounds, its default, and the pydantic field that converts a TOML value to
it with a message a user can act on. Imports nothing of ours but the error type.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, NoReturn

from pydantic import PlainValidator, WithJsonSchema
from pydantic_core import PydanticCustomError

from drake_plant.scenario_files import ScenarioError

__all__ = ["KIND_SCHEMAS", "convert", "cross_check", "fail", "key", "key_kind", "shown"]

class _Kind:
    """The kind of a key as the key tables show it: float, int, bool, str, vec, vec3,
    list, table (vec: a number or a list of numbers, one per joint)."""

    def __init__(self, kind: str) -> None:
        self.kind = kind

    def __repr__(self) -> str:
        return f"_Kind({self.kind!r})"


def fail(text: str, key: str | None = None) -> NoReturn:
    """A problem of a key: the text after "KEY: " in the message."""
    raise PydanticCustomError("scenario", "{text}", {"text": text, "key": key})


def shown(value: Any) -> str:
    """``repr`` for a message, numpy scalars and arrays as plain numbers."""
    if hasattr(value, "item") and getattr(value, "ndim", None) == 0:
        value = value.item()
    elif hasattr(value, "tolist"):
        value = value.tolist()
    return repr(value)


def _converted(kind: str, value: Any) -> Any:
    """``value`` as a key of ``kind`` holds it, or a problem ("must be ..., got ...")."""
    def bad(what: str) -> NoReturn:
        fail(f"{what}, got {shown(value)}")

    def num(v: Any) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            bad("must be a number")
        if not math.isfinite(v):
            bad("must be finite")
        return float(v)

    if kind == "float":
        return num(value)
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            bad("must be an integer")
        return int(value)
    if kind == "bool":
        if not isinstance(value, bool):
            bad("must be true or false")
        return value
    if kind == "str":
        if not isinstance(value, str):
            bad("must be a string")
        return value
    if kind == "vec":
        if isinstance(value, list):
            if not value:
                bad("must not be empty")
            return [num(v) for v in value]
        return num(value)
    if kind == "vec3":
        if not isinstance(value, list) or len(value) != 3:
            bad("must be a list of three numbers")
        return [num(v) for v in value]
    if kind == "names":
        if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
            bad("must be a list of joint names")
        return list(value)
    if kind == "list":
        if not isinstance(value, list):
            bad("must be a list")
        return value
    if kind == "table":
        if not isinstance(value, dict):
            bad("must be a table")
        return value
    raise AssertionError(kind)


_NUMBER = {"type": "number"}
KIND_SCHEMAS = {
    "float": _NUMBER, "int": {"type": "integer"}, "bool": {"type": "boolean"},
    "str": {"type": "string"},
    "vec": {"anyOf": [_NUMBER, {"type": "array", "items": _NUMBER, "minItems": 1}]},
    "vec3": {"type": "array", "items": _NUMBER, "minItems": 3, "maxItems": 3},
    "names": {"type": "array", "items": {"type": "string", "minLength": 1}},
    "list": {"type": "array"},
    "table": {"type": "object", "additionalProperties": {"type": "string"}},
}


def _number_schema(kind: str, bounds: dict) -> dict:
    if kind in ("float", "int"):
        return {**KIND_SCHEMAS[kind], **bounds}
    if kind == "vec":
        return {"anyOf": [{**_NUMBER, **bounds},
                          {"type": "array", "items": {**_NUMBER, **bounds}, "minItems": 1}]}
    if kind == "vec3":
        return {**KIND_SCHEMAS[kind], "items": {**_NUMBER, **bounds}}
    return dict(KIND_SCHEMAS[kind])


def key(kind: str, *, lo: str | None = None, upper: float | None = None,
         fraction: bool = False, choices: tuple[str, ...] | None = None,
         count_from_1: bool = False, description: str | None = None) -> Any:
    """The type of a scenario key: its kind, its range and the messages of its problems.

    ``lo``: "gt" (> 0) or "ge" (>= 0) for every number of the value; ``upper``: the largest
    plausible number (a larger one is most likely another unit); ``fraction``: a model
    error in (-1, 2]; ``choices``: the strings allowed; ``count_from_1``: a cycle number.
    """
    def validate(value: Any) -> Any:
        if value is None:
            return None          # TOML has no null: a default of None, or set in code
        out = _converted(kind, value)
        numbers = out if isinstance(out, list) else [out]
        if kind in ("float", "int", "vec", "vec3"):
            for x in numbers:
                if lo is not None and (x < 0 or (x == 0 and lo == "gt")):
                    fail(f"must be {'>= 0' if lo == 'ge' else '> 0'}, got {shown(out)}")
                if upper is not None and x > upper:
                    fail(f"{x!r} is implausibly large (limit {upper:g}; check the unit in "
                          f"the key name)")
                if fraction and (x <= -1.0 or x > 2.0):
                    fail(f"fractions must be in (-1, 2] (0.05 means 5 %), got {shown(out)}")
                if count_from_1 and x < 1:
                    fail(f"cycles count from 1, got {shown(out)}")
        if choices is not None and out not in choices:
            say = ", ".join(repr(c) for c in choices[:-1]) + f" or {choices[-1]!r}"
            fail(f"must be {say}, got {shown(out)}")
        return out

    bounds: dict[str, Any] = {}
    if lo == "gt":
        bounds["exclusiveMinimum"] = 0
    elif lo == "ge" or count_from_1:
        bounds["minimum"] = 1 if count_from_1 else 0
    if fraction:
        bounds.update(exclusiveMinimum=-1, maximum=2)
    if upper is not None:
        bounds["maximum"] = upper
    schema = _number_schema(kind, bounds)
    if choices is not None:
        schema = {"type": "string", "enum": list(choices)}
    if description:
        schema["description"] = description
    return Annotated[Any, PlainValidator(validate, json_schema_input_type=Any),
                     WithJsonSchema(schema), _Kind(kind)]


def key_kind(cls: type, name: str) -> str:
    """The kind of key ``name`` of section model ``cls`` (``"vec"``, ``"float"``, ...)."""
    for m in cls.model_fields[name].metadata:
        if isinstance(m, _Kind):
            return m.kind
    return "table"


def convert(where: str, key: str, kind: str, value: Any) -> Any:
    """``value`` typed as a key of ``kind``; a :class:`ScenarioError` "WHERE KEY: ..."."""
    try:
        return _converted(kind, value)
    except PydanticCustomError as exc:
        raise ScenarioError(f"{where} {key}: {exc.context['text']}") from None


def cross_check(problems: list[tuple[str, str]]) -> None:
    """Raise the first problem (key, text) found between the keys of one table."""
    if problems:
        key, text = problems[0]
        fail(text, key)
