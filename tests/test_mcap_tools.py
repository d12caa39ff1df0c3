"""``rpbc-dist info / recover / merge / play`` on real MCAP files (written with McapLog, read back
with the mcap library's own readers)."""

from __future__ import annotations

import io
import json
import random
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk

from rpbc_dist.logs import tools
from rpbc_dist.logs.writer import McapLog, read_records
from rpbc_dist.runtime.session import (
    client_config,
    close_session,
    free_tcp_port,
    open_session,
    tcp_endpoint,
)

ROOT = Path(__file__).resolve().parents[1]
TOPICS = ("/agent/tick", "/agent/state", "/net/tx")


def _write(path: Path, n: int = 1500, *, process: str = "agent-0", src: int = 0,
           t0: int = 0, step: int = 1_000_000, jitter: bool = True,
           chunk_size: int = 4096) -> Path:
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


def _indexed_messages(path: Path) -> list[tuple[str, int, bytes]]:
    with open(path, "rb") as f:
        return [(ch.topic, m.log_time, bytes(m.data))
                for _s, ch, m in make_reader(f).iter_messages(log_time_order=False)]


def _messages_of_complete_chunks(intact: Path, cut: int) -> list[tuple[str, int, bytes]]:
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
        out += [(topic[m.channel_id], m.log_time, bytes(m.data))
                for m in breakup_chunk(rec) if isinstance(m, Message)]
    return out


def _cli(*argv: str) -> tuple[int, str]:
    import contextlib

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = tools.main(list(argv))
    return rc, buf.getvalue()


# ------------------------------------------------------------------------------------ info


