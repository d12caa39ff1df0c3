"""MCAP file tools: ``rpbc-dist info | recover | merge | play``.

All of them read files with one sequential scanner (:class:`McapScan`) that, like the stream
reader of :mod:`rpbc_dist.logs.writer`, works on *torn* files (a process killed while writing): it
returns every complete, CRC-valid chunk, stops at the first truncated record and reports what
it could not read — the byte offset of the end of the last complete chunk, the bytes after it and
the log-time range declared by an incomplete chunk's header.  It also stops at the ``DataEnd``
record, so the summary section (which repeats schemas and channels) is never read as data.

``info FILE|RUN_DIR``
    per file: finished or torn (indexed-reader summary present?), size, chunks, metadata (long
    values abbreviated), per topic: messages, rate over the topic's own time range, first/last
    log time and the clock the topic's log times are on (see *Clocks*).
``recover FILE -o OUT``
    rewrites every complete chunk as a finished, indexed file.  Exit status 3 when something was
    lost (no valid footer/summary, trailing bytes dropped, corrupt chunks skipped), 0 when
    nothing was (a finished file is re-written completely and the message count is checked
    against its summary statistics).
``merge RUN_DIR|FILE... -o ALL.mcap``
    one file on one timeline: each source's topics are kept but prefixed with the source's
    process name (metadata ``run.process``, else ``router``, else the file stem):
    ``/agent/tick`` of ``agent-0.mcap`` becomes ``/agent-0/agent/tick``.  Schemas and channels
    are remapped per source (identical schemas are shared), metadata records are copied with the
    name prefixed (``agent-0/scenario``) and a ``merge`` record lists the sources.  Messages are
    written exactly once in (log time, source, file order) order — a stable k-way heap merge over
    the sources, each source read chunk by chunk in order of the chunks' first log time, so only
    chunks whose time ranges overlap are in memory at once.
``play RUN_DIR|FILE... --rate R``
    republishes the logged JSON payloads on Zenoh keys ``<prefix>/<process>/<topic>`` with the
    logged timing scaled by 1/R (like ``rosbag play``).

Clocks.  The processes of a run log on different clocks (measured on real run folders):
agents log ``/agent/*`` and ``/net/*`` on their *run clock* (ns since the start command, plus
``clock_offset_s``) but ``/events`` and ``/loop/summary`` on the host monotonic clock; the netem
logs on its own clock (ns since it started; ``t0_monotonic_ns`` in its ``netem`` metadata); the
launcher on the host monotonic clock and the router on Unix time.  ``--clock log`` (merge
default) keeps log times as written; ``--clock host`` (play default) maps every topic onto the
host monotonic clock when the metadata allows it (agent: ``t0_monotonic_ns`` of its ``started``
event; netem: its metadata; router: Unix → monotonic through the netem's ``t0_unix_ns`` /
``t0_monotonic_ns`` pair), which is only meaningful for processes on one host.
"""

from __future__ import annotations

import argparse
import heapq
import io
import json
import math
import os
import re
import signal
import struct
import subprocess
import sys
import time
import zlib
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

from mcap.data_stream import ReadDataStream
from mcap.records import Attachment, Channel, Header, Metadata, Schema
from mcap.writer import CompressionType, Writer

__all__ = [
    "EXIT_INVALID",
    "EXIT_LOST",
    "FileSurvey",
    "McapScan",
    "MergeReport",
    "Msg",
    "NotMcapError",
    "RecoverReport",
    "ScanReport",
    "add_commands",
    "file_info",
    "file_metadata",
    "iter_json",
    "merge_files",
    "play",
    "process_name",
    "recover_file",
    "source_files",
    "survey",
]

MAGIC = b"\x89MCAP0\r\n"
EXIT_INVALID = 2
EXIT_LOST = 3

OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL = 0x01, 0x02, 0x03, 0x04
OP_MESSAGE, OP_CHUNK, OP_ATTACHMENT, OP_METADATA, OP_DATA_END = 0x05, 0x06, 0x09, 0x0C, 0x0F
_OPNAMES = {0x01: "Header", 0x02: "Footer", 0x03: "Schema", 0x04: "Channel", 0x05: "Message",
            0x06: "Chunk", 0x07: "MessageIndex", 0x08: "ChunkIndex", 0x09: "Attachment",
            0x0A: "AttachmentIndex", 0x0B: "Statistics", 0x0C: "Metadata",
            0x0D: "MetadataIndex", 0x0E: "SummaryOffset", 0x0F: "DataEnd"}
_HDR = struct.Struct("<BQ")
_MSG = struct.Struct("<HIQQ")
_CHUNK_HEAD = struct.Struct("<QQQI")


class NotMcapError(ValueError):
    """The file does not start with the MCAP magic."""


class Msg(NamedTuple):
    """A message record, as read by :class:`McapScan`."""

    channel_id: int
    sequence: int
    log_time: int
    publish_time: int
    data: bytes


# ============================================================================================
# Scanner


@dataclass
class ScanReport:
    """What a scan of one file found (filled in while :meth:`McapScan.records` runs)."""

    path: Path
    size: int = 0
    header: Header | None = None
    chunks: int = 0
    #: offset just after the last complete, valid chunk (0: none)
    last_chunk_end: int = 0
    #: offset just after the last complete record that was read
    valid_end: int = 0
    #: offset of the DataEnd record (None: not reached — the file is torn)
    data_end: int | None = None
    #: why the scan stopped before a DataEnd record, or None
    torn: str | None = None
    #: chunks whose framing was intact but whose content was not (bad CRC / compression)
    corrupt_chunks: list[tuple[int, str]] = field(default_factory=list)
    #: (message_start_time, message_end_time) declared by a truncated chunk's header
    lost_time_range: tuple[int, int] | None = None
    #: valid chunk spans (offset, end offset), indexed by chunk number
    chunk_spans: list[tuple[int, int]] = field(default_factory=list)

    @property
    def complete(self) -> bool:
        """The data section was read to its DataEnd record, with no corrupt chunk."""
        return self.data_end is not None and not self.corrupt_chunks

    @property
    def bytes_after_last_chunk(self) -> int:
        """Bytes of the file after the last complete chunk (for a torn file: what was lost)."""
        return max(0, self.size - self.last_chunk_end) if self.chunks else max(0, self.size)


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    if compression == "":
        return data
    raise ValueError(f"unsupported chunk compression {compression!r}")


