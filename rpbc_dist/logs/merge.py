"""Merge MCAP files (a run's processes) into one file on one timeline.

Each source's topics are kept but prefixed with the source's process name (metadata
``run.process``, else ``router``, else the file stem): ``/agent/tick`` of ``agent-0.mcap`` becomes
``/agent-0/agent/tick``.  Schemas and channels are remapped per source (identical schemas are
shared), metadata records are copied with the name prefixed (``agent-0/scenario``) and a
``merge`` record lists the sources.  Messages are written exactly once in (log time, source,
file order) order — a stable k-way heap merge over the sources, each source read chunk by chunk
in order of the chunks' first log time, so only chunks whose time ranges overlap are in memory
at once (:func:`merged_messages`, also what ``play`` republishes).

Log times are written as logged, or shifted per channel by a :class:`Timeline` (e.g. the host
clock model of :mod:`rpbc_dist.analysis.clocks`).
"""

from __future__ import annotations

import heapq
import os
import re
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from mcap.writer import CompressionType, Writer

from rpbc_dist.logs.scan import McapScan, Msg
from rpbc_dist.logs.survey import FileSurvey, process_name, source_files, survey

__all__ = [
    "CLOCK_LOG",
    "MergeReport",
    "Sources",
    "Timeline",
    "merge_files",
    "merge_sources",
    "merged_messages",
    "open_sources",
    "source_prefixes",
]

#: name of the identity timeline: log times as written
CLOCK_LOG = "log"

#: one merged message: (mapped log time [ns], source index, chunk group, index in group, msg)
MergedMsg = tuple[int, int, int, int, Msg]


@dataclass
class Timeline:
    """How each source's log times map onto one timeline.

    ``offsets[i][channel id]`` [ns] is added to the log times of that channel of source ``i``
    (missing: 0); ``labels[i][channel id]`` names the clock the channel was on (``None``:
    unknown; a label ending in ``?``: known but not aligned).
    """

    clock: str = CLOCK_LOG
    offsets: list[dict[int, int]] = field(default_factory=list)
    labels: list[dict[int, str | None]] = field(default_factory=list)

    def offset(self, source: int) -> dict[int, int]:
        """The offsets of source ``source`` (``{}``: none)."""
        return self.offsets[source] if source < len(self.offsets) else {}

    def label(self, source: int) -> dict[int, str | None]:
        """The clock labels of source ``source`` (``{}``: none)."""
        return self.labels[source] if source < len(self.labels) else {}


@dataclass
class Sources:
    """The MCAP inputs of a merge or a play, surveyed: files, surveys and topic prefixes."""

    files: list[Path]
    surveys: list[FileSurvey]
    prefixes: list[str]


@dataclass
class MergeReport:
    """What :func:`merge_files` wrote: sources, their prefixes and message counts."""

    out: Path
    sources: list[Path] = field(default_factory=list)
    prefixes: list[str] = field(default_factory=list)
    messages_in: list[int] = field(default_factory=list)
    messages_out: int = 0
    torn: list[Path] = field(default_factory=list)
    clock: str = CLOCK_LOG
    #: ``<prefix>:<topic>`` whose clock is unknown (kept as logged)
    unknown_clock: list[str] = field(default_factory=list)

    def lines(self) -> list[str]:
        """What ``rpbc-dist merge`` prints on stdout."""
        out = []
        for p, pre, n in zip(self.sources, self.prefixes, self.messages_in, strict=True):
            torn = " (torn: complete chunks only)" if p in self.torn else ""
            out.append(f"  {p.name}: {n} messages -> topics /{pre}/…{torn}")
        out.append(
            f"merged {self.messages_out} messages from {len(self.sources)} files into "
            f"{self.out} (topics prefixed with the source process name; metadata names "
            f"prefixed '<process>/'; clock: {self.clock})"
        )
        return out


