"""message_adder (rpbc_dist.logs.fastmsg) writes the file the mcap library writes, byte for
byte: statistics, chunks, message indexes and the summary included."""

from __future__ import annotations

import io
import random

from mcap.writer import CompressionType, Writer

from rpbc_dist.logs.fastmsg import message_adder


def _file(fast: bool) -> bytes:
    out = io.BytesIO()
    w = Writer(out, chunk_size=2048, compression=CompressionType.ZSTD)
    w.start(profile="", library="test")
    sid = w.register_schema(name="s", encoding="jsonschema", data=b"{}")
    cids = [
        w.register_channel(topic=f"/t{k}", message_encoding="json", schema_id=sid) for k in range(3)
    ]
    add = message_adder(w) if fast else w.add_message
    rng = random.Random(4)
    for n in range(2000):  # times out of order, empty and long payloads: several chunks
        t = 10**9 + rng.randrange(-(10**6), 10**8)
        data = rng.randbytes(rng.choice((0, 5, 300)))
        add(rng.choice(cids), t, data, t + rng.randrange(10**6), n)
    w.finish()
    return out.getvalue()


def test_fast_messages_give_the_library_file() -> None:
    a, b = _file(False), _file(True)
    assert len(a) > 20_000 and a == b


def test_unknown_writer_internals_fall_back_to_the_library() -> None:
    class Other:
        def add_message(self, *a) -> None:
            pass

    w = Other()
    assert message_adder(w) == w.add_message  # type: ignore[arg-type]
