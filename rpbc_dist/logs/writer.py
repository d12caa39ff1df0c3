"""MCAP logging kept off the control loop.

:class:`McapLog` gives a real-time loop an O(1), non-blocking :meth:`McapLog.log`: the call only
appends a tuple to a :class:`collections.deque` (atomic under the GIL, no lock, no I/O, no JSON).
A daemon writer thread drains the queue into :class:`mcap.writer.Writer` — JSON encoding,
channel registration, chunk compression and file I/O all happen there (DESIGN §3: the MCAP
writer stalls 2–20 ms when it closes a chunk).

Crash safety: chunks are small (64 KiB by default) *and* the writer flushes (closes the open
chunk and flushes the file) at least every ``flush_interval_s`` (0.5 s), so a SIGKILLed process
loses at most ~``flush_interval_s`` + one polling interval of log. Such a torn file has no
summary/footer, so the indexed reader rejects it, but :func:`read_records` (stream reader, stops
cleanly at the first incomplete chunk) reads it and :func:`recover` rewrites it as a valid,
indexed file.

Encoding conventions (Foxglove-compatible JSON):

* message encoding ``json``, schema encoding ``jsonschema``;
* NaN / ±Infinity never appear in the JSON: they are written as ``null``;
* ``bytes`` values (e.g. raw packets from :meth:`McapLog.log_bytes`) are written as **base64**
  strings, declared in the schema as ``{"type": "string", "contentEncoding": "base64"}``, which
  Foxglove decodes to a byte array; :func:`b64_field` decodes them back;
* numpy arrays / scalars are converted with ``tolist()`` / ``item()``; pydantic models with
  ``model_dump(mode="json")``; dataclasses with ``dataclasses.asdict``;
* schemas written into the file are *flat* in the sense of Foxglove's JSON-schema parser
  (``@foxglove/mcap-support`` ``parseJsonSchema``): no ``$ref``/``$defs``, no
  ``anyOf``/``allOf``/``prefixItems``, every property has a single string ``type``, arrays have
  ``items`` of a non-array type. :func:`flatten_schema` converts a pydantic JSON schema,
  :func:`check_flat` verifies one.

The caller hands over ownership of ``obj``: do not mutate it after :meth:`McapLog.log` (build a
fresh dict per record, which is what a loop naturally does).
"""

from __future__ import annotations

import atexit
import base64
import copy
import dataclasses
import json
import logging
import math
import threading
import time
import weakref
from collections import deque
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

__all__ = [
    "McapLog",
    "SchemaError",
    "b64_field",
    "check_flat",
    "flatten_schema",
    "infer_schema",
    "read_metadata",
    "read_records",
    "recover",
]

_log = logging.getLogger(__name__)

_FOXGLOVE_TYPES = ("boolean", "string", "number", "integer", "object", "array")
_CTRL = object()  # topic marker of control items in the queue
_ENCODER_STRICT_ARGS: dict[str, Any] = {"allow_nan": False, "separators": (",", ":")}


class SchemaError(ValueError):
    """A JSON schema is not flat / not representable for Foxglove."""


# --------------------------------------------------------------------------------------------
# JSON encoding


def _default(o: Any) -> Any:
    """``json`` fallback: bytes → base64, numpy → lists/scalars, models → dicts."""
    if isinstance(o, bytes | bytearray | memoryview):
        return base64.b64encode(bytes(o)).decode("ascii")
    tolist = getattr(o, "tolist", None)  # numpy arrays and scalars
    if callable(tolist):
        return tolist()
    dump = getattr(o, "model_dump", None)  # pydantic
    if callable(dump):
        return dump(mode="json")
    if dataclasses.is_dataclass(o) and not isinstance(o, type):
        return dataclasses.asdict(o)
    if isinstance(o, set | frozenset):
        return list(o)
    raise TypeError(f"object of type {type(o).__name__} is not JSON serialisable")


