"""A small Foxglove WebSocket client for the live-view tests, with a schema-driven decoder.

:class:`FoxgloveClient` speaks the Foxglove WebSocket protocol with the ``websockets`` package:
it reads ``serverInfo`` and ``advertise``, subscribes to chosen topics and collects the binary
``messageData`` frames (opcode 1: subscription id u32, log time u64, payload).  Payloads are
decoded with the schema the server advertised: JSON for ``json`` channels, and protobuf for
``protobuf`` channels through :func:`decode_protobuf`, a minimal protobuf decoder driven by the
advertised ``FileDescriptorSet`` itself — a message decodes only if it matches the schema the
server declared, so the tests check the schemas and not just the bytes.
"""

from __future__ import annotations

import base64
import json
import struct
import time
from dataclasses import dataclass, field
from typing import Any

from websockets.sync.client import connect

#: the subprotocol of the Foxglove WebSocket protocol as foxglove-sdk >= 0.x names it (the
#: messages are those of "foxglove.websocket.v1")
SDK_SUBPROTOCOL = "foxglove.sdk.v1"
LEGACY_SUBPROTOCOL = "foxglove.websocket.v1"


# ------------------------------------------------------------------ protobuf wire format
def _varint(b: bytes, i: int) -> tuple[int, int]:
    shift = out = 0
    while True:
        c = b[i]
        i += 1
        out |= (c & 0x7F) << shift
        if c < 0x80:
            return out, i
        shift += 7


def _fields(b: bytes) -> list[tuple[int, int, Any]]:
    """(field number, wire type, raw value) of every field of one message."""
    out, i = [], 0
    while i < len(b):
        key, i = _varint(b, i)
        num, wt = key >> 3, key & 7
        if wt == 0:
            v, i = _varint(b, i)
        elif wt == 1:
            v, i = b[i : i + 8], i + 8
        elif wt == 2:
            n, i = _varint(b, i)
            v, i = b[i : i + n], i + n
        elif wt == 5:
            v, i = b[i : i + 4], i + 4
        else:
            raise ValueError(f"unsupported wire type {wt}")
        out.append((num, wt, v))
    return out


@dataclass
class _Field:
    name: str
    number: int
    repeated: bool
    type: int
    type_name: str


def descriptor_messages(fds: bytes) -> dict[str, list[_Field]]:
    """Message types of a serialized ``FileDescriptorSet``: full name → fields."""
    out: dict[str, list[_Field]] = {}

    def message(b: bytes, scope: str) -> None:
        name, fields, nested = "", [], []
        for num, _wt, v in _fields(b):
            if num == 1:
                name = v.decode()
            elif num == 2:
                f = {n: val for n, _w, val in _fields(v)}
                fields.append(
                    _Field(
                        f[1].decode(), f[3], f.get(4) == 3, f[5], f.get(6, b"").decode().lstrip(".")
                    )
                )
            elif num == 3:
                nested.append(v)
        full = f"{scope}.{name}" if scope else name
        out[full] = fields
        for n in nested:
            message(n, full)

    for num, _wt, fd in _fields(fds):
        if num != 1:
            continue
        parts = _fields(fd)
        pkg = next((v.decode() for n, _w, v in parts if n == 2), "")
        for n, _w, v in parts:
            if n == 4:
                message(v, pkg)
    return out


_SCALAR = {1: "<d", 2: "<f", 6: "<Q", 7: "<I", 15: "<i", 16: "<q"}
_VARINT_TYPES = {3, 4, 5, 8, 13, 14, 17, 18}


def _scalar(t: int, wt: int, v: Any) -> Any:
    if t in _SCALAR:
        return struct.unpack(_SCALAR[t], v)[0]
    if t == 8:
        return bool(v)
    if t in (17, 18):
        return (v >> 1) ^ -(v & 1)
    if t == 5 and v >= 1 << 63:  # negative int32 as a 10-byte varint
        return v - (1 << 64)
    return v