def source_prefixes(surveys: Sequence[FileSurvey]) -> list[str]:
    """A unique topic prefix per source: its process name (made key-safe), ``-2``, ``-3`` … for
    repeats."""
    out: list[str] = []
    seen: dict[str, int] = {}
    for sv in surveys:
        name = re.sub(r"[^A-Za-z0-9_.-]+", "_", process_name(sv)) or "src"
        n = seen.get(name, 0)
        seen[name] = n + 1
        out.append(name if n == 0 else f"{name}-{n + 1}")
    return out


def open_sources(inputs: Sequence[str | Path], exclude: Path | None = None) -> Sources:
    """Survey the MCAP inputs (files or run folders, ``exclude`` left out).

    Raises:
        FileNotFoundError: no MCAP file among the inputs.
        rpbc_dist.logs.scan.NotMcapError: an input is not an MCAP file.
    """
    files = source_files(inputs, exclude=exclude)
    if not files:
        raise FileNotFoundError(f"no MCAP files in {', '.join(map(str, inputs))}")
    surveys = [survey(f) for f in files]
    return Sources(files, surveys, source_prefixes(surveys))


def _chunk_order(
    sv: FileSurvey, offsets: dict[int, int], ok: Callable[[int], bool]
) -> list[tuple[int, int]]:
    """(earliest mapped time, chunk number) of the chunks holding wanted messages, sorted."""
    order: list[tuple[int, int]] = []
    for g, cm in enumerate(sv.chunk_min):
        ts = [t + offsets.get(c, 0) for c, t in cm.items() if ok(c)]
        if ts:
            order.append((min(ts), g))
    order.sort()
    return order


def _sorted_source(
    idx: int, sv: FileSurvey, offsets: dict[int, int], wanted: set[int] | None = None
) -> Iterator[MergedMsg]:
    """Messages of one source in (mapped log time, file order): ``(t, idx, group, k, msg)``.

    Chunks are loaded in order of their earliest (mapped) message time, so at any moment only
    the chunks overlapping the current time are held in memory.
    """
    ok = (lambda c: True) if wanted is None else wanted.__contains__
    order = _chunk_order(sv, offsets, ok)
    # top-level messages: in memory; they sort after every chunk message of the same time
    # (group = chunk count + 1), in file order among themselves
    loose_group = len(sv.chunk_min) + 1
    heap: list[MergedMsg] = [
        (m.log_time + offsets.get(m.channel_id, 0), idx, loose_group, k, m)
        for k, m in enumerate(sv.loose)
        if ok(m.channel_id)
    ]
    heapq.heapify(heap)
    scan = McapScan.rereader(
        sv.path, sv.report.chunk_spans, sv.channels if wanted is None else wanted
    )
    ci = 0
    with open(sv.path, "rb") as f:
        while True:
            while ci < len(order) and (not heap or order[ci][0] <= heap[0][0]):
                g = order[ci][1]
                ci += 1
                msgs = (rec for rec in scan.load_chunk(f, g) if type(rec) is Msg)
                for k, rec in enumerate(msgs):
                    heapq.heappush(
                        heap, (rec.log_time + offsets.get(rec.channel_id, 0), idx, g, k, rec)
                    )
            if not heap:
                return
            yield heapq.heappop(heap)


def merged_messages(
    surveys: Sequence[FileSurvey],
    offsets: Sequence[dict[int, int]] | None = None,
    wanted: Sequence[set[int] | None] | None = None,
) -> Iterator[MergedMsg]:
    """All sources' messages in (time, source, file order) order: ``(t, source, group, k, msg)``,
    ``t`` = log time [ns] + the channel's offset; ``wanted[i]``: channel ids of source ``i``
    (``None``: all)."""
    gens = [
        _sorted_source(i, sv, offsets[i] if offsets else {}, None if wanted is None else wanted[i])
        for i, sv in enumerate(surveys)
    ]
    return heapq.merge(*gens)


