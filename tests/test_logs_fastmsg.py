"""rpbc_dist.logs.fastmsg: the fast add_message writes the same file bytes as the library's."""

from __future__ import annotations

import io
import random

import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from rpbc_dist.logs.fastmsg import FastMessages


def _file(fast: bool, chunk_size: int, msgs: list[tuple[int, int, bytes, int, int]]) -> bytes:
    out = io.BytesIO()
    w = Writer(out, chunk_size=chunk_size, compression=CompressionType.NONE)
    w.start(profile="", library="test")
    sid = w.register_schema(name="s", encoding="jsonschema", data=b"{}")
    cids = [
        w.register_channel(topic=f"/t{k}", message_encoding="json", schema_id=sid)
        for k in (0, 1, 2)
    ]
    add = FastMessages(w)
    assert add.fast
    for ch, t_log, data, t_pub, seq in msgs:
        if fast:
            add.add(cids[ch], t_log, data, t_pub, seq)
        else:
            w.add_message(
                channel_id=cids[ch], log_time=t_log, data=data, publish_time=t_pub, sequence=seq
            )
    w.finish()
    return out.getvalue()


@pytest.mark.parametrize("chunk_size", [300, 4096, 1 << 20])
def test_fast_messages_are_byte_identical(chunk_size: int) -> None:
    rng = random.Random(4)
    msgs = [
        (
            rng.randrange(3),
            rng.randrange(0, 10**12),
            bytes(rng.randrange(0, 200)),
            rng.randrange(0, 2**64),
            rng.randrange(0, 2**32),
        )
        for _ in range(2000)
    ]
    msgs.append((1, 0, b"", 0, 0))  # a zero log time after others (start-time handling)
    fast, lib = _file(True, chunk_size, msgs), _file(False, chunk_size, msgs)
    assert fast == lib
    n = sum(1 for _ in make_reader(io.BytesIO(fast)).iter_messages())
    assert n == len(msgs)


def test_falls_back_without_the_private_attributes() -> None:
    class Plain:
        def __init__(self) -> None:
            self.calls: list[dict] = []

        def add_message(self, **kw: object) -> None:
            self.calls.append(kw)

    p = Plain()
    f = FastMessages(p)  # type: ignore[arg-type]
    assert not f.fast
    f.add(3, 10, b"x", 11, 2)
    assert p.calls == [
        {"channel_id": 3, "log_time": 10, "data": b"x", "publish_time": 11, "sequence": 2}
    ]