def _sanitize(o: Any, depth: int = 0) -> Any:
    """Replace non-finite floats by ``None`` (recursively, through containers and numpy)."""
    if depth > 64:
        raise ValueError("object nested too deeply (circular reference?)")
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, str | int | bool) or o is None:
        return o
    if isinstance(o, dict):
        return {str(k): _sanitize(v, depth + 1) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_sanitize(v, depth + 1) for v in o]
    return _sanitize(_default(o), depth + 1)


_STRICT = json.JSONEncoder(default=_default, **_ENCODER_STRICT_ARGS)


def _to_json(obj: Any) -> bytes:
    try:
        return _STRICT.encode(obj).encode("utf-8")
    except ValueError:  # NaN/inf somewhere
        return _STRICT.encode(_sanitize(obj)).encode("utf-8")


def b64_field(value: str) -> bytes:
    """Decode a base64 field written for a ``bytes`` value (e.g. by :meth:`McapLog.log_bytes`)."""
    return base64.b64decode(value)


# --------------------------------------------------------------------------------------------
# Schemas


def _infer(v: Any, depth: int = 0) -> dict[str, Any] | None:
    """Flat schema of one value, or ``None`` if Foxglove cannot represent it (→ omitted)."""
    if depth > 32:
        return None
    if isinstance(v, bool):
        return {"type": "boolean"}
    if isinstance(v, int):
        return {"type": "integer"}
    if isinstance(v, float):
        return {"type": "number"}
    if isinstance(v, str):
        return {"type": "string"}
    if isinstance(v, bytes | bytearray | memoryview):
        return {"type": "string", "contentEncoding": "base64"}
    if isinstance(v, Mapping):
        return _infer_object(v, depth + 1)
    if isinstance(v, list | tuple):
        if not v:
            return None
        item = _infer(v[0], depth + 1)
        if item is None or item["type"] == "array" or "contentEncoding" in item:
            return None
        if item["type"] == "integer" and any(isinstance(x, float) for x in v):
            item = {"type": "number"}
        return {"type": "array", "items": item}
    if v is None:
        return None
    try:
        return _infer(_default(v), depth + 1)
    except TypeError:
        return None


def _infer_object(obj: Mapping[str, Any], depth: int = 0) -> dict[str, Any]:
    props: dict[str, Any] = {}
    for k, v in obj.items():
        s = _infer(v, depth)
        if s is not None:
            props[str(k)] = s
    return {"type": "object", "properties": props}


def infer_schema(obj: Mapping[str, Any], title: str | None = None) -> dict[str, Any]:
    """A flat JSON schema describing ``obj`` (fields of unrepresentable type are omitted)."""
    schema = _infer_object(obj)
    if title:
        schema = {"title": title, **schema}
    return schema


_META_KEYS = ("title", "description")


def _resolve_ref(ref: str, defs: Mapping[str, Any]) -> dict[str, Any]:
    for prefix in ("#/$defs/", "#/definitions/"):
        if ref.startswith(prefix):
            name = ref[len(prefix) :]
            if name in defs:
                return defs[name]
    raise SchemaError(f"cannot resolve $ref {ref!r}")