def _chunk_header(payload: bytes) -> tuple[int, int, int, int, str, int]:
    """(start, end, uncompressed size, crc, compression, offset of the records length)."""
    start, end, usize, crc = _CHUNK_HEAD.unpack_from(payload, 0)
    (clen,) = struct.unpack_from("<I", payload, 28)
    compression = payload[32 : 32 + clen].decode()
    return start, end, usize, crc, compression, 32 + clen


def _read(cls: Any, body: bytes) -> Any:
    return cls.read(ReadDataStream(io.BytesIO(body)))


class McapScan:
    """Sequential reader of one MCAP file, robust to a torn tail.

    :meth:`records` yields ``(group, record)`` in file order, where ``record`` is a
    :class:`~mcap.records.Schema`, :class:`~mcap.records.Channel`, :class:`Msg`,
    :class:`~mcap.records.Metadata` or :class:`~mcap.records.Attachment`, and ``group`` is the
    chunk number for records inside a chunk (``0, 1, …`` in file order) or ``-1`` for top-level
    records.  ``topics`` restricts the messages yielded (schemas/channels always are) without
    copying the payloads of the others.  With ``chunks=False`` chunks are skipped unread (only
    top-level records — metadata, attachments — are yielded; fast on big files).
    :attr:`report` says what was read and what was not.

    Raises:
        NotMcapError: the file does not start with the MCAP magic (a file shorter than the magic
            that matches it is a torn, empty MCAP file).
    """

    def __init__(self, path: str | Path, topics: Iterable[str] | None = None,
                 chunks: bool = True) -> None:
        self.path = Path(path)
        self.topics = None if topics is None else set(topics)
        self.chunks = chunks
        self.report = ScanReport(self.path)
        self._wanted: set[int] = set()

    def _want(self, ch: Channel) -> None:
        if self.topics is None or ch.topic in self.topics:
            self._wanted.add(ch.id)

    def _chunk_records(self, payload: bytes) -> list[Any]:
        start, end, usize, crc, compression, off = _chunk_header(payload)
        (rlen,) = struct.unpack_from("<Q", payload, off)
        comp = payload[off + 8 : off + 8 + rlen]
        if len(comp) != rlen:
            raise ValueError("chunk records shorter than declared")
        data = _decompress(compression, comp, usize)
        if len(data) != usize:
            raise ValueError(f"chunk decompressed to {len(data)} bytes, expected {usize}")
        if crc and zlib.crc32(data) != crc:
            raise ValueError("chunk CRC mismatch")
        return self._inner(data)

    def _inner(self, data: bytes) -> list[Any]:
        out: list[Any] = []
        wanted = self._wanted
        pos, n = 0, len(data)
        unpack_hdr, unpack_msg = _HDR.unpack_from, _MSG.unpack_from
        while pos < n:
            if pos + 9 > n:
                raise ValueError("chunk ends inside a record header")
            op, length = unpack_hdr(data, pos)
            body = pos + 9
            pos = body + length
            if pos > n:
                raise ValueError("chunk record longer than the chunk")
            if op == OP_MESSAGE:
                cid, seq, t_log, t_pub = unpack_msg(data, body)
                if cid in wanted:
                    out.append(Msg(cid, seq, t_log, t_pub, data[body + 22 : pos]))
            elif op == OP_CHANNEL:
                ch = _read(Channel, data[body:pos])
                self._want(ch)
                out.append(ch)
            elif op == OP_SCHEMA:
                out.append(_read(Schema, data[body:pos]))
        return out

    def records(self) -> Iterator[tuple[int, Any]]:
        """Yield ``(group, record)`` in file order; see the class docstring."""
        rep = self.report
        rep.size = size = os.path.getsize(self.path)
        with open(self.path, "rb") as f:
            head = f.read(8)
            if head != MAGIC:
                if MAGIC.startswith(head):
                    rep.torn = f"file is {len(head)} bytes long, truncated inside the magic"
                    rep.valid_end = len(head)
                    return
                raise NotMcapError(f"{self.path}: not an MCAP file (bad magic)")
            pos = rep.valid_end = 8
            while True:
                hdr = f.read(9)
                if not hdr:
                    rep.torn = f"file ends at byte {pos} without a DataEnd record"
                    return
                if len(hdr) < 9:
                    rep.torn = f"truncated record header at byte {pos}"
                    return
                op, length = _HDR.unpack(hdr)
                end = pos + 9 + length
                name = _OPNAMES.get(op, f"opcode 0x{op:02x}")
                if end > size:
                    rep.torn = (f"{name} record at byte {pos} truncated "
                                f"({size - pos - 9} of {length} bytes present)")
                    if op == OP_CHUNK:
                        part = f.read(min(length, 28))
                        if len(part) >= 16:
                            rep.lost_time_range = struct.unpack_from("<QQ", part, 0)
                    return
                if op == OP_CHUNK and not self.chunks:
                    f.seek(length, 1)
                    rep.chunks += 1
                    rep.chunk_spans.append((pos, end))
                    rep.last_chunk_end = rep.valid_end = pos = end
                    continue
                payload = f.read(length)
                if op == OP_CHUNK:
                    try:
                        inner = self._chunk_records(payload)
                    except Exception as exc:
                        rep.corrupt_chunks.append((pos, str(exc)))
                        rep.valid_end = pos = end
                        continue
                    group = rep.chunks
                    rep.chunks += 1
                    rep.chunk_spans.append((pos, end))
                    rep.last_chunk_end = end
                    for rec in inner:
                        yield group, rec
                elif op == OP_MESSAGE:
                    cid, seq, t_log, t_pub = _MSG.unpack_from(payload, 0)
                    if cid in self._wanted:
                        yield -1, Msg(cid, seq, t_log, t_pub, payload[22:])
                elif op == OP_CHANNEL:
                    ch = _read(Channel, payload)
                    self._want(ch)
                    yield -1, ch
                elif op == OP_SCHEMA:
                    yield -1, _read(Schema, payload)
                elif op == OP_METADATA:
                    yield -1, _read(Metadata, payload)
                elif op == OP_ATTACHMENT:
                    yield -1, _read(Attachment, payload)
                elif op == OP_HEADER:
                    rep.header = _read(Header, payload)
                elif op in (OP_DATA_END, OP_FOOTER):
                    rep.data_end = pos
                    rep.valid_end = end
                    return
                rep.valid_end = pos = end

    def load_chunk(self, f: Any, group: int) -> list[Any]:
        """Re-read chunk ``group`` (after a complete :meth:`records` pass) from open file ``f``."""
        start, end = self.report.chunk_spans[group]
        f.seek(start + 9)
        return self._chunk_records(f.read(end - start - 9))


