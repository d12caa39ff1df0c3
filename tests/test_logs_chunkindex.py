"""Packed chunk indexes (rpbc_dist.logs.chunkindex): the summary is the library's, byte for
byte, and a long-open file's index takes a fraction of the memory."""

from __future__ import annotations

import io
import sys

from mcap.reader import make_reader
from mcap.writer import Writer

from rpbc_dist.logs.chunkindex import PackedChunkIndices, pack_chunk_indices


def _write(packed: bool, chunks: int = 50) -> tuple[bytes, Writer]:
    buf = io.BytesIO()
    w = Writer(buf, chunk_size=1 << 20)
    if packed:
        assert pack_chunk_indices(w)
    w.start(profile="", library="t")
    schema = w.register_schema("s", "jsonschema", b"{}")
    chans = [w.register_channel(f"/t{k}", "json", schema) for k in range(8)]
    for c in range(chunks):
        for k, ch in enumerate(chans):
            t = c * 1000 + k
            w.add_message(ch, log_time=t, data=b'{"x": 1}', publish_time=t, sequence=t)
        w.flush()  # one chunk per round, as McapLog's periodic flush does
    return buf, w


def test_summary_is_identical_to_the_library_s() -> None:
    plain, wp = _write(False)
    packed, wk = _write(True)
    wp.finish()
    wk.finish()
    assert packed.getvalue() == plain.getvalue()
    summary = make_reader(io.BytesIO(packed.getvalue())).get_summary()
    assert len(summary.chunk_indexes) == 50
    assert summary.statistics.message_count == 400
    msgs = list(make_reader(io.BytesIO(packed.getvalue())).iter_messages())
    assert len(msgs) == 400


def test_packed_indexes_are_small() -> None:
    _buf, w = _write(True, chunks=200)
    indices = w._Writer__chunk_indices  # noqa: SLF001 - what the module replaces
    assert isinstance(indices, PackedChunkIndices)
    raw = list.__iter__(indices)
    per_chunk = sum(sys.getsizeof(b) for b in raw) / 200
    assert per_chunk < 250, per_chunk  # the library's objects: ~500 B per chunk


def test_a_started_writer_is_left_alone() -> None:
    buf, w = _write(False, chunks=2)
    assert pack_chunk_indices(w) is False  # it already holds indexes