def _flatten(node: Any, defs: Mapping[str, Any], stack: tuple[str, ...]) -> dict[str, Any] | None:
    """Flatten one schema node; ``None`` means "not representable, drop this property"."""
    if node is True or node == {}:
        return None
    if not isinstance(node, Mapping):
        return None
    node = dict(node)
    if "$ref" in node:
        ref = node.pop("$ref")
        if ref in stack:  # recursive model: cut the cycle here
            return None
        target = _resolve_ref(ref, defs)
        merged = {**target, **{k: v for k, v in node.items() if k in _META_KEYS}}
        return _flatten(merged, defs, (*stack, ref))
    if "allOf" in node:
        parts = node.pop("allOf")
        merged: dict[str, Any] = {}
        for part in parts:
            flat = _flatten(part, defs, stack)
            if flat:
                props = {**merged.get("properties", {}), **flat.get("properties", {})}
                merged.update(flat)
                if props:
                    merged["properties"] = props
        merged.update({k: v for k, v in node.items() if k in _META_KEYS})
        return _flatten(merged, defs, stack) if merged else None
    for union_key in ("anyOf", "oneOf"):
        if union_key in node:
            alts = node.pop(union_key)
            if union_key == "oneOf" and all(
                isinstance(a, Mapping) and isinstance(a.get("const"), int | float) for a in alts
            ):
                # numeric-const oneOf is the one union Foxglove accepts (as an enum)
                return {**node, "oneOf": [dict(a) for a in alts]}
            flats = [
                f
                for a in alts
                if not (isinstance(a, Mapping) and a.get("type") == "null")
                for f in [_flatten(a, defs, stack)]
                if f is not None
            ]
            if not flats:
                return None
            chosen = flats[0]
            types = {f.get("type") for f in flats}
            if types <= {"integer", "number"} and "number" in types:
                chosen = {"type": "number"}
            meta = {k: v for k, v in node.items() if k in _META_KEYS}
            return {**chosen, **meta}
    node.pop("$defs", None)
    node.pop("definitions", None)
    node.pop("discriminator", None)
    node.pop("$schema", None)
    typ = node.get("type")
    if isinstance(typ, list):
        non_null = [t for t in typ if t != "null"]
        if not non_null:
            return None
        typ = (
            "number"
            if set(non_null) <= {"integer", "number"} and "number" in non_null
            else (non_null[0])
        )
        node["type"] = typ
    if typ is None:
        if "properties" in node:
            typ = node["type"] = "object"
        elif "const" in node or "enum" in node:
            vals = [node["const"]] if "const" in node else list(node["enum"])
            typ = node["type"] = _infer(vals[0])["type"] if vals and _infer(vals[0]) else None
            if typ is None:
                return None
        else:
            return None
    if typ not in _FOXGLOVE_TYPES:
        return None
    if typ == "object":
        props_in = node.get("properties", {}) or {}
        props: dict[str, Any] = {}
        for name, sub in props_in.items():
            flat = _flatten(sub, defs, stack)
            if flat is not None:
                props[name] = flat
        node["properties"] = props
        node.pop("additionalProperties", None)
        node.pop("patternProperties", None)
        req = node.get("required")
        if isinstance(req, list):
            kept = [r for r in req if r in props]
            if kept:
                node["required"] = kept
            else:
                node.pop("required")
    elif typ == "array":
        prefix = node.pop("prefixItems", None)
        items = node.get("items")
        if prefix:
            flats = [_flatten(p, defs, stack) for p in prefix]
            if any(f is None for f in flats):
                return None
            types = {f["type"] for f in flats}  # type: ignore[index]
            if len(types) == 1:
                items = flats[0]
            elif types <= {"integer", "number"}:
                items = {"type": "number"}
            else:
                return None
            node["items"] = items
        else:
            if not isinstance(items, Mapping):
                return None
            items = _flatten(items, defs, stack)
            if items is None:
                return None
            node["items"] = items
        if items["type"] == "array" or "contentEncoding" in items or "oneOf" in items:
            return None
    if "default" in node:
        try:
            json.dumps(node["default"], allow_nan=False)
        except (TypeError, ValueError):
            del node["default"]  # e.g. default=math.inf: JSON cannot carry it
    return node