def _merge_metadata(src: Sources, clock: str) -> dict[str, str]:
    return {
        "sources": ",".join(p.name for p in src.files),
        "prefixes": ",".join(src.prefixes),
        "topics": "each source topic T is written as /<process>/T (T without its "
        "leading slash); process = source metadata run.process",
        "metadata": "each source metadata record N is written as <process>/N",
        "clock": clock,
        "order": "log time, then source (order above), then file order",
    }


def _declare(w: Writer, src: Sources, tl: Timeline) -> dict[tuple[int, int], int]:
    """Copy metadata and attachments, register schemas and prefixed channels; returns the
    channel id in the output of each (source, channel id)."""
    schema_cache: dict[tuple[str, str, bytes], int] = {}
    chan: dict[tuple[int, int], int] = {}
    for i, sv in enumerate(src.surveys):
        pre = src.prefixes[i]
        for m in sv.metadata:
            w.add_metadata(f"{pre}/{m.name}", dict(m.metadata))
        for a in sv.attachments:
            w.add_attachment(a.create_time, a.log_time, f"{pre}/{a.name}", a.media_type, a.data)
        for cid, ch in sorted(sv.channels.items()):
            sid = 0
            sch = sv.schemas.get(ch.schema_id)
            if sch is not None:
                key = (sch.name, sch.encoding, bytes(sch.data))
                sid = schema_cache.get(key, 0)
                if not sid:
                    sid = schema_cache[key] = w.register_schema(*key)
            meta = {**dict(ch.metadata), "source_file": sv.path.name, "source_topic": ch.topic}
            if tl.clock != CLOCK_LOG:
                meta["clock"] = tl.label(i).get(cid) or "unknown"
            chan[(i, cid)] = w.register_channel(
                f"/{pre}/{ch.topic.lstrip('/')}", ch.message_encoding, sid, meta
            )
    return chan


def merge_sources(src: Sources, out: str | Path, timeline: Timeline | None = None) -> MergeReport:
    """Merge surveyed sources into the MCAP file ``out`` (written as ``out.part``, then
    renamed); see the module docstring."""
    out = Path(out)
    tl = timeline or Timeline()
    rep = MergeReport(
        out, src.files, src.prefixes, [sv.message_count for sv in src.surveys], clock=tl.clock
    )
    rep.torn = [sv.path for sv in src.surveys if not sv.summary]
    if tl.clock != CLOCK_LOG:
        rep.unknown_clock = sorted(
            {
                f"{src.prefixes[i]}:{sv.channels[c].topic}"
                for i, sv in enumerate(src.surveys)
                for c, lab in tl.label(i).items()
                if lab is None or lab.endswith("?")
            }
        )
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".part")
    n = 0
    try:
        with open(tmp, "wb") as f:
            w = Writer(f, chunk_size=1 << 20, compression=CompressionType.ZSTD)
            w.start(library="rpbc_dist.logs.merge")
            w.add_metadata("merge", _merge_metadata(src, tl.clock))
            chan = _declare(w, src, tl)
            offsets = [tl.offset(i) for i in range(len(src.surveys))]
            for t, i, _g, _k, m in merged_messages(src.surveys, offsets):
                w.add_message(
                    chan[(i, m.channel_id)], max(0, t), m.data, m.publish_time, m.sequence
                )
                n += 1
            w.finish()
        os.replace(tmp, out)
    finally:
        if tmp.exists():
            tmp.unlink()
    rep.messages_out = n
    return rep


def merge_files(
    inputs: Sequence[str | Path],
    out: str | Path,
    align: Callable[[Sequence[FileSurvey]], Timeline] | None = None,
) -> MergeReport:
    """Merge MCAP files (or run folders) into ``out`` (never into itself, if ``out`` is in a run
    folder); ``align`` maps the surveys to a :class:`Timeline` (default: log times as written).

    Raises:
        FileNotFoundError: no MCAP file among the inputs.
        rpbc_dist.logs.scan.NotMcapError: an input is not an MCAP file.
    """
    src = open_sources(inputs, exclude=Path(out))
    return merge_sources(src, out, align(src.surveys) if align is not None else None)
