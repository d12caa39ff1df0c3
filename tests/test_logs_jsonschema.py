"""JSON schemas: inference, flattening of pydantic schemas, and the one Foxglove checker."""

from __future__ import annotations

import json
import math
from enum import Enum
from typing import Any, Literal

import pytest
from pydantic import BaseModel

from rpbc_dist.logs.jsonschema import (
    SchemaError,
    check_schema,
    flatten_schema,
    infer_schema,
    schema_problems,
)
from rpbc_dist.schemas.topics import FOXGLOVE_POSE_SCHEMA


class Mode(str, Enum):
    A = "a"
    B = "b"


class Inner(BaseModel):
    x: float
    y: float | None = None


class Node(BaseModel):
    name: str
    children: list[Node] = []


class Rec(BaseModel):
    t: int
    inner: Inner
    opt_inner: Inner | None = None
    tup: tuple[float, float, float]
    mixed: tuple[int, str]
    items: list[Inner]
    mode: Mode
    lit: Literal["x", "y"]
    maybe: float | None
    num: int | float
    mat: list[list[float]]
    anything: Any
    d: dict[str, float]
    tree: Node
    inf_default: float = math.inf


def test_flatten_pydantic_schema() -> None:
    raw = Rec.model_json_schema()
    with pytest.raises(SchemaError):
        check_schema(raw)
    flat = flatten_schema(raw)
    check_schema(flat)
    text = json.dumps(flat, allow_nan=False)
    for bad in ("$ref", "$defs", "anyOf", "allOf", "prefixItems", "Infinity", "NaN"):
        assert bad not in text
    p = flat["properties"]
    assert p["inner"]["properties"]["y"]["type"] == "number"
    assert p["opt_inner"]["type"] == "object"
    assert p["tup"]["items"] == {"type": "number"}
    assert p["items"]["items"]["properties"]["x"]["type"] == "number"
    assert p["mode"]["type"] == "string" and p["mode"]["enum"] == ["a", "b"]
    assert p["maybe"]["type"] == "number" and p["num"]["type"] == "number"
    assert p["d"] == {"title": "D", "type": "object", "properties": {}}
    assert "children" not in p["tree"]["properties"]  # recursion cut
    for dropped in ("mixed", "mat", "anything"):  # not representable for Foxglove
        assert dropped not in p
    assert "default" not in p["inf_default"]
    assert flatten_schema(flat) == flat  # idempotent


def test_check_schema_rejects() -> None:
    for bad in (
        {"type": "array", "items": {"type": "number"}},
        {"type": "object"},
        {"type": "object", "properties": {"a": {"type": ["number", "null"]}}},
        {"type": "object", "properties": {"a": {}}},
        {"type": "object", "properties": {"a": {"type": "array", "items": {"type": "array"}}}},
    ):
        with pytest.raises(SchemaError):
            check_schema(bad)


def _obj(**props: object) -> dict:
    return {"type": "object", "properties": props}


@pytest.mark.parametrize(
    ("schema", "needle"),
    [
        (_obj(a={"$ref": "#/$defs/A"}), "'$ref'"),
        (_obj(a={"anyOf": [{"type": "number"}, {"type": "null"}]}), "'anyOf'"),
        (_obj(a={"allOf": [{"type": "number"}]}), "'allOf'"),
        (_obj(a={"oneOf": [{"type": "number"}, {"type": "string"}]}), "oneOf"),
        (_obj(a={"oneOf": [{"const": 1}, {"const": 2}]}), "without a title"),
        (_obj(a={"type": "array", "prefixItems": [{"type": "number"}]}), "'prefixItems'"),
        (_obj(a={"type": ["number", "null"]}), "type list"),
        (_obj(a={}), "missing 'type'"),
        (_obj(a={"type": "null"}), "unsupported type"),
        (_obj(a={"type": "array"}), "without a single 'items'"),
        (
            _obj(a={"type": "array", "items": {"type": "array", "items": {"type": "number"}}}),
            "nested arrays",
        ),
        (
            _obj(a={"type": "array", "items": {"type": "string", "contentEncoding": "base64"}}),
            "base64",
        ),
        (_obj(a={"type": "string", "contentEncoding": "gzip"}), "contentEncoding"),
        (_obj(a={"type": "object"}), "without 'properties'"),
        (_obj(a={"type": "number", "default": math.nan}), "NaN"),
        ({"type": "array", "items": {"type": "number"}}, "root must be an object"),
        ({"$defs": {}, **_obj()}, "'$defs'"),
    ],
)
def test_schema_problems_are_reported(schema: dict, needle: str) -> None:
    problems = schema_problems(schema)
    assert problems and any(needle in p for p in problems), problems


def test_good_schemas_pass() -> None:
    ok = _obj(
        t={"type": "number"},
        n={"type": "integer"},
        s={"type": "string"},
        raw={"type": "string", "contentEncoding": "base64"},
        v={"type": "array", "items": {"type": "number"}},
        objs={"type": "array", "items": _obj(x={"type": "boolean"})},
        e={"oneOf": [{"title": "A", "const": 0}, {"title": "B", "const": 1}]},
        nested=_obj(inner=_obj(q={"type": "number"})),
    )
    assert schema_problems(ok) == []
    assert schema_problems(FOXGLOVE_POSE_SCHEMA) == []
    # a pydantic-style schema is fine once flattened
    pyd = {"type": "object", "properties": {"x": {"anyOf": [{"type": "number"}, {"type": "null"}]}}}
    assert schema_problems(pyd) and schema_problems(flatten_schema(pyd)) == []


def test_infer_schema() -> None:
    assert infer_schema({"x": 1.0}, title="T") == {
        "title": "T",
        "type": "object",
        "properties": {"x": {"type": "number"}},
    }


def test_flatten_keeps_a_numeric_enum_and_titles_its_constants() -> None:
    flat = flatten_schema(_obj(e={"oneOf": [{"const": 1}, {"title": "two", "const": 2}]}))
    assert flat["properties"]["e"]["oneOf"] == [
        {"title": "1", "const": 1},
        {"title": "two", "const": 2},
    ]
    assert schema_problems(flat) == []