def decode_protobuf(types: dict[str, list[_Field]], name: str, b: bytes) -> dict[str, Any]:
    """Decode one message of type ``name`` with the descriptor's field table.

    Raises:
        ValueError: a field number the schema does not know, or a wire type that does not fit.
    """
    table = {f.number: f for f in types[name]}
    out: dict[str, Any] = {}
    for num, wt, v in _fields(b):
        f = table.get(num)
        if f is None:
            raise ValueError(f"{name}: unknown field {num}")
        if f.type == 11:
            val: Any = [decode_protobuf(types, f.type_name, v)]
        elif f.type == 9:
            val = [v.decode()]
        elif f.type == 12:
            val = [bytes(v)]
        elif wt == 2 and (f.type in _SCALAR or f.type in _VARINT_TYPES):  # packed
            vals, i = [], 0
            if f.type in _SCALAR:
                size = struct.calcsize(_SCALAR[f.type])
                vals = [
                    struct.unpack_from(_SCALAR[f.type], v, k)[0] for k in range(0, len(v), size)
                ]
            else:
                while i < len(v):
                    x, i = _varint(v, i)
                    vals.append(_scalar(f.type, 0, x))
            val = vals
        else:
            expected = 1 if f.type in (1, 6, 16) else 5 if f.type in (2, 7, 15) else 0
            if wt != expected:
                raise ValueError(f"{name}.{f.name}: wire type {wt}, schema type {f.type}")
            val = [_scalar(f.type, wt, v)]
        if f.repeated:
            out.setdefault(f.name, []).extend(val)
        else:
            out[f.name] = val[-1]
    return out


# ------------------------------------------------------------------ the client
@dataclass
class Received:
    """One message: channel, log time [ns], arrival (monotonic s), decoded payload."""

    topic: str
    log_time: int
    t_recv: float
    msg: dict[str, Any]


@dataclass
class FoxgloveClient:
    """Connects, records serverInfo / advertise, subscribes, decodes (module docstring)."""

    url: str
    subprotocols: tuple[str, ...] = (SDK_SUBPROTOCOL, LEGACY_SUBPROTOCOL)
    server_info: dict[str, Any] = field(default_factory=dict)
    channels: dict[int, dict[str, Any]] = field(default_factory=dict)
    received: list[Received] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        # entered like a context manager (websockets >= 17.1); closed by close()
        self.ws = connect(
            self.url, subprotocols=list(self.subprotocols), open_timeout=10, close_timeout=1
        )
        self.ws.__enter__()
        self.subprotocol = self.ws.subprotocol
        self._subs: dict[int, int] = {}
        self._types: dict[int, dict[str, list[_Field]]] = {}

    def by_topic(self) -> dict[str, dict[str, Any]]:
        """Advertised channels by topic."""
        return {c["topic"]: c for c in self.channels.values()}

    def _control(self, d: dict[str, Any]) -> None:
        op = d.get("op")
        if op == "serverInfo":
            self.server_info = d
        elif op == "advertise":
            for c in d["channels"]:
                self.channels[c["id"]] = c
        elif op == "unadvertise":
            for cid in d.get("channelIds", []):
                self.channels.pop(cid, None)

    def _decode(self, ch: dict[str, Any], payload: bytes) -> dict[str, Any]:
        if ch["encoding"] == "json":
            return json.loads(payload)
        if ch["encoding"] == "protobuf":
            if ch["id"] not in self._types:
                self._types[ch["id"]] = descriptor_messages(base64.b64decode(ch["schema"]))
            return decode_protobuf(self._types[ch["id"]], ch["schemaName"], payload)
        raise ValueError(f"unexpected encoding {ch['encoding']}")

    def _frame(self, m: str | bytes) -> None:
        if isinstance(m, str):
            self._control(json.loads(m))
            return
        if m[0] != 1:
            return
        sid, log_time = struct.unpack_from("<IQ", m, 1)
        cid = self._subs.get(sid)
        ch = self.channels.get(cid) if cid is not None else None
        if ch is None:
            return
        try:
            msg = self._decode(ch, bytes(m[13:]))
        except Exception as exc:
            self.errors.append(f"{ch['topic']}: {exc!r}")
            return
        self.received.append(Received(ch["topic"], log_time, time.monotonic(), msg))

    def pump(self, seconds: float) -> None:
        """Read frames for ``seconds``."""
        t_end = time.monotonic() + seconds
        while (left := t_end - time.monotonic()) > 0:
            try:
                m = self.ws.recv(timeout=min(left, 0.5))
            except TimeoutError:
                continue
            self._frame(m)

    def wait_channels(self, topics: set[str], timeout_s: float = 20.0) -> None:
        """Until every topic in ``topics`` is advertised.

        Raises:
            TimeoutError: some were not.
        """
        t_end = time.monotonic() + timeout_s
        while not topics <= set(self.by_topic()):
            if time.monotonic() > t_end:
                raise TimeoutError(f"not advertised: {sorted(topics - set(self.by_topic()))}")
            self.pump(0.2)

    def subscribe(self, topics: set[str]) -> None:
        """Subscribe to the advertised channels of ``topics``."""
        subs = []
        for topic, ch in self.by_topic().items():
            if topic in topics:
                sid = len(self._subs) + 1
                self._subs[sid] = ch["id"]
                subs.append({"id": sid, "channelId": ch["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def close(self) -> None:
        """Close the connection."""
        self.ws.close()
