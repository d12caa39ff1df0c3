"""The live-telemetry schema describes exactly what an agent publishes (the message built by
the agent process's own code on a real agent core of the paper scenario)."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

from rpbc_dist.agent_proc.core import AgentCore
from rpbc_dist.logs.jsonschema import schema_problems
from rpbc_dist.runtime.agent import AgentProcess
from rpbc_dist.schemas.scenario import load_scenario
from rpbc_dist.schemas.topics import TELEMETRY_EDGE_SCHEMA, TELEMETRY_SCHEMA

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "rpbc_dist" / "data" / "scenarios" / "paper.yaml"
TYPES = {
    "number": (int, float),
    "integer": (int,),
    "string": (str,),
    "array": (list,),
    "boolean": (bool,),
}


def _check(value: Any, schema: dict[str, Any], where: str) -> None:
    t = schema["type"]
    if t == "object":
        assert isinstance(value, dict), where
        props = schema["properties"]
        extra = schema.get("additionalProperties")
        for k, v in value.items():
            sub = props.get(k, extra)
            assert sub is not None, f"{where}.{k} is not in the schema"
            _check(v, sub, f"{where}.{k}")
        if extra is None:
            assert set(props) <= set(value), f"{where}: missing {set(props) - set(value)}"
        return
    if value is None and "null" in schema.get("description", ""):
        return
    assert isinstance(value, TYPES[t]), (where, value)
    assert t == "boolean" or not isinstance(value, bool), (where, value)
    if t == "array":
        for n, v in enumerate(value):
            _check(v, schema["items"], f"{where}[{n}]")


@pytest.mark.parametrize("agent", [0, 1])
def test_an_agents_telemetry_message_follows_the_schema(agent: int) -> None:
    s = load_scenario(PAPER)
    core = AgentCore(s, agent)
    for _ in range(50):
        core.control_tick()
    sent: list[bytes] = []
    proc = SimpleNamespace(
        core=core,
        name=f"agent-{agent}",
        incarnation=1,
        stats=SimpleNamespace(misses=3),
        telemetry=SimpleNamespace(put=sent.append),
    )
    AgentProcess._publish_telemetry(proc, 123_000_000, 12, 42_000)  # type: ignore[arg-type]
    msg = json.loads(sent[0])
    assert set(TELEMETRY_SCHEMA["required"]) <= set(msg)
    assert set(msg) <= set(TELEMETRY_SCHEMA["properties"])
    _check(msg, TELEMETRY_SCHEMA, "telemetry")
    assert set(msg["edges"]) == {str(j) for j in s.neighbours(agent)}
    for e in msg["edges"].values():
        assert set(e) == set(TELEMETRY_EDGE_SCHEMA["properties"])
    assert (msg["proc"], msg["period"], msg["misses"]) == (f"agent-{agent}", 12, 3)
    assert len(msg["q"]) == (7 if agent == 0 else 3)


def test_the_telemetry_schemas_are_foxglove_representable() -> None:
    assert schema_problems(TELEMETRY_SCHEMA) == []
    assert schema_problems(TELEMETRY_EDGE_SCHEMA) == []