def has_summary(path: str | Path) -> bool:
    """Whether the indexed reader finds a summary (the file was finished properly)."""
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as f:
            return make_reader(f).get_summary() is not None
    except Exception:
        return False


def summary_message_count(path: str | Path) -> int | None:
    """Message count of the file's summary statistics (``None`` without a summary)."""
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as f:
            s = make_reader(f).get_summary()
    except Exception:
        return None
    if s is None or s.statistics is None:
        return None
    return int(s.statistics.message_count)


def file_metadata(path: str | Path) -> dict[str, dict[str, str]]:
    """The metadata records of a file (torn ones too), without decompressing any chunk —
    unlike :func:`rpbc_dist.logs.writer.read_metadata`, which reads the whole file."""
    out: dict[str, dict[str, str]] = {}
    for _g, rec in McapScan(path, (), chunks=False).records():
        if isinstance(rec, Metadata):
            out[rec.name] = dict(rec.metadata)
    return out


def iter_json(
    path: str | Path, topics: Iterable[str] | None = None
) -> Iterator[tuple[str, int, int, int, Any]]:
    """Like :func:`rpbc_dist.logs.writer.read_records` (same tuples, same torn-file behaviour up to
    the first damaged chunk), but skips the messages of other topics without decoding them."""
    scan = McapScan(path, topics)
    channels: dict[int, Channel] = {}
    loads = json.loads
    for _g, rec in scan.records():
        if type(rec) is Msg:
            ch = channels.get(rec.channel_id)
            if ch is None or ch.message_encoding != "json":
                continue
            try:
                obj = loads(rec.data)
            except ValueError:
                continue
            yield ch.topic, rec.log_time, rec.publish_time, rec.sequence, obj
        elif isinstance(rec, Channel):
            channels[rec.id] = rec


# ============================================================================================
# Survey (pass 1 of info / merge / play)


@dataclass
class ChannelStats:
    count: int = 0
    first: int | None = None
    last: int | None = None


@dataclass
class FileSurvey:
    """Everything but the messages of one file, plus per-channel and per-chunk statistics."""

    path: Path
    report: ScanReport
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: list[Metadata] = field(default_factory=list)
    attachments: list[Attachment] = field(default_factory=list)
    stats: dict[int, ChannelStats] = field(default_factory=dict)
    #: per chunk number: {channel id: min log time}
    chunk_min: list[dict[int, int]] = field(default_factory=list)
    #: top-level (unchunked) messages: (ordinal, index, Msg), kept in memory
    loose: list[Msg] = field(default_factory=list)
    #: host-monotonic time of the agent's start command (its ``started`` event), if logged
    t0_monotonic_ns: int | None = None
    summary: bool = False
    summary_count: int | None = None

    @property
    def message_count(self) -> int:
        return sum(s.count for s in self.stats.values())

    def meta(self, name: str) -> dict[str, str]:
        for m in self.metadata:
            if m.name == name:
                return dict(m.metadata)
        return {}


def survey(path: str | Path) -> FileSurvey:
    """Read one file once (torn or not) and collect its structure and statistics."""
    path = Path(path)
    scan = McapScan(path)
    sv = FileSurvey(path, scan.report)
    ev_channels: set[int] = set()
    for group, rec in scan.records():
        while group >= len(sv.chunk_min):
            sv.chunk_min.append({})
        if type(rec) is Msg:
            st = sv.stats.get(rec.channel_id)
            if st is None:
                st = sv.stats[rec.channel_id] = ChannelStats()
            t = rec.log_time
            st.count += 1
            if st.first is None or t < st.first:
                st.first = t
            if st.last is None or t > st.last:
                st.last = t
            if group >= 0:
                cm = sv.chunk_min[group]
                if t < cm.get(rec.channel_id, t + 1):
                    cm[rec.channel_id] = t
            else:
                sv.loose.append(rec)
            if rec.channel_id in ev_channels and sv.t0_monotonic_ns is None:
                try:
                    obj = json.loads(rec.data)
                    if isinstance(obj, dict) and obj.get("event") == "started":
                        sv.t0_monotonic_ns = int(obj["t0_monotonic_ns"])
                except (ValueError, KeyError, TypeError):
                    pass
            continue
        if isinstance(rec, Channel):
            sv.channels[rec.id] = rec
            if rec.topic == "/events":
                ev_channels.add(rec.id)
        elif isinstance(rec, Schema):
            sv.schemas[rec.id] = rec
        elif isinstance(rec, Metadata):
            sv.metadata.append(rec)
        elif isinstance(rec, Attachment):
            sv.attachments.append(rec)
    while len(sv.chunk_min) < scan.report.chunks:
        sv.chunk_min.append({})
    sv.summary_count = summary_message_count(path)
    sv.summary = sv.summary_count is not None or has_summary(path)
    return sv


def process_name(sv: FileSurvey) -> str:
    """The name of the process that wrote the file (metadata ``run.process``, else
    ``router`` for a router log, else the file stem)."""
    proc = sv.meta("run").get("process")
    if proc:
        return proc
    if sv.meta("router"):
        return "router"
    return sv.path.stem


# ---- clocks ---------------------------------------------------------------------------------

CLOCK_LOG, CLOCK_HOST = "log", "host"


def _unix_to_mono(surveys: Sequence[FileSurvey]) -> int | None:
    """Offset ns such that host monotonic = unix + offset, from a netem log's metadata."""
    for sv in surveys:
        m = sv.meta("netem")
        try:
            return int(m["t0_monotonic_ns"]) - int(m["t0_unix_ns"])
        except (KeyError, ValueError):
            continue
    return None