def flatten_schema(schema: Mapping[str, Any]) -> dict[str, Any]:
    """Turn a (pydantic) JSON schema into a flat one that Foxglove's parser accepts.

    * ``$ref`` → the referenced ``$defs`` entry, inlined (recursive references are cut: the
      property is dropped); ``$defs``/``definitions`` removed;
    * ``anyOf``/``oneOf`` (e.g. ``Optional[X]``) → the first non-null branch (``integer`` ∪
      ``number`` → ``number``); type lists ``["number", "null"]`` → ``"number"``. A ``oneOf`` of
      numeric ``const`` alternatives (an int enum) is kept, Foxglove supports it;
    * ``allOf`` → merged;
    * ``prefixItems`` (tuples) → ``items`` of the common type (int ∪ float → number);
    * properties Foxglove cannot represent (``Any``, nested arrays, arrays of bytes, null-only)
      are dropped — the data is still in the messages, only the schema omits them;
    * ``default`` values JSON cannot carry (±inf, NaN) are removed.

    Raises:
        SchemaError: the root is not an object schema, or a ``$ref`` cannot be resolved.
    """
    defs: dict[str, Any] = {}
    defs.update(schema.get("definitions", {}) or {})
    defs.update(schema.get("$defs", {}) or {})
    flat = _flatten(copy.deepcopy(dict(schema)), defs, ())
    if flat is None or flat.get("type") != "object":
        raise SchemaError("the root of a message schema must be an object schema")
    check_flat(flat)
    return flat


def check_flat(schema: Mapping[str, Any]) -> None:
    """Raise :class:`SchemaError` unless ``schema`` is flat and Foxglove-representable."""
    problems: list[str] = []

    def walk(node: Any, path: str, is_root: bool) -> None:
        if not isinstance(node, Mapping):
            problems.append(f"{path}: not an object")
            return
        for bad in ("$ref", "$defs", "definitions", "anyOf", "allOf", "prefixItems"):
            if bad in node:
                problems.append(f"{path}: forbidden keyword {bad!r}")
        if "oneOf" in node and not all(
            isinstance(a, Mapping) and isinstance(a.get("const"), int | float)
            for a in node["oneOf"]
        ):
            problems.append(f"{path}: oneOf allowed only with numeric const alternatives")
        typ = node.get("type")
        if "oneOf" in node and typ is None:
            return
        if not isinstance(typ, str) or typ not in _FOXGLOVE_TYPES:
            problems.append(f"{path}: type must be one of {_FOXGLOVE_TYPES}, got {typ!r}")
            return
        if is_root and typ != "object":
            problems.append(f"{path}: root must be an object")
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
                problems.append(f"{path}: array without 'items'")
                return
            if items.get("type") == "array" or "contentEncoding" in items:
                problems.append(f"{path}: array items must be a non-array, non-bytes type")
            walk(items, f"{path}[]", False)
        elif typ == "string":
            enc = node.get("contentEncoding")
            if enc not in (None, "base64"):
                problems.append(f"{path}: contentEncoding must be base64")

    walk(schema, "$", True)
    try:
        json.dumps(schema, allow_nan=False)
    except ValueError:
        problems.append("$: NaN/Infinity in the schema")
    if problems:
        raise SchemaError("schema is not flat: " + "; ".join(problems))


# --------------------------------------------------------------------------------------------
# The logger


_COMPRESSION = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}


