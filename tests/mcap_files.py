"""Helpers of the MCAP tests (not a test module): files written with McapLog, read back with the
mcap library's own readers; the MCAP verbs run in-process; a Zenoh router and subscriber."""

from __future__ import annotations

import argparse
import contextlib
import io
import random
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk

from rpbc_dist.cli import mcap as cli_mcap
from rpbc_dist.logs.writer import McapLog
from rpbc_dist.runtime.session import (
    client_config,
    close_session,
    free_tcp_port,
    open_session,
    tcp_endpoint,
)

ROOT = Path(__file__).resolve().parents[1]
TOPICS = ("/agent/tick", "/agent/state", "/net/tx")


def write_mcap(
    path: Path,
    n: int = 1500,
    *,
    process: str = "agent-0",
    src: int = 0,
    t0: int = 0,
    step: int = 1_000_000,
    jitter: bool = True,
    chunk_size: int = 4096,
) -> Path:
    """A finished file: messages on three topics, small chunks, some log times out of order
    (like /net/rx in an agent log) and some ties."""
    rng = random.Random(src)
    meta = {"run": {"process": process, "run_id": "t"}, "scenario": {"json": "x" * 300}}
    with McapLog(path, metadata=meta, chunk_size=chunk_size) as log:
        for k in range(n):
            t = t0 + k * step
            if jitter and k % 7 == 3:
                t -= rng.randint(0, 5) * step  # out of order within the file
            if jitter and k % 11 == 5:
                t = t0 + (k // 2) * step  # ties with other messages
            log.log(TOPICS[k % 3], {"src": src, "k": k, "v": [k * 0.5, -1.0]}, t, sequence=k)
    return path


def small_file(path: Path, n: int = 40, step_ns: int = 20_000_000) -> Path:
    """``/agent/tick`` every ``step_ns`` from 3 s, an ``/events`` record every 10 ticks."""
    with McapLog(path, metadata={"run": {"process": "agent-5"}}) as log:
        for k in range(n):
            log.log("/agent/tick", {"k": k}, 3_000_000_000 + k * step_ns)
            if k % 10 == 0:
                log.log("/events", {"event": f"e{k}"}, 3_000_000_000 + k * step_ns + 1)
    return path


def indexed_messages(path: Path) -> list[tuple[str, int, bytes]]:
    """(topic, log time, payload) of every message, in file order, by the indexed reader."""
    with open(path, "rb") as f:
        return [
            (ch.topic, m.log_time, bytes(m.data))
            for _s, ch, m in make_reader(f).iter_messages(log_time_order=False)
        ]


def messages_of_complete_chunks(intact: Path, cut: int) -> list[tuple[str, int, bytes]]:
    """Messages of the chunks that lie entirely before byte ``cut`` of the intact file, found
    with the mcap library (chunk index of the summary + its stream reader)."""
    data = intact.read_bytes()
    with open(intact, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    topic = {c.id: c.topic for c in summary.channels.values()}
    out = []
    for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        if ci.chunk_start_offset + ci.chunk_length > cut:
            break
        raw = data[ci.chunk_start_offset : ci.chunk_start_offset + ci.chunk_length]
        rec = next(iter(StreamReader(io.BytesIO(raw), skip_magic=True, emit_chunks=True).records))
        assert isinstance(rec, Chunk)
        out += [
            (topic[m.channel_id], m.log_time, bytes(m.data))
            for m in breakup_chunk(rec)
            if isinstance(m, Message)
        ]
    return out


def run_cli(*argv: str) -> tuple[int, str]:
    """Run one MCAP verb in-process: (exit code, stdout)."""
    parser = argparse.ArgumentParser(prog="rpbc-dist")
    cli_mcap.add_commands(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(list(argv))
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = args.func(args)
    return rc, buf.getvalue()


def router_endpoint() -> Iterator[str]:
    """A Zenoh router on a free port for the duration of a fixture (yields its endpoint)."""
    port = free_tcp_port()
    ep = tcp_endpoint(port)
    p = subprocess.Popen(
        [sys.executable, "-m", "rpbc_dist.cli", "router", "--listen", ep],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        cwd=ROOT,
    )
    assert p.stdout is not None
    line = p.stdout.readline().decode().strip()
    assert line == ep, line
    yield ep
    p.send_signal(signal.SIGTERM)
    try:
        p.wait(10)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait(5)


class Sub:
    """A Zenoh subscriber recording (arrival perf_counter, key, payload, attachment)."""

    def __init__(self, ep: str, key: str) -> None:
        self.session = open_session(client_config(ep), deadline_s=10)
        self.got: list[tuple[float, str, bytes, bytes | None]] = []
        self.lock = threading.Lock()

        def cb(s) -> None:
            t = time.perf_counter()
            att = s.attachment.to_bytes() if s.attachment is not None else None
            with self.lock:
                self.got.append((t, str(s.key_expr), s.payload.to_bytes(), att))

        self.sub = self.session.declare_subscriber(key, cb)

    def close(self) -> None:
        self.sub.undeclare()
        close_session(self.session, 3.0)

    def wait_count(self, n: int, timeout: float) -> None:
        """Wait until ``n`` samples arrived (at most ``timeout`` s)."""
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end and len(self.got) < n:
            time.sleep(0.02)
