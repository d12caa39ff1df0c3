"""LiveChannels: every topic with the intended schema and encoding; the JSON schemas are ones
Foxglove can represent; publish routes dicts to JSON and messages to typed channels."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("foxglove")

import foxglove  # noqa: E402
from foxglove.messages import PoseInFrame  # noqa: E402

from rpbc_dist.logs.jsonschema import schema_problems  # noqa: E402
from rpbc_dist.runtime.live_channels import LiveChannels, json_schemas  # noqa: E402


def test_json_schemas_are_foxglove_representable() -> None:
    schemas = json_schemas()
    assert set(schemas) == {
        "rpbc.live.AgentState",
        "rpbc.live.Energy",
        "rpbc.live.Formation",
        "rpbc.live.Network",
        "std_msgs/String",
    }
    for name, s in schemas.items():
        assert schema_problems(s) == [], name


def test_channels_topics_schemas_and_routing() -> None:
    ctx = foxglove.Context()
    ch = LiveChannels(ctx, ["agent-0", "agent-1"], ["agent-0"], network=True)
    want = {
        "/tf": ("protobuf", "foxglove.FrameTransforms"),
        "/scene": ("protobuf", "foxglove.SceneUpdate"),
        "/formation": ("json", "rpbc.live.Formation"),
        "/network": ("json", "rpbc.live.Network"),
        "/agent-0/pose": ("protobuf", "foxglove.PoseInFrame"),
        "/agent-0/state": ("json", "rpbc.live.AgentState"),
        "/agent-0/energy": ("json", "rpbc.live.Energy"),
        "/agent-0/robot_description": ("json", "std_msgs/String"),
        "/agent-1/pose": ("protobuf", "foxglove.PoseInFrame"),
        "/agent-1/state": ("json", "rpbc.live.AgentState"),
        "/agent-1/energy": ("json", "rpbc.live.Energy"),
    }
    assert ch.topics() == sorted(want)
    for topic, (enc, name) in want.items():
        c = ch.json.get(topic) or ch.typed[topic]
        assert (c.message_encoding, c.schema_name()) == (enc, name), topic
        if enc == "json":
            assert json.loads(c.schema().data) == json_schemas()[name]
    assert not ch.wants("/agent-0/state")  # no sink in this context
    out = [("/agent-0/state", {"t": 1.0}), ("/agent-0/pose", PoseInFrame()), ("/nope", {})]
    assert ch.publish(out, 1) == 2
    ch.close()
    assert LiveChannels(foxglove.Context(), ["agent-0"], [], network=False).topics() == [
        "/agent-0/energy",
        "/agent-0/pose",
        "/agent-0/state",
        "/formation",
        "/scene",
        "/tf",
    ]
