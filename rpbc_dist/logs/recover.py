"""Salvage a (possibly torn) MCAP file: every complete chunk rewritten as a finished, indexed file.

:func:`recover_file` reads the source with :class:`~rpbc_dist.logs.scan.McapScan` (so it stops at
the ``DataEnd`` record — a finished file's summary section does not duplicate its schemas and
channels — and skips a corrupt chunk whose framing is intact instead of stopping there), copies
schemas, channels, messages, metadata and attachments, and reports what was kept and lost
(:class:`RecoverReport`).  A finished file is re-written completely and the message count is
checked against its summary statistics.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.records import Attachment, Channel, Metadata, Schema
from mcap.writer import CompressionType, Writer

from rpbc_dist.logs.scan import McapScan, Msg, ScanReport, has_summary, summary_message_count

__all__ = ["COMPRESSION", "RecoverReport", "recover_file"]

#: chunk compression by name
COMPRESSION = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}


@dataclass
class RecoverReport:
    """What :func:`recover_file` kept (messages per topic, metadata records) and why something
    was lost."""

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

    def kept_lines(self) -> list[str]:
        """What was kept, as printed by ``rpbc-dist recover``."""
        s = self.scan
        assert s is not None
        out = [
            f"kept: {self.messages} messages on {len(self.topics)} topics, {self.metadata} "
            f"metadata records, {s.chunks} complete chunks (data up to byte "
            f"{s.last_chunk_end} of {s.size})"
        ]
        out += [f"  {t}: {n}" for t, n in sorted(self.topics.items())]
        return out

    def lost_reasons(self) -> list[str]:
        """Why something was lost (``[]`` if nothing was)."""
        s = self.scan
        assert s is not None
        why = []
        if not self.finished:
            why.append("no valid summary/footer (the writer did not finish the file)")
        if s.torn:
            why.append(s.torn)
        if s.data_end is None or s.corrupt_chunks:
            why.append(f"{s.bytes_after_last_chunk} bytes after the last complete chunk dropped")
        if s.lost_time_range:
            a, b = s.lost_time_range
            why.append(f"an incomplete chunk held messages logged {a * 1e-9:.6f}…{b * 1e-9:.6f} s")
        for off, err in s.corrupt_chunks:
            why.append(f"corrupt chunk at byte {off} skipped ({err})")
        if self.summary_messages is not None and self.summary_messages != self.messages:
            why.append(f"summary counts {self.summary_messages} messages, {self.messages} salvaged")
        return why


class _Copier:
    """Copies scanned records into a writer, remapping schema and channel ids."""

    def __init__(self, w: Writer, rep: RecoverReport) -> None:
        self.w = w
        self.rep = rep
        self.schema_ids: dict[int, int] = {}
        self.channel_ids: dict[int, int] = {}
        self.topic_of: dict[int, str] = {}

    def copy(self, rec: Any) -> None:
        """Copy one record of the scan (messages of unknown channels are skipped)."""
        w, rep = self.w, self.rep
        if type(rec) is Msg:
            cid = self.channel_ids.get(rec.channel_id)
            if cid is None:
                return
            w.add_message(cid, rec.log_time, rec.data, rec.publish_time, rec.sequence)
            rep.messages += 1
            t = self.topic_of[rec.channel_id]
            rep.topics[t] = rep.topics.get(t, 0) + 1
        elif isinstance(rec, Schema):
            if rec.id not in self.schema_ids:
                self.schema_ids[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
        elif isinstance(rec, Channel):
            if rec.id not in self.channel_ids:
                self.channel_ids[rec.id] = w.register_channel(
                    rec.topic,
                    rec.message_encoding,
                    self.schema_ids.get(rec.schema_id, 0),
                    dict(rec.metadata),
                )
                self.topic_of[rec.id] = rec.topic
                rep.topics.setdefault(rec.topic, 0)
        elif isinstance(rec, Metadata):
            w.add_metadata(rec.name, dict(rec.metadata))
            rep.metadata += 1
        elif isinstance(rec, Attachment):
            w.add_attachment(rec.create_time, rec.log_time, rec.name, rec.media_type, rec.data)


_LIBRARY = "rpbc_dist.logs.recover"


def recover_file(src: str | Path, dst: str | Path, compression: str = "zstd") -> RecoverReport:
    """Rewrite every complete chunk of ``src`` (torn or not) into a finished, indexed ``dst``
    (written as ``dst.part``, then renamed); ``compression``: ``zstd``, ``lz4`` or ``none``.

    Raises:
        rpbc_dist.logs.scan.NotMcapError: ``src`` is not an MCAP file.
        ValueError: ``dst`` is ``src``.
    """
    src, dst = Path(src), Path(dst)
    if dst.exists() and src.resolve() == dst.resolve():
        raise ValueError("recover: the output must differ from the input")
    rep = RecoverReport(src, dst)
    scan = McapScan(src)
    rep.scan = scan.report
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_name(dst.name + ".part")
    try:
        with open(tmp, "wb") as f:
            w = Writer(f, compression=COMPRESSION[compression])
            copier = _Copier(w, rep)
            started = False
            for _g, rec in scan.records():
                if not started:  # the header is read with the first record
                    hdr = scan.report.header
                    w.start(profile=hdr.profile if hdr else "", library=_LIBRARY)
                    started = True
                copier.copy(rec)
            if not started:
                w.start(library=_LIBRARY)
            w.finish()
        os.replace(tmp, dst)
    finally:
        if tmp.exists():
            tmp.unlink()
    rep.summary_messages = summary_message_count(src)
    rep.finished = rep.summary_messages is not None or has_summary(src)
    return rep