def test_info_counts_rates_ranges_metadata_finished_and_torn(tmp_path: Path) -> None:
    f = _write(tmp_path / "agent-0.mcap", 900, jitter=False)
    rc, out = _cli("info", "--json", str(f))
    assert rc == 0
    info = json.loads(out)
    assert info["finished"] is True and info["data_complete"] is True
    assert info["messages"] == 900
    by = {t["topic"]: t for t in info["topics"]}
    assert set(by) == set(TOPICS)
    for t in TOPICS:
        assert by[t]["messages"] == 300
        assert by[t]["rate_hz"] == pytest.approx(1000.0 / 3, rel=0.01)  # every 3 ms
    assert by["/agent/tick"]["first_s"] == 0.0
    assert by["/net/tx"]["last_s"] == pytest.approx(899e-3)
    assert info["metadata"]["run"]["process"] == "agent-0"
    # torn copy: not finished, says how much is lost
    torn = tmp_path / "torn.mcap"
    torn.write_bytes(f.read_bytes()[: f.stat().st_size * 2 // 3])
    rc, out = _cli("info", "--json", str(torn))
    info = json.loads(out)
    assert rc == 0 and info["finished"] is False and info["torn"]
    assert 0 < info["messages"] < 900
    assert info["bytes_after_last_chunk"] > 0
    # text form of a run folder: one block per file, long metadata abbreviated
    rc, out = _cli("info", str(tmp_path))
    assert rc == 0
    assert "finished (summary present)" in out and "TORN" in out
    assert "<300 chars>" in out


def test_iter_json_matches_read_records_on_torn_file(tmp_path: Path) -> None:
    f = _write(tmp_path / "a.mcap", 1200)
    torn = tmp_path / "t.mcap"
    torn.write_bytes(f.read_bytes()[: f.stat().st_size // 2 + 17])
    for path in (f, torn):
        for topics in (None, {"/agent/tick"}, {"/net/tx", "/agent/state"}):
            assert list(tools.iter_json(path, topics)) == list(read_records(path, topics))


# --------------------------------------------------------------------------------- recover


def test_recover_intact_file_keeps_everything_exit_0(tmp_path: Path) -> None:
    f = _write(tmp_path / "a.mcap", 1000)
    out = tmp_path / "r.mcap"
    rc, text = _cli("recover", str(f), "-o", str(out))
    assert rc == 0, text
    assert "lost: nothing" in text
    assert _indexed_messages(out) == _indexed_messages(f)
    with open(out, "rb") as fh:
        s = make_reader(fh).get_summary()
    assert s is not None
    assert sorted(c.topic for c in s.channels.values()) == sorted(TOPICS)  # no duplicates
    assert make_reader(open(out, "rb")).get_summary() is not None


def test_recover_truncated_at_random_bytes_exit_3_keeps_complete_chunks(tmp_path: Path) -> None:
    f = _write(tmp_path / "a.mcap", 1500)
    data = f.read_bytes()
    with open(f, "rb") as fh:
        s = make_reader(fh).get_summary()
    assert s is not None and len(s.chunk_indexes) > 10
    first_chunk = min(c.chunk_start_offset for c in s.chunk_indexes)
    chunk_end = sorted(c.chunk_start_offset + c.chunk_length for c in s.chunk_indexes)[4]
    rng = random.Random(1234)
    cuts = [rng.randrange(1, len(data)) for _ in range(10)]
    cuts += [5, first_chunk + 3, chunk_end, chunk_end + 1, len(data) - 1]
    for cut in cuts:
        torn = tmp_path / f"torn-{cut}.mcap"
        torn.write_bytes(data[:cut])
        out = tmp_path / f"rec-{cut}.mcap"
        rc, text = _cli("recover", str(torn), "-o", str(out))
        assert rc == 3, (cut, text)
        assert "lost:" in text and "kept:" in text
        got = _indexed_messages(out)  # a finished, indexed file
        expected = _messages_of_complete_chunks(f, cut)
        assert got == expected, cut
        if cut > first_chunk:
            with open(out, "rb") as fh:
                assert make_reader(fh).get_summary() is not None


def test_recover_skips_a_corrupt_chunk_and_keeps_the_rest(tmp_path: Path) -> None:
    f = _write(tmp_path / "a.mcap", 900, jitter=False)
    with open(f, "rb") as fh:
        s = make_reader(fh).get_summary()
    ci = sorted(s.chunk_indexes, key=lambda c: c.chunk_start_offset)[3]
    data = bytearray(f.read_bytes())
    data[ci.chunk_start_offset + ci.chunk_length - 5] ^= 0xFF  # inside the compressed records
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    rep = tools.recover_file(bad, tmp_path / "r.mcap")
    assert rep.lost and len(rep.scan.corrupt_chunks) == 1
    assert 0 < rep.messages < 900
    in_chunk = (ci.message_end_time - ci.message_start_time) // 1_000_000 + 1  # 1 msg per ms
    assert rep.messages == 900 - in_chunk


def test_recover_rejects_non_mcap(tmp_path: Path) -> None:
    f = tmp_path / "x.mcap"
    f.write_bytes(b"hello world, not an mcap file")
    rc, _ = _cli("recover", str(f), "-o", str(tmp_path / "o.mcap"))
    assert rc == 2


# ----------------------------------------------------------------------------------- merge


def test_merge_three_files_every_message_once_in_log_time_order(tmp_path: Path) -> None:
    run = tmp_path / "run"
    run.mkdir()
    _write(run / "agent-0.mcap", 1200, process="agent-0", src=0, t0=0)
    _write(run / "agent-1.mcap", 1000, process="agent-1", src=1, t0=500_000)
    n2 = _write(run / "netem.mcap", 1100, process="netem", src=2, t0=0, step=1_100_000)
    # the third one torn: only its complete chunks take part
    n2.write_bytes(n2.read_bytes()[: n2.stat().st_size * 3 // 4])
    sources = sorted(run.glob("*.mcap"))
    inputs = {p.name: [(t, lt, o) for t, lt, _pt, _s, o in read_records(p)] for p in sources}
    out = run / "all.mcap"  # inside the run folder: must not be merged into itself
    rc, text = _cli("merge", str(run), "-o", str(out))
    assert rc == 0, text
    assert "/agent-0/" in text
    got: list[tuple[str, int, dict]] = []
    with open(out, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None
        meta = {m.name: m for m in reader.iter_metadata()}
        for _s, ch, m in reader.iter_messages(log_time_order=False):  # file order
            got.append((ch.topic, m.log_time, json.loads(m.data)))
    assert {"agent-0/run", "agent-1/run", "netem/run", "agent-0/scenario", "merge"} <= set(meta)
    # every message exactly once
    expected = sorted((f"/{Path(name).stem}{t}", lt, json.dumps(o, sort_keys=True))
                      for name, recs in inputs.items() for t, lt, o in recs)
    assert sorted((t, lt, json.dumps(o, sort_keys=True)) for t, lt, o in got) == expected
    assert len(got) == sum(len(v) for v in inputs.values())
    # in log-time order, ties by source file (sorted names) then by file order
    key = [(lt, o["src"], o["k"]) for _t, lt, o in got]
    assert key == sorted(key)
    assert any(a[0] == b[0] for a, b in zip(key, key[1:], strict=False))  # ties exercised
    chans = {c.topic: c for c in summary.channels.values()}
    assert chans["/agent-1/agent/tick"].metadata["source_topic"] == "/agent/tick"


def test_merge_host_clock_aligns_agent_and_netem(tmp_path: Path) -> None:
    t0_agent, t0_netem = 50_000_000_000, 49_000_000_000
    with McapLog(tmp_path / "agent-0.mcap", metadata={"run": {"process": "agent-0",
                                                             "clock_offset_s": "0.0"}}) as log:
        log.log("/events", {"event": "ready"}, t0_agent - 10)
        log.log("/events", {"event": "started", "t0_monotonic_ns": t0_agent}, t0_agent)
        for k in range(10):
            log.log("/agent/tick", {"k": k}, k * 10_000_000)
        log.log("/loop/summary", {"event": "finished"}, t0_agent + 200_000_000)
    with McapLog(tmp_path / "netem.mcap", metadata={
            "run": {"process": "netem"},
            "netem": {"t0_monotonic_ns": str(t0_netem), "t0_unix_ns": "1"}}) as log:
        for k in range(10):
            log.log("/netem/in", {"k": k}, 1_000_000_000 + k * 10_000_000 + 5_000_000)
    rep = tools.merge_files([tmp_path], tmp_path / "m.mcap", clock="host")
    assert rep.messages_out == 23 and not rep.unknown_clock
    with open(tmp_path / "m.mcap", "rb") as fh:
        seq = [(ch.topic, m.log_time) for _s, ch, m in
               make_reader(fh).iter_messages(log_time_order=False)]
    ticks = [t for topic, t in seq if topic == "/agent-0/agent/tick"]
    netem = [t for topic, t in seq if topic == "/netem/netem/in"]
    assert ticks[0] == t0_agent and netem[0] == t0_netem + 1_005_000_000
    order = [topic for topic, _ in seq if topic != "/agent-0/events"][:-1]
    assert order[:4] == ["/agent-0/agent/tick", "/netem/netem/in"] * 2  # interleaved
    assert seq[-1] == ("/agent-0/loop/summary", t0_agent + 200_000_000)


# ------------------------------------------------------------------------------------ play


@pytest.fixture(scope="module")
def router() -> str:
    port = free_tcp_port()
    ep = tcp_endpoint(port)
    p = subprocess.Popen([sys.executable, "-m", "rpbc_dist.cli", "router", "--listen", ep],
                         stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, cwd=ROOT)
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


class _Sub:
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


def _small_file(path: Path, n: int = 40, step_ns: int = 20_000_000) -> Path:
    with McapLog(path, metadata={"run": {"process": "agent-5"}}) as log:
        for k in range(n):
            log.log("/agent/tick", {"k": k}, 3_000_000_000 + k * step_ns)
            if k % 10 == 0:
                log.log("/events", {"event": f"e{k}"}, 3_000_000_000 + k * step_ns + 1)
    return path


def _wait_count(sub: _Sub, n: int, timeout: float) -> None:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end and len(sub.got) < n:
        time.sleep(0.02)


@pytest.mark.parametrize("rate", [1.0, 2.0])
def test_play_timing_follows_the_rate(tmp_path: Path, router: str, rate: float) -> None:
    f = _small_file(tmp_path / "small.mcap")
    sub = _Sub(router, "rpbc/test-play/**")
    try:
        time.sleep(0.3)
        p = subprocess.run(
            [sys.executable, "-m", "rpbc_dist.logs.tools", "play", str(f), "--rate",
             str(rate), "--connect", router, "--prefix", "rpbc/test-play", "--topics",
             "/agent/tick", "-q"], capture_output=True, text=True, timeout=60, cwd=ROOT)
        assert p.returncode == 0, p.stdout + p.stderr
        _wait_count(sub, 40, 5.0)
    finally:
        sub.close()
    got = sub.got
    assert len(got) == 40, p.stdout
    assert {g[1] for g in got} == {"rpbc/test-play/agent-5/agent/tick"}
    assert [json.loads(g[2])["k"] for g in got] == list(range(40))
    assert got[0][3] == b"3000000000"  # original log time as attachment
    t = np.array([g[0] for g in got])
    err = np.abs(np.diff(t) - 0.020 / rate)
    assert np.percentile(err, 90) < 5e-3, err
    assert abs((t[-1] - t[0]) - 39 * 0.020 / rate) < 5e-3


def test_play_start_offset_topics_and_loop(tmp_path: Path, router: str) -> None:
    f = _small_file(tmp_path / "small.mcap", n=20, step_ns=10_000_000)
    sub = _Sub(router, "rpbc/p2/**")
    loops = {"n": 0}
    try:
        time.sleep(0.3)
        st = tools.play([f], router, rate=4.0, start_offset_s=0.1, prefix="rpbc/p2",
                        topics=["/agent-5/agent/tick"])
        assert st.published == 10 and st.loops == 1
        _wait_count(sub, 10, 5.0)
        ks = [json.loads(g[2])["k"] for g in sub.got]
        assert ks == list(range(10, 20))
        sub.got.clear()

        def stop() -> bool:
            loops["n"] += 1
            return len(sub.got) >= 25

        st = tools.play([f], router, rate=8.0, prefix="rpbc/p2", topics=["/events"],
                        loop=True, stop=stop)
        assert st.interrupted and st.loops >= 2
        _wait_count(sub, 25, 3.0)
        assert {g[1] for g in sub.got} == {"rpbc/p2/agent-5/events"}
    finally:
        sub.close()


def test_play_ctrl_c_is_clean_with_its_own_router(tmp_path: Path) -> None:
    f = _small_file(tmp_path / "small.mcap", n=50)
    p = subprocess.Popen([sys.executable, "-m", "rpbc_dist.logs.tools", "play", str(f),
                          "--loop", "--rate", "1"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, cwd=ROOT)
    assert p.stdout is not None
    line = p.stdout.readline()
    assert line.startswith("router listening on tcp/127.0.0.1:"), line
    time.sleep(1.5)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=20)
    assert p.returncode == 130, out + err
    assert "interrupted" in out and "messages published" in out
    assert "Traceback" not in err
    # the router it started is gone with it
    port = int(line.rsplit(":", 1)[1])
    with socket.socket() as so:
        assert so.connect_ex(("127.0.0.1", port)) != 0


@pytest.fixture(scope="module")
def intact_file(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, bytes]:
    f = _write(tmp_path_factory.mktemp("hyp") / "a.mcap", 600)
    return f, f.read_bytes()


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(frac=st.floats(min_value=0.0, max_value=1.0, exclude_max=True))
def test_recover_any_truncation_point(intact_file: tuple[Path, bytes], frac: float,
                                      tmp_path_factory: pytest.TempPathFactory) -> None:
    f, data = intact_file
    cut = max(1, int(frac * len(data)))
    d = tmp_path_factory.mktemp("cut")
    torn = d / "t.mcap"
    torn.write_bytes(data[:cut])
    rep = tools.recover_file(torn, d / "r.mcap")
    assert rep.lost
    assert _indexed_messages(d / "r.mcap") == _messages_of_complete_chunks(f, cut)


def test_info_merge_and_play_on_a_real_run(tmp_path_factory: pytest.TempPathFactory,
                                           router: str, tmp_path: Path) -> None:
    from test_figures import tiny_run  # tests/ is on sys.path (rootdir import mode)

    run = tiny_run(tmp_path_factory)
    rc, out = _cli("info", "--json", str(run))
    assert rc == 0
    infos = {Path(i["file"]).name: i for i in json.loads(out)}
    assert all(i["finished"] for i in infos.values())
    clocks = {t["topic"]: t["clock"] for t in infos["agent-0.mcap"]["topics"]}
    assert clocks["/agent/tick"] == "run" and clocks["/events"] == "run"  # one clock per agent file
    assert {t["clock"] for t in infos["netem.mcap"]["topics"]} == {"netem"}
    n_ticks = {a: next(t["messages"] for t in infos[f"agent-{a}.mcap"]["topics"]
                       if t["topic"] == "/agent/tick") for a in (0, 1)}
    # merge on the host clock: agents' and netem's records interleave on one timeline
    rep = tools.merge_files([run], tmp_path / "all.mcap", clock="host")
    assert rep.messages_out == sum(i["messages"] for i in infos.values())
    # play the ticks of both agents, 10x faster
    sub = _Sub(router, "rpbc/real/**")
    try:
        time.sleep(0.3)
        st = tools.play([run], router, rate=10.0, prefix="rpbc/real", topics=["/agent/tick"])
        _wait_count(sub, n_ticks[0] + n_ticks[1], 5.0)
    finally:
        sub.close()
    assert st.published == n_ticks[0] + n_ticks[1] and not st.skipped
    keys = [g[1] for g in sub.got]
    assert keys.count("rpbc/real/agent-0/agent/tick") == n_ticks[0]
    assert keys.count("rpbc/real/agent-1/agent/tick") == n_ticks[1]
    first_half = keys[: len(keys) // 2]
    assert 0.3 < first_half.count("rpbc/real/agent-0/agent/tick") / len(first_half) < 0.7
    span = sub.got[-1][0] - sub.got[0][0]
    assert span == pytest.approx((n_ticks[0] - 1) * 0.01 / 10.0, abs=0.1)