def clock_offsets(
    surveys: Sequence[FileSurvey],
) -> tuple[list[dict[int, int]], list[dict[int, str | None]]]:
    """Per file and channel: (offset ns to add to log times to get host monotonic time, and a
    label of the clock the channel is on: ``run`` (agent run clock), ``host`` (host monotonic),
    ``netem``, ``unix``).  Unknown clocks get offset 0 and label ``None`` (``"unix?"``: a router
    log without a netem log to relate Unix time to the host clock)."""
    u2m = _unix_to_mono(surveys)
    offsets: list[dict[int, int]] = []
    labels: list[dict[int, str | None]] = []
    for sv in surveys:
        off: dict[int, int] = {}
        lab: dict[int, str | None] = {}
        proc = process_name(sv)
        netem = sv.meta("netem")
        for cid in sv.channels:
            o, label = 0, None
            if "t0_monotonic_ns" in netem:
                o, label = int(netem["t0_monotonic_ns"]), "netem"
            elif proc.startswith("agent-") and sv.t0_monotonic_ns is not None:
                try:
                    run_off = int(round(float(sv.meta("run").get("clock_offset_s", "0")) * 1e9))
                except ValueError:
                    run_off = 0
                t0 = sv.t0_monotonic_ns
                first = sv.stats.get(cid, ChannelStats()).first
                if first is not None and abs(first - t0) < abs(first - run_off):
                    o, label = 0, "host"
                else:
                    o, label = t0 - run_off, "run"
            elif proc == "launcher":
                o, label = 0, "host"
            elif sv.meta("router"):
                if u2m is not None:
                    o, label = u2m, "unix"
                else:
                    label = "unix?"
            off[cid] = o
            lab[cid] = label
        offsets.append(off)
        labels.append(lab)
    return offsets, labels


# ============================================================================================
# info


def _abbrev(value: str, width: int = 60) -> str:
    value = value.replace("\n", " ")
    if len(value) <= width:
        return value
    return f"<{len(value)} chars> {value[: width - 20]}…"


def _fmt_t(ns: int | None) -> str:
    return "-" if ns is None else f"{ns * 1e-9:.6f}"


def file_info(sv: FileSurvey, label: dict[int, str | None] | None = None) -> dict[str, Any]:
    """A JSON-able description of one surveyed file (what ``rpbc-dist info --json`` prints)."""
    rep = sv.report
    topics = []
    for cid, ch in sorted(sv.channels.items()):
        st = sv.stats.get(cid, ChannelStats())
        span = (st.last - st.first) * 1e-9 if st.count > 1 else 0.0  # type: ignore[operator]
        sch = sv.schemas.get(ch.schema_id)
        topics.append({
            "topic": ch.topic,
            "channel_id": cid,
            "messages": st.count,
            "rate_hz": (st.count - 1) / span if span > 0 else None,
            "first_s": None if st.first is None else st.first * 1e-9,
            "last_s": None if st.last is None else st.last * 1e-9,
            "message_encoding": ch.message_encoding,
            "schema": None if sch is None else {"name": sch.name, "encoding": sch.encoding},
            "clock": (label or {}).get(cid),
        })
    firsts = [s.first for s in sv.stats.values() if s.first is not None]
    lasts = [s.last for s in sv.stats.values() if s.last is not None]
    return {
        "file": str(sv.path),
        "size": rep.size,
        "finished": sv.summary,
        "data_complete": rep.complete,
        "torn": rep.torn,
        "corrupt_chunks": [{"offset": o, "error": e} for o, e in rep.corrupt_chunks],
        "bytes_after_last_chunk": rep.bytes_after_last_chunk if not rep.complete else 0,
        "lost_time_range_s": (None if rep.lost_time_range is None
                              else [t * 1e-9 for t in rep.lost_time_range]),
        "library": rep.header.library if rep.header else None,
        "profile": rep.header.profile if rep.header else None,
        "chunks": rep.chunks,
        "messages": sv.message_count,
        "summary_messages": sv.summary_count,
        "first_s": min(firsts) * 1e-9 if firsts else None,
        "last_s": max(lasts) * 1e-9 if lasts else None,
        "topics": topics,
        "metadata": {m.name: dict(m.metadata) for m in sv.metadata},
        "attachments": [a.name for a in sv.attachments],
    }


def _print_info(info: dict[str, Any], out: Any = None) -> None:
    out = sys.stdout if out is None else out
    p = lambda *a: print(*a, file=out)  # noqa: E731
    size = info["size"]
    if info["finished"]:
        state = "finished (summary present)"
    else:
        state = "TORN: no valid summary/footer"
        if info["torn"]:
            state += f" — {info['torn']}"
        if not info["data_complete"] or info["torn"]:
            state += f"; {info['bytes_after_last_chunk']} bytes after the last complete chunk"
        if info["lost_time_range_s"]:
            a, b = info["lost_time_range_s"]
            state += f"; an incomplete chunk held messages logged {a:.6f}…{b:.6f} s"
    if info["corrupt_chunks"]:
        state += f"; {len(info['corrupt_chunks'])} corrupt chunk(s) skipped"
    p(f"{info['file']}: {size} bytes, {state}")
    p(f"  library {info['library']!r}, {info['chunks']} chunks, {info['messages']} messages"
      + (f" (summary says {info['summary_messages']})"
         if info["summary_messages"] not in (None, info["messages"]) else "")
      + f", log time {_fmt_s(info['first_s'])} … {_fmt_s(info['last_s'])} s")
    if info["topics"]:
        w = max(12, *(len(t["topic"]) for t in info["topics"]))
        p(f"  {'topic':<{w}} {'messages':>9} {'rate/s':>9} {'first [s]':>14} {'last [s]':>14}"
          f"  clock  schema")
        for t in info["topics"]:
            rate = "-" if t["rate_hz"] is None else f"{t['rate_hz']:.1f}"
            sch = t["schema"]["name"] if t["schema"] else "-"
            p(f"  {t['topic']:<{w}} {t['messages']:>9} {rate:>9} {_fmt_s(t['first_s']):>14}"
              f" {_fmt_s(t['last_s']):>14}  {t['clock'] or '-':<5}  {sch}")
    if info["metadata"]:
        p("  metadata:")
        for name, kv in info["metadata"].items():
            items = ", ".join(f"{k}={_abbrev(v)}" for k, v in kv.items())
            p(f"    {name}: {items}")
    if info["attachments"]:
        p(f"  attachments: {', '.join(info['attachments'])}")


def _fmt_s(s: float | None) -> str:
    return "-" if s is None else f"{s:.6f}"