class McapLog:
    """Asynchronous MCAP writer with a non-blocking, O(1) :meth:`log`.

    Args:
        path: output file (created/truncated; parent directories are created).
        metadata: MCAP metadata records, ``{name: {key: value}}`` (values are ``str()``-ed),
            written at the start of the file (so they survive a crash).
        chunk_size: target chunk size in bytes (uncompressed).
        flush_interval_s: the writer closes the open chunk and flushes the file at least this
            often while records arrive (bounds what a SIGKILL loses).
        compression: ``"zstd"`` (default), ``"lz4"`` or ``"none"``.
        max_queue: bound of the queue (records beyond it are dropped and counted);
            ``None`` (default) = unbounded.
        high_water: queue depth above which a warning is logged (once per excursion).
        poll_interval_s: writer-thread sleep when the queue is empty.
        profile: MCAP profile string of the header.

    Counters (read any time, approximate while running): :attr:`records_written`,
    :attr:`dropped`, :attr:`errors` (records that could not be encoded),
    :attr:`max_queue_depth`; :meth:`stats` returns them all.
    """

    def __init__(
        self,
        path: str | Path,
        metadata: Mapping[str, Mapping[str, Any]] | None = None,
        *,
        chunk_size: int = 64 * 1024,
        flush_interval_s: float = 0.5,
        compression: str = "zstd",
        max_queue: int | None = None,
        high_water: int = 100_000,
        poll_interval_s: float = 0.02,
        profile: str = "",
    ) -> None:
        if compression not in _COMPRESSION:
            raise ValueError(f"compression must be one of {sorted(_COMPRESSION)}")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")  # noqa: SIM115 - closed by the writer thread
        self._writer = Writer(
            self._file, chunk_size=chunk_size, compression=_COMPRESSION[compression]
        )
        self._writer.start(profile=profile, library="rpbc_dist.logs.writer")
        for name, data in (metadata or {}).items():
            self._writer.add_metadata(str(name), {str(k): str(v) for k, v in data.items()})
        self._file.flush()

        self._q: deque[tuple[Any, Any, int, int | None, int]] = deque()
        self._max_queue = max_queue
        self._high_water = high_water
        self._flush_interval_s = flush_interval_s
        self._poll_interval_s = poll_interval_s
        self._channels: dict[str, int] = {}
        self._pending_schemas: dict[str, tuple[str, dict[str, Any]]] = {}
        self._closed = False
        self._finished = threading.Event()

        self.records_written = 0
        self.dropped = 0
        self.errors = 0
        self.max_queue_depth = 0
        self.flushes = 0

        self._thread = threading.Thread(
            target=self._run, name=f"mcaplog:{self.path.name}", daemon=True
        )
        self._thread.start()
        self._atexit = _make_atexit(self)
        atexit.register(self._atexit)

    # ---- caller side (hot path) ------------------------------------------------------------

    def log(
        self,
        topic: str,
        obj: Mapping[str, Any],
        log_time_ns: int,
        publish_time_ns: int | None = None,
        sequence: int = 0,
    ) -> bool:
        """Queue one JSON record (non-blocking, O(1)). Returns ``False`` if it was dropped.

        ``obj`` must not be mutated afterwards. ``publish_time_ns`` defaults to ``log_time_ns``.
        """
        q = self._q
        if self._closed or (self._max_queue is not None and len(q) >= self._max_queue):
            self.dropped += 1
            return False
        q.append((topic, obj, log_time_ns, publish_time_ns, sequence))
        return True

    def log_bytes(
        self,
        topic: str,
        data: bytes | bytearray | memoryview,
        log_time_ns: int,
        publish_time_ns: int | None = None,
        sequence: int = 0,
        fields: Mapping[str, Any] | None = None,
    ) -> bool:
        """Queue a raw byte string (e.g. a received packet) as ``{"data": <base64>, "len": n}``.

        ``fields`` are extra JSON fields of the record. Base64 encoding happens in the writer
        thread; a mutable buffer is copied here.
        """
        raw = data if isinstance(data, bytes) else bytes(data)
        obj: dict[str, Any] = {"data": raw, "len": len(raw)}
        if fields:
            obj.update(fields)
        return self.log(topic, obj, log_time_ns, publish_time_ns, sequence)

    # ---- control ---------------------------------------------------------------------------

    def register(self, topic: str, schema: Mapping[str, Any], name: str | None = None) -> None:
        """Declare the JSON schema of ``topic`` (flattened with :func:`flatten_schema`).

        Call before the first :meth:`log` on that topic; otherwise a schema is inferred from the
        first record. Registering an already used topic has no effect.
        """
        flat = flatten_schema(schema)
        self._q.append(
            (_CTRL, ("schema", topic, name or str(schema.get("title") or topic), flat), 0, None, 0)
        )

    def flush(self, timeout_s: float = 10.0) -> bool:
        """Wait until everything queued so far is written and flushed to the OS."""
        if self._closed:
            return self._finished.is_set()
        ev = threading.Event()
        self._q.append((_CTRL, ("flush", ev), 0, None, 0))
        return ev.wait(timeout_s)

    def close(self, timeout_s: float = 30.0) -> bool:
        """Drain the queue, finish the file (summary, footer) and close it. Idempotent.

        Returns ``True`` if the writer thread finished within ``timeout_s``.
        """
        if not self._closed:
            self._closed = True
            self._q.append((_CTRL, ("stop",), 0, None, 0))
            try:
                atexit.unregister(self._atexit)
            except Exception:  # pragma: no cover
                pass
        self._thread.join(timeout_s)
        return self._finished.is_set()

    def __enter__(self) -> McapLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def queue_depth(self) -> int:
        """Records currently waiting in the queue."""
        return len(self._q)

    def stats(self) -> dict[str, int]:
        """Counters: written, dropped, errors, max_queue_depth, queue_depth, flushes."""
        return {
            "written": self.records_written,
            "dropped": self.dropped,
            "errors": self.errors,
            "max_queue_depth": self.max_queue_depth,
            "queue_depth": len(self._q),
            "flushes": self.flushes,
        }

    # ---- writer thread ---------------------------------------------------------------------

    def _channel(self, topic: str, first: Any) -> int:
        pending = self._pending_schemas.pop(topic, None)
        if pending is not None:
            name, schema = pending
        else:
            name = topic
            try:
                schema = infer_schema(first if isinstance(first, Mapping) else {}, title=None)
            except Exception:
                schema = {"type": "object", "properties": {}}
        sid = self._writer.register_schema(
            name=name, encoding="jsonschema", data=json.dumps(schema, allow_nan=False).encode()
        )
        cid = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=sid)
        self._channels[topic] = cid
        return cid

    def _control(self, item: tuple[Any, ...]) -> bool:
        """Handle a control item; returns True when the thread must stop."""
        kind = item[0]
        if kind == "schema":
            _, topic, name, schema = item
            if topic not in self._channels:
                self._pending_schemas[topic] = (name, schema)
        elif kind == "flush":
            self._flush()
            item[1].set()
        elif kind == "stop":
            return True
        return False

    def _flush(self) -> None:
        self._writer.flush()
        self.flushes += 1

    def _run(self) -> None:
        q = self._q
        writer = self._writer
        last_flush = time.monotonic()
        dirty = False
        warned = False
        stop = False
        try:
            while not stop:
                depth = len(q)
                if depth > self.max_queue_depth:
                    self.max_queue_depth = depth
                if depth > self._high_water and not warned:
                    _log.warning(
                        "%s: log queue depth %d above %d", self.path, depth, self._high_water
                    )
                    warned = True
                elif warned and depth < self._high_water // 2:
                    warned = False
                if not depth:
                    time.sleep(self._poll_interval_s)
                    depth = len(q)
                    if depth > self.max_queue_depth:
                        self.max_queue_depth = depth
                n = 0
                while q:
                    topic, obj, t_log, t_pub, seq = q.popleft()
                    if topic is _CTRL:
                        if self._control(obj):
                            stop = True
                            break
                        continue
                    try:
                        cid = self._channels.get(topic)
                        if cid is None:
                            cid = self._channel(topic, obj)
                        data = _to_json(obj)
                        writer.add_message(
                            channel_id=cid,
                            log_time=int(t_log),
                            data=data,
                            publish_time=int(t_log if t_pub is None else t_pub),
                            sequence=int(seq),
                        )
                        self.records_written += 1
                        dirty = True
                    except Exception as exc:  # never let one bad record kill the writer
                        self.errors += 1
                        if self.errors <= 5:
                            _log.warning("%s: cannot log a record on %r: %s", self.path, topic, exc)
                    n += 1
                    if n % 128 == 0:
                        depth = len(q)
                        if depth > self.max_queue_depth:
                            self.max_queue_depth = depth
                        time.sleep(0)  # let a real-time thread take the GIL
                        if time.monotonic() - last_flush >= self._flush_interval_s:
                            break
                now = time.monotonic()
                if dirty and now - last_flush >= self._flush_interval_s:
                    self._flush()
                    last_flush = now
                    dirty = False
            writer.finish()
        except Exception:
            self._closed = True  # further log() calls are counted as dropped
            _log.exception("%s: MCAP writer thread failed", self.path)
        finally:
            try:
                self._file.close()
            finally:
                self._finished.set()


