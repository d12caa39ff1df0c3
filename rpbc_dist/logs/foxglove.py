"""Foxglove compatibility: schema / message checks and the ``foxglove.PoseInFrame`` helper.

Rules checked (Foxglove's open-source JSON-schema parser, ``parseJsonSchema`` of
``@foxglove/mcap-support``, and DESIGN §3):

* the root is ``{"type": "object", "properties": {...}}``;
* every property has exactly one ``type``, a string among ``boolean``, ``string``, ``number``,
  ``integer``, ``object``, ``array`` (a type list such as ``["number", "null"]``, ``"null"`` or a
  missing type is rejected);
* no ``$ref`` / ``$defs`` / ``definitions`` / ``anyOf`` / ``allOf`` / ``prefixItems``;
  ``oneOf`` only as an enum of numeric ``const`` alternatives (each with a ``title``:
  Foxglove names the constants after it);
* an object has ``properties``; an array has a single ``items`` schema whose type is not
  ``array`` (no nested arrays) and not a base64 string;
* a string's ``contentEncoding`` is absent or ``base64``;
* no NaN / Infinity anywhere (JSON cannot carry them).

Messages must be UTF-8 JSON objects without ``NaN`` / ``Infinity`` literals; channels must use
message encoding ``json`` with schema encoding ``jsonschema``.

Poses for Foxglove's 3D panel: register ``FOXGLOVE_POSE_SCHEMA`` under the well-known schema name
``foxglove.PoseInFrame`` and log :func:`pose_record` dicts::

    log.register("/agent/pose", FOXGLOVE_POSE_SCHEMA, name=POSE_SCHEMA_NAME)
    log.log("/agent/pose", pose_record("world", z_xyz, quat_from_yaw(theta), t_ns), t_ns)
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from rpbc_dist.logs.writer import SchemaError, check_flat

__all__ = [
    "FOXGLOVE_POSE_SCHEMA",
    "POSE_SCHEMA_NAME",
    "POSE_TOPIC",
    "check_foxglove_file",
    "check_foxglove_schema",
    "check_json_message",
    "pose_record",
    "quat_from_yaw",
    "register_pose",
]

POSE_SCHEMA_NAME = "foxglove.PoseInFrame"
POSE_TOPIC = "/agent/pose"
TYPES = ("boolean", "string", "number", "integer", "object", "array")
FORBIDDEN = ("$ref", "$defs", "definitions", "anyOf", "allOf", "prefixItems")


def _vec(title: str, desc: str, names: Sequence[str]) -> dict[str, Any]:
    return {
        "title": title,
        "description": desc,
        "type": "object",
        "properties": {n: {"type": "number", "description": f"{n} value"} for n in names},
        "required": list(names),
    }


#: JSON schema of Foxglove's well-known ``foxglove.PoseInFrame`` message (the core fields of
#: ``schemas/jsonschema/PoseInFrame.json`` in foxglove/schemas).
FOXGLOVE_POSE_SCHEMA: dict[str, Any] = {
    "title": POSE_SCHEMA_NAME,
    "description": "A timestamped pose for an object or reference frame in 3D space",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "title": "time",
            "properties": {
                "sec": {"type": "integer", "minimum": 0},
                "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
            },
            "description": "Timestamp of pose",
        },
        "frame_id": {
            "type": "string",
            "description": "Frame of reference for pose position and orientation",
        },
        "pose": {
            "title": "foxglove.Pose",
            "description": "Pose in 3D space",
            "type": "object",
            "properties": {
                "position": _vec("foxglove.Vector3", "Point denoting position in 3D space",
                                 ("x", "y", "z")),
                "orientation": _vec("foxglove.Quaternion",
                                    "Quaternion denoting orientation in 3D space",
                                    ("x", "y", "z", "w")),
            },
            "required": ["position", "orientation"],
        },
    },
    "required": ["timestamp", "frame_id", "pose"],
}


# --------------------------------------------------------------------------------------------
# schema checks


def check_foxglove_schema(schema: Any) -> list[str]:
    """Problems that would make Foxglove reject (or mis-read) this JSON schema; ``[]`` if none.

    A superset of :func:`rpbc_dist.logs.writer.check_flat`, reported as a list (one string per
    problem, each starting with the JSON path, ``$`` = root) instead of an exception.
    """
    problems: list[str] = []

    def walk(node: Any, path: str, root: bool) -> None:
        if not isinstance(node, Mapping):
            problems.append(f"{path}: schema is not an object ({type(node).__name__})")
            return
        for bad in FORBIDDEN:
            if bad in node:
                problems.append(f"{path}: forbidden keyword {bad!r}")
        if "oneOf" in node and not root:
            alts = node["oneOf"]
            if not isinstance(alts, list) or not alts or not all(
                isinstance(a, Mapping) and isinstance(a.get("const"), int | float)
                and not isinstance(a.get("const"), bool) for a in alts
            ):
                problems.append(f"{path}: oneOf is allowed only as numeric const alternatives")
            else:
                for n, a in enumerate(alts):
                    if not isinstance(a.get("title"), str):
                        problems.append(f"{path}.oneOf[{n}]: const alternative without a title")
            return  # Foxglove reads such a field as an enum and ignores its type
        typ = node.get("type")
        if typ is None:
            problems.append(f"{path}: missing 'type'")
            return
        if isinstance(typ, list):
            problems.append(f"{path}: type list {typ!r} (one type per property; drop 'null')")
            return
        if typ not in TYPES:
            problems.append(f"{path}: unsupported type {typ!r} (one of {', '.join(TYPES)})")
            return
        if root and typ != "object":
            problems.append(f"{path}: the root must be an object schema, got {typ!r}")
        if typ == "object":
            props = node.get("properties")
            if not isinstance(props, Mapping):
                problems.append(f"{path}: object without 'properties'")
                return
            for k, v in props.items():
                walk(v, f"{path}.{k}", False)
        elif typ == "array":
            items = node.get("items")
            if not isinstance(items, Mapping):
                problems.append(f"{path}: array without a single 'items' schema")
                return
            ityp = items.get("type")
            if ityp == "array":
                problems.append(f"{path}: nested arrays are not supported")
            if ityp == "string" and items.get("contentEncoding") is not None:
                problems.append(f"{path}: arrays of base64 strings are not supported")
            walk(items, f"{path}[]", False)
        elif typ == "string":
            enc = node.get("contentEncoding")
            if enc not in (None, "base64"):
                problems.append(f"{path}: contentEncoding {enc!r} (only base64 is supported)")

    walk(schema, "$", True)
    try:
        json.dumps(schema, allow_nan=False)
    except ValueError:
        problems.append("$: NaN/Infinity in the schema")
    except TypeError as exc:
        problems.append(f"$: not JSON-serialisable ({exc})")
    if not problems and isinstance(schema, Mapping):
        try:
            check_flat(schema)
        except SchemaError as exc:  # safety net: anything check_flat knows and we don't
            problems.append(str(exc))
    return problems


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} literal")


def check_json_message(data: bytes | bytearray | memoryview | str) -> list[str]:
    """Problems of one JSON message for Foxglove: not UTF-8, not JSON, NaN/Infinity, not an
    object.  ``[]`` if none."""
    if isinstance(data, str):
        text = data
    else:
        try:
            text = bytes(data).decode("utf-8")
        except UnicodeDecodeError as exc:
            return [f"not UTF-8: {exc}"]
    try:
        obj = json.loads(text, parse_constant=_reject_constant)
    except ValueError as exc:
        msg = str(exc)
        if "literal" in msg and any(c in msg for c in ("NaN", "Infinity")):
            return [f"non-finite number: {msg}"]
        return [f"invalid JSON: {msg}"]
    if not isinstance(obj, dict):
        return [f"the message is a JSON {type(obj).__name__}, not an object"]
    return []


def check_foxglove_file(path: str | Path, messages: bool = True,
                        max_problems: int = 50) -> list[str]:
    """All Foxglove problems of an MCAP file (torn files too): schema encodings and contents,
    channel message encodings and, with ``messages``, every JSON message."""
    from mcap.records import Channel, Schema

    from rpbc_dist.logs.tools import McapScan, Msg

    problems: list[str] = []
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    bad_msgs = 0
    scan = McapScan(path, None if messages else ())
    for _g, rec in scan.records():
        if type(rec) is Msg:
            ch = channels.get(rec.channel_id)
            if ch is not None and ch.message_encoding == "json":
                p = check_json_message(rec.data)
                if p:
                    bad_msgs += 1
                    if len(problems) < max_problems:
                        problems.append(f"{ch.topic} message at {rec.log_time}: {p[0]}")
        elif isinstance(rec, Schema) and rec.id not in schemas:
            schemas[rec.id] = rec
            if rec.encoding != "jsonschema":
                problems.append(f"schema {rec.name!r}: encoding {rec.encoding!r}, "
                                "expected 'jsonschema'")
                continue
            try:
                doc = json.loads(bytes(rec.data), parse_constant=_reject_constant)
            except ValueError as exc:
                problems.append(f"schema {rec.name!r}: invalid JSON ({exc})")
                continue
            problems.extend(f"schema {rec.name!r}: {p}" for p in check_foxglove_schema(doc))
        elif isinstance(rec, Channel) and rec.id not in channels:
            channels[rec.id] = rec
            if rec.message_encoding != "json":
                problems.append(f"channel {rec.topic}: message encoding "
                                f"{rec.message_encoding!r}, expected 'json'")
            if rec.schema_id == 0:
                problems.append(f"channel {rec.topic}: no schema")
    if bad_msgs > max_problems:
        problems.append(f"… {bad_msgs} bad messages in all")
    return problems


# --------------------------------------------------------------------------------------------
# poses


def _finite(values: Iterable[Any], n: int, what: str) -> list[float]:
    out = [float(v) for v in values]
    if len(out) != n:
        raise ValueError(f"{what}: expected {n} values, got {len(out)}")
    if not all(math.isfinite(v) for v in out):
        raise ValueError(f"{what}: non-finite value in {out}")
    return out


def pose_record(frame_id: str, xyz: Iterable[Any], quat_xyzw: Iterable[Any],
                t_ns: int) -> dict[str, Any]:
    """A ``foxglove.PoseInFrame`` message (a fresh dict, ready for :meth:`McapLog.log`).

    Args:
        frame_id: frame the pose is expressed in (e.g. ``"world"``).
        xyz: position [m] (3 values; numpy arrays are fine).
        quat_xyzw: orientation quaternion (x, y, z, w), used as given.
        t_ns: timestamp [ns] (≥ 0), split into ``sec`` / ``nsec``.

    Raises:
        ValueError: wrong lengths, non-finite values or a negative timestamp.
    """
    x, y, z = _finite(xyz, 3, "position")
    qx, qy, qz, qw = _finite(quat_xyzw, 4, "orientation")
    t = int(t_ns)
    if t < 0:
        raise ValueError(f"timestamp must be >= 0 ns, got {t}")
    sec, nsec = divmod(t, 1_000_000_000)
    return {
        "timestamp": {"sec": sec, "nsec": nsec},
        "frame_id": str(frame_id),
        "pose": {
            "position": {"x": x, "y": y, "z": z},
            "orientation": {"x": qx, "y": qy, "z": qz, "w": qw},
        },
    }


def quat_from_yaw(theta: float) -> tuple[float, float, float, float]:
    """Quaternion (x, y, z, w) of a rotation by ``theta`` [rad] about z (a ground robot)."""
    return (0.0, 0.0, math.sin(theta / 2.0), math.cos(theta / 2.0))


def register_pose(log: Any, topic: str = POSE_TOPIC) -> None:
    """Declare ``topic`` of an :class:`rpbc_dist.logs.writer.McapLog` as ``foxglove.PoseInFrame``."""
    log.register(topic, FOXGLOVE_POSE_SCHEMA, name=POSE_SCHEMA_NAME)