def source_files(inputs: Sequence[str | Path], exclude: Path | None = None) -> list[Path]:
    """Expand run folders to their ``*.mcap`` files (sorted); keep files as given."""
    out: list[Path] = []
    for item in inputs:
        p = Path(item)
        if p.is_dir():
            out.extend(sorted(p.glob("*.mcap")))
        else:
            out.append(p)
    if exclude is not None:
        ex = exclude.resolve()
        out = [p for p in out if not (p.exists() and p.resolve() == ex)]
    return out


def cmd_info(args: argparse.Namespace) -> int:
    files = source_files(args.inputs)
    if not files:
        print(f"rpbc-dist info: no MCAP files in {' '.join(args.inputs)}", file=sys.stderr)
        return EXIT_INVALID
    surveys: list[FileSurvey] = []
    bad = 0
    for f in files:
        try:
            surveys.append(survey(f))
        except (OSError, NotMcapError) as exc:
            print(f"rpbc-dist info: {exc}", file=sys.stderr)
            bad += 1
    _, labels = clock_offsets(surveys)
    infos = [file_info(sv, lab) for sv, lab in zip(surveys, labels, strict=True)]
    if args.json:
        print(json.dumps(infos if len(infos) != 1 else infos[0], indent=2))
    else:
        for i, info in enumerate(infos):
            if i:
                print()
            _print_info(info)
    return EXIT_INVALID if bad else 0


# ============================================================================================
# recover


@dataclass
class RecoverReport:
    src: Path
    dst: Path
    messages: int = 0
    topics: dict[str, int] = field(default_factory=dict)
    metadata: int = 0
    scan: ScanReport | None = None
    finished: bool = False
    summary_messages: int | None = None

    @property
    def lost(self) -> bool:
        """Something was not salvaged (torn file, corrupt chunk, count mismatch)."""
        s = self.scan
        if s is None or not s.complete or not self.finished:
            return True
        return self.summary_messages is not None and self.summary_messages != self.messages


