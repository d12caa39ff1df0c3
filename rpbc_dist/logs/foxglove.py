"""Foxglove readiness of our logs: message and whole-file checks, and ``foxglove.PoseInFrame``.

Messages must be UTF-8 JSON objects without ``NaN`` / ``Infinity`` literals
(:func:`check_json_message`); channels must use message encoding ``json`` with schema encoding
``jsonschema`` and schemas that pass :func:`rpbc_dist.logs.jsonschema.schema_problems`
(:func:`check_foxglove_file` checks all of it on a file, torn ones too).

Poses for Foxglove's 3D panel: register :data:`~rpbc_dist.schemas.topics.FOXGLOVE_POSE_SCHEMA`
under the well-known schema name ``foxglove.PoseInFrame`` (:func:`register_pose`) and log
:func:`pose_record` dicts::

    register_pose(log, "/agent/pose")
    log.log("/agent/pose", pose_record("world", z_xyz, quat_from_yaw(theta), t_ns), t_ns)
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from mcap.records import Channel, Schema

from rpbc_dist.logs.jsonschema import schema_problems
from rpbc_dist.logs.scan import McapScan, Msg
from rpbc_dist.schemas.topics import FOXGLOVE_POSE_SCHEMA, POSE_SCHEMA_NAME, POSE_TOPIC

__all__ = [
    "check_foxglove_file",
    "check_json_message",
    "pose_record",
    "quat_from_yaw",
    "register_pose",
]


def _reject_constant(name: str) -> Any:
    """``parse_constant`` of :func:`json.loads` that refuses NaN / Infinity."""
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


def check_foxglove_file(
    path: str | Path, messages: bool = True, max_problems: int = 50
) -> list[str]:
    """All Foxglove problems of an MCAP file (torn files too): schema encodings and contents,
    channel message encodings and, with ``messages``, every JSON message (at most
    ``max_problems`` lines, then a count)."""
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
                problems.append(
                    f"schema {rec.name!r}: encoding {rec.encoding!r}, expected 'jsonschema'"
                )
                continue
            try:
                doc = json.loads(bytes(rec.data), parse_constant=_reject_constant)
            except ValueError as exc:
                problems.append(f"schema {rec.name!r}: invalid JSON ({exc})")
                continue
            problems.extend(f"schema {rec.name!r}: {p}" for p in schema_problems(doc))
        elif isinstance(rec, Channel) and rec.id not in channels:
            channels[rec.id] = rec
            if rec.message_encoding != "json":
                problems.append(
                    f"channel {rec.topic}: message encoding "
                    f"{rec.message_encoding!r}, expected 'json'"
                )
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


def pose_record(
    frame_id: str, xyz: Iterable[Any], quat_xyzw: Iterable[Any], t_ns: int
) -> dict[str, Any]:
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
    """Declare ``topic`` of a :class:`~rpbc_dist.logs.writer.McapLog` as
    ``foxglove.PoseInFrame``."""
    log.register(topic, FOXGLOVE_POSE_SCHEMA, name=POSE_SCHEMA_NAME)