def _make_atexit(log: McapLog) -> Any:
    ref = weakref.ref(log)

    def _close_at_exit() -> None:
        obj = ref()
        if obj is not None:
            obj.close(timeout_s=5.0)

    return _close_at_exit


# --------------------------------------------------------------------------------------------
# Reading (works on torn files)


def _iter_raw(path: str | Path) -> Iterator[Any]:
    """Yield Schema, Channel, Message and Metadata records; stop at the first damaged record."""
    with open(path, "rb") as f:
        reader = StreamReader(f, emit_chunks=True, record_size_limit=1 << 30)
        it = reader.records
        while True:
            try:
                record = next(it)
            except StopIteration:
                return
            except Exception:  # torn tail: EndOfFile, short read, bad record
                return
            if isinstance(record, Chunk):
                try:
                    inner = breakup_chunk(record, validate_crc=True)
                except Exception:  # incomplete / corrupt chunk: everything after is lost
                    return
                yield from (r for r in inner if isinstance(r, Schema | Channel | Message))
            elif isinstance(record, Schema | Channel | Message | Metadata):
                yield record
            elif isinstance(record, Footer | DataEnd):
                return  # the summary section repeats schemas/channels: not data


def read_records(
    path: str | Path, topics: set[str] | None = None
) -> Iterator[tuple[str, int, int, int, dict[str, Any]]]:
    """Iterate ``(topic, log_time_ns, publish_time_ns, sequence, obj)`` in file order.

    Uses the stream reader, so it also works on a file whose writer was killed (every complete
    chunk is returned). Only JSON channels are decoded; ``topics`` filters.
    """
    channels: dict[int, Channel] = {}
    for rec in _iter_raw(path):
        if isinstance(rec, Channel):
            channels[rec.id] = rec
        elif isinstance(rec, Message):
            ch = channels.get(rec.channel_id)
            if ch is None or ch.message_encoding != "json":
                continue
            if topics is not None and ch.topic not in topics:
                continue
            try:
                obj = json.loads(rec.data)
            except ValueError:
                continue
            yield ch.topic, rec.log_time, rec.publish_time, rec.sequence, obj