def recover_file(src: str | Path, dst: str | Path, compression: str = "zstd") -> RecoverReport:
    """Rewrite every complete chunk of ``src`` (torn or not) into a finished, indexed ``dst``.

    Same idea as :func:`rpbc_dist.logs.writer.recover`, but stops at the ``DataEnd`` record (so a
    finished file's summary section does not duplicate its schemas and channels), skips a
    corrupt chunk whose framing is intact instead of stopping there, copies attachments and
    reports what was kept and lost.

    Raises:
        NotMcapError: ``src`` is not an MCAP file.
    """
    src, dst = Path(src), Path(dst)
    if dst.exists() and src.resolve() == dst.resolve():
        raise ValueError("recover: the output must differ from the input")
    rep = RecoverReport(src, dst)
    scan = McapScan(src)
    rep.scan = scan.report
    comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
            "none": CompressionType.NONE}[compression]
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_name(dst.name + ".part")
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    topic_of: dict[int, str] = {}
    try:
        with open(tmp, "wb") as f:
            w = Writer(f, compression=comp)
            records = scan.records()
            started = False
            for _g, rec in records:
                if not started:
                    hdr = scan.report.header
                    w.start(profile=hdr.profile if hdr else "",
                            library="rpbc_dist.logs.tools.recover")
                    started = True
                if type(rec) is Msg:
                    cid = channel_ids.get(rec.channel_id)
                    if cid is None:
                        continue
                    w.add_message(cid, rec.log_time, rec.data, rec.publish_time, rec.sequence)
                    rep.messages += 1
                    t = topic_of[rec.channel_id]
                    rep.topics[t] = rep.topics.get(t, 0) + 1
                elif isinstance(rec, Schema):
                    if rec.id not in schema_ids:
                        schema_ids[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
                elif isinstance(rec, Channel):
                    if rec.id not in channel_ids:
                        channel_ids[rec.id] = w.register_channel(
                            rec.topic, rec.message_encoding, schema_ids.get(rec.schema_id, 0),
                            dict(rec.metadata))
                        topic_of[rec.id] = rec.topic
                        rep.topics.setdefault(rec.topic, 0)
                elif isinstance(rec, Metadata):
                    w.add_metadata(rec.name, dict(rec.metadata))
                    rep.metadata += 1
                elif isinstance(rec, Attachment):
                    w.add_attachment(rec.create_time, rec.log_time, rec.name, rec.media_type,
                                     rec.data)
            if not started:
                w.start(library="rpbc_dist.logs.tools.recover")
            w.finish()
        os.replace(tmp, dst)
    finally:
        if tmp.exists():
            tmp.unlink()
    rep.summary_messages = summary_message_count(src)
    rep.finished = rep.summary_messages is not None or has_summary(src)
    return rep


def cmd_recover(args: argparse.Namespace) -> int:
    src = Path(args.file)
    if not src.is_file():
        print(f"rpbc-dist recover: {src}: no such file", file=sys.stderr)
        return EXIT_INVALID
    try:
        rep = recover_file(src, Path(args.output))
    except (NotMcapError, ValueError) as exc:
        print(f"rpbc-dist recover: {exc}", file=sys.stderr)
        return EXIT_INVALID
    s = rep.scan
    assert s is not None
    print(f"kept: {rep.messages} messages on {len(rep.topics)} topics, {rep.metadata} metadata "
          f"records, {s.chunks} complete chunks (data up to byte {s.last_chunk_end} "
          f"of {s.size})")
    for t, n in sorted(rep.topics.items()):
        print(f"  {t}: {n}")
    if rep.lost:
        why = []
        if not rep.finished:
            why.append("no valid summary/footer (the writer did not finish the file)")
        if s.torn:
            why.append(s.torn)
        if s.data_end is None or s.corrupt_chunks:
            why.append(f"{s.bytes_after_last_chunk} bytes after the last complete chunk "
                       "dropped")
        if s.lost_time_range:
            a, b = s.lost_time_range
            why.append(f"an incomplete chunk held messages logged {a * 1e-9:.6f}…"
                       f"{b * 1e-9:.6f} s")
        for off, err in s.corrupt_chunks:
            why.append(f"corrupt chunk at byte {off} skipped ({err})")
        if rep.summary_messages is not None and rep.summary_messages != rep.messages:
            why.append(f"summary counts {rep.summary_messages} messages, "
                       f"{rep.messages} salvaged")
        print("lost: " + "; ".join(why))
        print(f"wrote {rep.dst}")
        return EXIT_LOST
    print(f"lost: nothing (the file was finished; re-written completely to {rep.dst})")
    return 0


# ============================================================================================
# merge


@dataclass
class MergeReport:
    out: Path
    sources: list[Path] = field(default_factory=list)
    prefixes: list[str] = field(default_factory=list)
    messages_in: list[int] = field(default_factory=list)
    messages_out: int = 0
    torn: list[Path] = field(default_factory=list)
    clock: str = CLOCK_LOG
    unknown_clock: list[str] = field(default_factory=list)


def _prefixes(surveys: Sequence[FileSurvey]) -> list[str]:
    out: list[str] = []
    seen: dict[str, int] = {}
    for sv in surveys:
        name = re.sub(r"[^A-Za-z0-9_.-]+", "_", process_name(sv)) or "src"
        n = seen.get(name, 0)
        seen[name] = n + 1
        out.append(name if n == 0 else f"{name}-{n + 1}")
    return out


def _sorted_source(
    idx: int,
    sv: FileSurvey,
    offsets: dict[int, int],
    wanted: set[int] | None = None,
) -> Iterator[tuple[int, int, int, int, Msg]]:
    """Messages of one source in (mapped log time, file order): ``(t, idx, group, k, msg)``.

    Chunks are loaded in order of their earliest (mapped) message time, so at any moment only
    the chunks overlapping the current time are held in memory.
    """
    ok = (lambda c: True) if wanted is None else wanted.__contains__
    order: list[tuple[int, int]] = []
    for g, cm in enumerate(sv.chunk_min):
        ts = [t + offsets.get(c, 0) for c, t in cm.items() if ok(c)]
        if ts:
            order.append((min(ts), g))
    order.sort()
    heap: list[tuple[int, int, int, int, Msg]] = []
    # top-level messages: in memory; they sort after every chunk message of the same time
    # (group = chunk count + 1), in file order among themselves
    loose_group = len(sv.chunk_min) + 1
    for k, m in enumerate(sv.loose):
        if ok(m.channel_id):
            heap.append((m.log_time + offsets.get(m.channel_id, 0), idx, loose_group, k, m))
    heapq.heapify(heap)
    scan = McapScan(sv.path, topics=())  # channel records inside chunks add nothing
    scan.report.chunk_spans = sv.report.chunk_spans
    scan._wanted = set(sv.channels) if wanted is None else set(wanted)
    ci = 0
    with open(sv.path, "rb") as f:
        while True:
            while ci < len(order) and (not heap or order[ci][0] <= heap[0][0]):
                g = order[ci][1]
                ci += 1
                k = 0
                for rec in scan.load_chunk(f, g):
                    if type(rec) is Msg:
                        heapq.heappush(
                            heap, (rec.log_time + offsets.get(rec.channel_id, 0), idx, g, k, rec))
                        k += 1
            if not heap:
                return
            yield heapq.heappop(heap)


def merged_messages(
    surveys: Sequence[FileSurvey],
    offsets: Sequence[dict[int, int]],
    wanted: Sequence[set[int] | None] | None = None,
) -> Iterator[tuple[int, int, int, int, Msg]]:
    """All sources' messages in (time, source, file order) order: ``(t, source, group, k, msg)``."""
    gens = [
        _sorted_source(i, sv, offsets[i], None if wanted is None else wanted[i])
        for i, sv in enumerate(surveys)
    ]
    return heapq.merge(*gens)


def _open_sources(inputs, clock: str, exclude: Path | None = None):
    """(files, surveys, prefixes, clock offsets, clock labels) of the MCAP inputs."""
    files = source_files(inputs, exclude=exclude)
    if not files:
        raise FileNotFoundError(f"no MCAP files in {', '.join(map(str, inputs))}")
    surveys = [survey(f) for f in files]
    prefixes = _prefixes(surveys)
    if clock == CLOCK_HOST:
        offsets, labels = clock_offsets(surveys)
    else:
        offsets, labels = [{} for _ in surveys], [{} for _ in surveys]
    return files, surveys, prefixes, offsets, labels


def merge_files(
    inputs: Sequence[str | Path], out: str | Path, clock: str = CLOCK_LOG
) -> MergeReport:
    """Merge MCAP files (or run folders) into one file; see the module docstring."""
    out = Path(out)
    files, surveys, prefixes, offsets, labels = _open_sources(inputs, clock, exclude=out)
    rep = MergeReport(out, files, prefixes, [sv.message_count for sv in surveys], clock=clock)
    rep.torn = [sv.path for sv in surveys if not sv.summary]
    if clock == CLOCK_HOST:
        rep.unknown_clock = sorted({f"{prefixes[i]}:{sv.channels[c].topic}"
                                    for i, sv in enumerate(surveys)
                                    for c, lab in labels[i].items()
                                    if lab is None or lab.endswith("?")})
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".part")
    try:
        with open(tmp, "wb") as f:
            w = Writer(f, chunk_size=1 << 20, compression=CompressionType.ZSTD)
            w.start(library="rpbc_dist.logs.tools.merge")
            w.add_metadata("merge", {
                "sources": ",".join(p.name for p in files),
                "prefixes": ",".join(prefixes),
                "topics": "each source topic T is written as /<process>/T (T without its "
                          "leading slash); process = source metadata run.process",
                "metadata": "each source metadata record N is written as <process>/N",
                "clock": clock,
                "order": "log time, then source (order above), then file order",
            })
            schema_cache: dict[tuple[str, str, bytes], int] = {}
            chan: dict[tuple[int, int], int] = {}
            for i, sv in enumerate(surveys):
                pre = prefixes[i]
                for m in sv.metadata:
                    w.add_metadata(f"{pre}/{m.name}", dict(m.metadata))
                for a in sv.attachments:
                    w.add_attachment(a.create_time, a.log_time, f"{pre}/{a.name}", a.media_type,
                                     a.data)
                for cid, ch in sorted(sv.channels.items()):
                    sid = 0
                    sch = sv.schemas.get(ch.schema_id)
                    if sch is not None:
                        key = (sch.name, sch.encoding, bytes(sch.data))
                        sid = schema_cache.get(key, 0)
                        if not sid:
                            sid = schema_cache[key] = w.register_schema(*key)
                    meta = {**dict(ch.metadata), "source_file": sv.path.name,
                            "source_topic": ch.topic}
                    if clock == CLOCK_HOST:
                        meta["clock"] = labels[i].get(cid) or "unknown"
                    chan[(i, cid)] = w.register_channel(
                        f"/{pre}/{ch.topic.lstrip('/')}", ch.message_encoding, sid, meta)
            n = 0
            for t, i, _g, _k, m in merged_messages(surveys, offsets):
                w.add_message(chan[(i, m.channel_id)], max(0, t), m.data, m.publish_time,
                              m.sequence)
                n += 1
            w.finish()
        os.replace(tmp, out)
    finally:
        if tmp.exists():
            tmp.unlink()
    rep.messages_out = n
    return rep


