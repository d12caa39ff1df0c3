"""A faster :meth:`mcap.writer.Writer.add_message` for chunked files: the same bytes, a third
of the Python work.

The library builds a :class:`~mcap.records.Message` dataclass per message and writes it field by
field (five ``struct.pack`` calls, a seek back to patch the record length), ≈ 4 µs of GIL-held
Python per record; the MCAP writer thread of a busy process (the netem writes two records per
packet) spends most of its time there.  :class:`FastMessages` packs the record header with one
precompiled struct and updates the writer's statistics and the open chunk's message index
exactly as the library does, so the file is byte-identical (``tests/test_logs_writer.py``).  It
reaches into private attributes of the library's writer (as :mod:`rpbc_dist.logs.chunkindex`
does); when they are not found (another library version, an unchunked writer) it simply calls
the library's own ``add_message``.
"""

from __future__ import annotations

import struct
from typing import Any

from mcap.opcode import Opcode
from mcap.records import MessageIndex
from mcap.writer import Writer

__all__ = ["FastMessages"]

_HEADER = struct.Struct("<BQHIQQ")
"""opcode, record length, channel id, sequence, log time, publish time."""
_OPCODE = int(Opcode.MESSAGE)
_FIXED = _HEADER.size - 9  # record length = fixed fields + data
_ATTRS = ("_Writer__statistics", "_Writer__chunk_builder", "_Writer__chunk_size")


class FastMessages:
    """``add(channel_id, log_time, data, publish_time, sequence)`` for ``writer`` (started)."""

    def __init__(self, writer: Writer) -> None:
        self.writer = writer
        parts = [getattr(writer, a, None) for a in _ATTRS]
        builder = parts[1]
        self.fast = (
            all(p is not None for p in parts)
            and hasattr(builder, "record_writer")
            and hasattr(builder.record_writer, "_buffer")
            and hasattr(builder, "message_indices")
            and callable(getattr(writer, "_Writer__finalize_chunk", None))
        )
        if self.fast:
            self._stats: Any = parts[0]
            self._builder: Any = builder
            self._chunk_size: int = parts[2]
            self._finalize = writer._Writer__finalize_chunk  # type: ignore[attr-defined]

    def add(self, channel_id: int, log_time: int, data: bytes, publish_time: int, seq: int) -> None:
        """Add one message (arguments already in the u16/u64/u32 ranges)."""
        if not self.fast:
            self.writer.add_message(
                channel_id=channel_id,
                log_time=log_time,
                data=data,
                publish_time=publish_time,
                sequence=seq,
            )
            return
        st = self._stats
        if st.message_count == 0 or log_time < st.message_start_time:
            st.message_start_time = log_time
        if log_time > st.message_end_time:
            st.message_end_time = log_time
        st.channel_message_counts[channel_id] += 1
        st.message_count += 1
        cb = self._builder
        if cb.num_messages == 0 or log_time < cb.message_start_time:
            cb.message_start_time = log_time
        if log_time > cb.message_end_time:
            cb.message_end_time = log_time
        index = cb.message_indices.get(channel_id)
        if not index:
            index = cb.message_indices[channel_id] = MessageIndex(channel_id=channel_id, records=[])
        buf = cb.record_writer._buffer  # replaced by a new one at every chunk end
        index.records.append((log_time, buf.tell()))
        cb.num_messages += 1
        buf.write(
            _HEADER.pack(_OPCODE, _FIXED + len(data), channel_id, seq, log_time, publish_time)
        )
        buf.write(data)
        if buf.tell() > self._chunk_size:
            self._finalize()