def read_metadata(path: str | Path) -> dict[str, dict[str, str]]:
    """The metadata records of a file (also of a torn one)."""
    out: dict[str, dict[str, str]] = {}
    for rec in _iter_raw(path):
        if isinstance(rec, Metadata):
            out[rec.name] = dict(rec.metadata)
    return out


def recover(src: str | Path, dst: str | Path, compression: str = "zstd") -> int:
    """Rewrite a (possibly torn) MCAP file as a complete, indexed one; returns #messages."""
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    n = 0
    Path(dst).parent.mkdir(parents=True, exist_ok=True)
    with open(dst, "wb") as f:
        w = Writer(f, compression=_COMPRESSION[compression])
        w.start(library="rpbc_dist.logs.writer.recover")
        for rec in _iter_raw(src):
            if isinstance(rec, Schema):
                schema_ids[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
            elif isinstance(rec, Channel):
                channel_ids[rec.id] = w.register_channel(
                    rec.topic,
                    rec.message_encoding,
                    schema_ids.get(rec.schema_id, 0),
                    dict(rec.metadata),
                )
            elif isinstance(rec, Metadata):
                w.add_metadata(rec.name, dict(rec.metadata))
            elif isinstance(rec, Message) and rec.channel_id in channel_ids:
                w.add_message(
                    channel_ids[rec.channel_id],
                    rec.log_time,
                    rec.data,
                    rec.publish_time,
                    rec.sequence,
                )
                n += 1
        w.finish()
    return n
