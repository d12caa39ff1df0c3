"""JSON encoding of log records: NaN/inf → null, bytes → base64, numpy / pydantic / dataclasses."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from pydantic import BaseModel

from rpbc_dist.logs.encoding import b64_field, json_default, sanitize, to_json


class _M(BaseModel):
    a: int
    b: float


@dataclasses.dataclass
class _D:
    x: float
    tags: frozenset = frozenset()


def test_to_json_is_compact_strict_json() -> None:
    obj = {
        "z": np.array([0.5, math.nan]),
        "e": math.inf,
        "n": np.int64(3),
        "raw": b"\x00\xff",
        "m": _M(a=1, b=-math.inf),
        "d": _D(1.5),
        "s": {2},
    }
    data = to_json(obj)
    assert b" " not in data and b"NaN" not in data and b"Infinity" not in data
    back = json.loads(data)
    assert back["z"] == [0.5, None] and back["e"] is None and back["n"] == 3
    assert b64_field(back["raw"]) == b"\x00\xff"
    assert back["m"] == {"a": 1, "b": None} and back["d"] == {"x": 1.5, "tags": []}
    assert back["s"] == [2]
    assert to_json({"a": 1}) == b'{"a":1}'


def test_unencodable_values_raise() -> None:
    with pytest.raises(TypeError):
        to_json({"bad": object()})
    with pytest.raises(TypeError):
        json_default(object())
    deep: list = [math.nan]
    for _ in range(70):
        deep = [deep]
    with pytest.raises(ValueError):
        sanitize(deep)


def test_to_json_is_json_dumps() -> None:
    """The bytes of json.dumps (compact, strict) for records like the logs' own; a cycle is
    refused as too deep."""
    rec = {
        "period": 7,
        "t": 0.07,
        "z": [0.1, -2.5e-17, 3.0],
        "ledger": {"1": {"sent": 1e-300, "delay_ns": None, "ok": True, "name": "é\n"}},
        "data": b"\x01\x02\x03",
        "n": np.int64(-4),
        "f": np.float64(0.1),
    }
    dumps = json.dumps(rec, default=json_default, allow_nan=False, separators=(",", ":"))
    assert to_json(rec) == dumps.encode("utf-8")
    assert to_json([1, {"a": 2.5}]) == b'[1,{"a":2.5}]' and to_json("x") == b'"x"'
    cyc: dict = {}
    cyc["me"] = cyc
    with pytest.raises(ValueError):
        to_json(cyc)