def cmd_merge(args: argparse.Namespace) -> int:
    try:
        rep = merge_files(args.inputs, Path(args.output), clock=args.clock)
    except (FileNotFoundError, NotMcapError) as exc:
        print(f"rpbc-dist merge: {exc}", file=sys.stderr)
        return EXIT_INVALID
    for p, pre, n in zip(rep.sources, rep.prefixes, rep.messages_in, strict=True):
        torn = " (torn: complete chunks only)" if p in rep.torn else ""
        print(f"  {p.name}: {n} messages -> topics /{pre}/…{torn}")
    print(f"merged {rep.messages_out} messages from {len(rep.sources)} files into {rep.out} "
          f"(topics prefixed with the source process name; metadata names prefixed "
          f"'<process>/'; clock: {rep.clock})")
    if rep.unknown_clock:
        print(f"warning: clock unknown (kept as logged) for {', '.join(rep.unknown_clock)}",
              file=sys.stderr)
    return 0


# ============================================================================================
# play


def _start_router() -> tuple[subprocess.Popen[bytes], str]:
    """Start ``python -m rpbc_dist.cli router`` on a free loopback port; return (process, endpoint)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "rpbc_dist.cli", "router", "--listen", "tcp/127.0.0.1:0"],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
    )
    assert proc.stdout is not None
    line = proc.stdout.readline().decode().strip()
    if not line:
        proc.wait(5)
        raise RuntimeError("the Zenoh router did not start")
    return proc, line


def _stop_router(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(8)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


def _topic_matcher(patterns: Sequence[str] | None) -> Callable[[str, str], bool]:
    """Match a topic (``/agent/tick``) or a prefixed one (``/agent-0/agent/tick``); ``*`` and
    ``**`` globs are allowed (``*`` does not cross ``/``)."""
    if not patterns:
        return lambda topic, full: True
    regs = []
    for p in patterns:
        rx = re.escape(p).replace(r"\*\*", ".*").replace(r"\*", "[^/]*")
        regs.append(re.compile(rx + r"\Z"))
    return lambda topic, full: any(r.match(topic) or r.match(full) for r in regs)


def play_key(prefix: str, process: str, topic: str) -> str:
    """The Zenoh key of a replayed topic: ``<prefix>/<process>/<topic without leading '/'>``."""
    return "/".join(p for p in (prefix.strip("/"), process, topic.strip("/")) if p)


@dataclass
class PlayStats:
    published: int = 0
    loops: int = 0
    max_late_s: float = 0.0
    interrupted: bool = False
    #: ``<process>:<topic>`` not played because their clock could not be aligned (host clock)
    skipped: list[str] = field(default_factory=list)


def play(
    inputs: Sequence[str | Path],
    connect: str,
    *,
    rate: float = 1.0,
    topics: Sequence[str] | None = None,
    loop: bool = False,
    start_offset_s: float = 0.0,
    prefix: str = "rpbc/play",
    clock: str = CLOCK_HOST,
    progress: Callable[[str], None] | None = None,
    stop: Callable[[], bool] | None = None,
    settle_s: float = 0.2,
) -> PlayStats:
    """Republish logged messages on Zenoh with their logged timing scaled by ``1/rate``.

    ``stop()`` is polled between messages (and while waiting); ``progress(line)`` is called
    about twice a second.  Playback starts ``settle_s`` after the publishers are declared.
    Each sample carries the JSON payload as logged (encoding ``application/json``) and, as
    attachment, the original log time in ns (ASCII decimal).

    Raises:
        FileNotFoundError: no input files.
        ValueError: ``rate`` is not a positive number.
        rpbc_dist.runtime.session.SessionOpenError: the router at ``connect`` is not reachable.
    """
    from rpbc_dist.runtime.session import client_config, close_session, open_session

    if rate <= 0 or not math.isfinite(rate):
        raise ValueError("rate must be a positive number")
    files, surveys, prefixes, offsets, labels = _open_sources(inputs, clock)
    match = _topic_matcher(topics)
    stats = PlayStats()
    wanted: list[set[int] | None] = []
    for i, sv in enumerate(surveys):
        chosen = {c for c, ch in sv.channels.items()
                  if ch.message_encoding == "json"
                  and match(ch.topic, f"/{prefixes[i]}/{ch.topic.lstrip('/')}")}
        # a Unix-time log (router) with nothing to relate it to the host clock would start
        # decades after everything else: leave it out
        bad = {c for c in chosen if labels[i].get(c) == "unix?"}
        stats.skipped += [f"{prefixes[i]}:{sv.channels[c].topic}" for c in sorted(bad)]
        wanted.append(chosen - bad)
    firsts = [st.first + offsets[i].get(c, 0) for i, sv in enumerate(surveys)
              for c, st in sv.stats.items() if st.first is not None and c in (wanted[i] or ())]
    lasts = [st.last + offsets[i].get(c, 0) for i, sv in enumerate(surveys)
             for c, st in sv.stats.items() if st.last is not None and c in (wanted[i] or ())]
    if not firsts:
        return stats
    t_first = min(firsts) + int(start_offset_s * 1e9)
    total_s = max(0.0, (max(lasts) - t_first) * 1e-9)
    session = open_session(client_config(connect), deadline_s=10.0)
    try:
        import zenoh

        enc = zenoh.Encoding.APPLICATION_JSON
        pubs: dict[tuple[int, int], Any] = {}
        for i, sv in enumerate(surveys):
            for c in sorted(wanted[i] or ()):
                pubs[(i, c)] = session.declare_publisher(
                    play_key(prefix, prefixes[i], sv.channels[c].topic), encoding=enc)
        stopped = stop or (lambda: False)
        time.sleep(settle_s)  # let the router propagate subscriber interest to the new publishers
        while True:
            wall0 = time.perf_counter()
            next_report = wall0
            for t, i, _g, _k, m in merged_messages(surveys, offsets, wanted):
                if t < t_first:
                    continue
                due = wall0 + (t - t_first) * 1e-9 / rate
                while True:
                    if stopped():
                        stats.interrupted = True
                        return stats
                    rem = due - time.perf_counter()
                    if rem <= 0:
                        break
                    time.sleep(min(rem, 0.1))
                late = time.perf_counter() - due
                if late > stats.max_late_s:
                    stats.max_late_s = late
                pubs[(i, m.channel_id)].put(m.data, attachment=str(m.log_time).encode())
                stats.published += 1
                now = time.perf_counter()
                if progress is not None and now >= next_report:
                    next_report = now + 0.5
                    pos = (t - t_first) * 1e-9
                    progress(f"play: {pos + start_offset_s:9.3f} / {total_s + start_offset_s:.3f}"
                             f" s ({100 * pos / total_s if total_s else 100:5.1f} %), "
                             f"{stats.published} msgs, loop {stats.loops + 1}")
            stats.loops += 1
            if not loop:
                break
        for p in pubs.values():
            try:
                p.undeclare()
            except Exception:  # pragma: no cover - closing session
                pass
    finally:
        close_session(session, timeout_s=3.0)
    return stats


def cmd_play(args: argparse.Namespace) -> int:
    router = None
    stop_flag = {"stop": False}

    def _on_signal(_sig: int, _frame: Any) -> None:
        stop_flag["stop"] = True

    old_int = signal.signal(signal.SIGINT, _on_signal)
    old_term = signal.signal(signal.SIGTERM, _on_signal)
    tty = sys.stderr.isatty()

    def _progress(line: str) -> None:
        if args.quiet:
            return
        if tty:
            sys.stderr.write("\r" + line + "\x1b[K")
        else:
            sys.stderr.write(line + "\n")
        sys.stderr.flush()

    try:
        connect = args.connect
        if not connect:
            router, connect = _start_router()
            print(f"router listening on {connect}", flush=True)
        print(f"publishing on {args.prefix.strip('/')}/<process>/<topic> at rate {args.rate:g}",
              flush=True)
        stats = play(
            args.inputs, connect, rate=args.rate, topics=args.topics, loop=args.loop,
            start_offset_s=args.start_offset, prefix=args.prefix, clock=args.clock,
            progress=_progress, stop=lambda: stop_flag["stop"],
        )
    except (FileNotFoundError, NotMcapError, ValueError, RuntimeError) as exc:
        print(f"rpbc-dist play: {exc}", file=sys.stderr)
        return EXIT_INVALID
    finally:
        signal.signal(signal.SIGINT, old_int)
        signal.signal(signal.SIGTERM, old_term)
        if router is not None:
            _stop_router(router)
    if tty and not args.quiet:
        sys.stderr.write("\n")
    if stats.skipped:
        print(f"not played (clock unknown): {', '.join(stats.skipped)}", file=sys.stderr)
    what = "interrupted" if stats.interrupted else "done"
    print(f"{what}: {stats.published} messages published, {stats.loops} loop(s), "
          f"max lateness {stats.max_late_s * 1e3:.1f} ms")
    return 130 if stats.interrupted else 0


# ============================================================================================
# CLI


def add_commands(subparsers: Any) -> None:
    """Register ``info``, ``recover``, ``merge`` and ``play`` on an argparse subparsers object."""
    i = subparsers.add_parser("info", help="topics, counts, rates, time ranges and metadata of "
                              "MCAP files (torn ones too)")
    i.add_argument("inputs", nargs="+", metavar="FILE|RUN_DIR")
    i.add_argument("--json", action="store_true", help="machine-readable output")
    i.set_defaults(func=cmd_info)

    r = subparsers.add_parser("recover", help="salvage every complete chunk of a torn MCAP file "
                              "(exit 3 if something was lost)")
    r.add_argument("file")
    r.add_argument("-o", "--output", required=True, help="output MCAP file")
    r.set_defaults(func=cmd_recover)

    m = subparsers.add_parser("merge", help="merge a run's MCAP files into one timeline "
                              "(topics prefixed with the process name)")
    m.add_argument("inputs", nargs="+", metavar="RUN_DIR|FILE")
    m.add_argument("-o", "--output", required=True, help="output MCAP file")
    m.add_argument("--clock", choices=(CLOCK_LOG, CLOCK_HOST), default=CLOCK_LOG,
                   help="log: keep log times as written (default); host: map every process's "
                   "clock onto the host monotonic clock (single-host runs)")
    m.set_defaults(func=cmd_merge)

    p = subparsers.add_parser("play", help="republish logged messages on Zenoh with their "
                              "logged timing (like rosbag play)")
    p.add_argument("inputs", nargs="+", metavar="RUN_DIR|FILE")
    p.add_argument("--rate", type=float, default=1.0, help="playback speed factor (default 1)")
    p.add_argument("--topics", nargs="+", metavar="TOPIC",
                   help="only these topics (/agent/tick or /agent-0/agent/tick; * globs)")
    p.add_argument("--loop", action="store_true", help="repeat until interrupted")
    p.add_argument("--start-offset", type=float, default=0.0, metavar="S",
                   help="skip the first S seconds of log time")
    p.add_argument("--connect", metavar="ENDPOINT",
                   help="Zenoh router to publish through (default: start one on a free port)")
    p.add_argument("--prefix", default="rpbc/play", metavar="KEY",
                   help="key prefix (default rpbc/play): KEY/<process>/<topic>")
    p.add_argument("--clock", choices=(CLOCK_LOG, CLOCK_HOST), default=CLOCK_HOST,
                   help="host (default): align the processes' clocks; log: log times as written")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress line")
    p.set_defaults(func=cmd_play)


def main(argv: Sequence[str] | None = None) -> int:
    """Stand-alone entry point (``python -m rpbc_dist.logs.tools info …``)."""
    parser = argparse.ArgumentParser(prog="rpbc-dist-tools")
    sub = parser.add_subparsers(dest="command", required=True)
    add_commands(sub)
    args = parser.parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    raise SystemExit(main())

