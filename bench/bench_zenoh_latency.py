"""Benchmark: bare Zenoh one-way latency through the Python router, and McapLog.log cost.

Run::

    python bench/bench_zenoh_latency.py [--n 3000] [--rate 1000]

Layout: ``python -m rpbc_dist.cli router`` (router mode, loopback, free port) + a receiver *process*
+ this process as sender, both Zenoh clients — the same layout as the distributed runtime.
Each packet is a real :class:`WavePacket` (dim 3, 58 bytes) stamped with
``time.monotonic_ns()`` at ``put``; the receiver stamps it again in its subscriber callback.
CLOCK_MONOTONIC is system-wide on Linux, so the two processes' clocks agree and the difference
is the one-way latency (encode → client → router → client → callback → decode).

Then the caller-side cost of :meth:`McapLog.log` (what a 1 kHz control loop pays): a tight loop,
and a loop paced at 1 kHz while the writer thread works concurrently (GIL contention included).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from rpbc_dist.logs.writer import McapLog
from rpbc_dist.runtime.session import client_config, close_session, open_session
from rpbc_dist.schemas import keys
from rpbc_dist.schemas.packet import WavePacket, decode, encode, packet_energy, run_tag

RUN = "bench"
T_N = 0.01


def _pct(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, max(0, math.ceil(q / 100 * len(s)) - 1))]


def _summary(xs: list[float]) -> dict[str, float]:
    return {
        "n": len(xs),
        "p50": _pct(xs, 50),
        "p90": _pct(xs, 90),
        "p99": _pct(xs, 99),
        "p99.9": _pct(xs, 99.9),
        "max": max(xs),
        "mean": statistics.fmean(xs),
    }


def receiver(endpoint: str, n: int, timeout_s: float) -> None:
    """Child process: collect one-way latencies, print them as JSON on stdout."""
    s = open_session(client_config(endpoint), deadline_s=10)
    tag = run_tag(RUN)
    lat_us: list[float] = []
    seqs: list[int] = []
    done = threading.Event()

    def on_sample(sample) -> None:  # type: ignore[no-untyped-def]
        t = time.monotonic_ns()
        p = decode(sample.payload.to_bytes(), run_tag=tag, src=1, dst=2, dim=3, period_s=T_N)
        if p.seq == 0xFFFFFFFF:  # end marker
            done.set()
            return
        lat_us.append((t - p.t_send_ns) / 1e3)
        seqs.append(p.seq)

    sub = s.declare_subscriber(keys.in_key(RUN, 2, 1), on_sample)
    print("ready", flush=True)
    done.wait(timeout_s)
    sub.undeclare()
    print(json.dumps({"lat_us": lat_us, "seqs": seqs}), flush=True)
    if not close_session(s):
        import os

        os._exit(0)


def zenoh_latency(endpoint: str, n: int, rate: float, express: bool) -> dict[str, float]:
    rx = subprocess.Popen(
        [sys.executable, __file__, "--role", "recv", "--endpoint", endpoint, "--n", str(n)],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert rx.stdout is not None
    assert rx.stdout.readline().strip() == "ready"
    s = open_session(client_config(endpoint), deadline_s=10)
    tag = run_tag(RUN)
    try:
        pub = s.declare_publisher(keys.in_key(RUN, 2, 1), express=express)
        t_end = time.monotonic() + 10
        while not pub.matching_status.matching and time.monotonic() < t_end:
            time.sleep(0.01)
        time.sleep(0.2)
        wave = (0.1, -0.2, 0.3)
        e = packet_energy(wave, T_N)
        period = 1.0 / rate
        nxt = time.monotonic()
        for seq in range(n):
            pub.put(encode(WavePacket(tag, 1, 2, seq, time.monotonic_ns(), seq, wave, e)))
            nxt += period
            d = nxt - time.monotonic()
            if d > 0:
                time.sleep(d)
        time.sleep(0.3)
        for _ in range(5):  # end marker (repeat: the channel is best effort)
            pub.put(encode(WavePacket(tag, 1, 2, 0xFFFFFFFF, 0, 0, wave, e)))
            time.sleep(0.05)
        out, _ = rx.communicate(timeout=30)
        pub.undeclare()
    finally:
        close_session(s)
    data = json.loads(out.strip().splitlines()[-1])
    lat = data["lat_us"]
    res = _summary(lat)
    missing = sorted(set(range(n)) - set(data["seqs"]))
    worst = sorted(zip(lat, data["seqs"], strict=True))[-5:]
    print(
        f"   missing seqs {missing[:10]}{'…' if len(missing) > 10 else ''}; "
        f"worst (µs, seq) {[(round(a), b) for a, b in worst]}",
        flush=True,
    )
    res["lost"] = n - len(lat)
    return res


def mcaplog_cost(path: Path, n_tight: int = 100_000, seconds_paced: float = 3.0) -> dict:
    """Caller-side cost of McapLog.log in µs."""
    clock = time.perf_counter_ns
    log = McapLog(path, metadata={"bench": {"what": "mcaplog cost"}})
    rec = {
        "k": 0,
        "t": 0.0,
        "z": [0.1, 0.2, 0.3],
        "r": [0.0, 0.0, 0.0],
        "tau": [1.0, 2.0, 3.0],
        "e_sent": 1.0,
        "e_used": 0.5,
        "mode": "run",
    }
    tight: list[float] = []
    for i in range(n_tight):
        r = dict(rec, k=i)
        t0 = clock()
        log.log("/agent/state", r, i, sequence=i)
        tight.append((clock() - t0) / 1e3)
    log.flush(60)
    paced: list[float] = []
    overshoot: list[float] = []
    nxt = time.monotonic()
    i = 0
    t_stop = nxt + seconds_paced
    while nxt < t_stop:
        r = dict(rec, k=i)
        t0 = clock()
        log.log("/agent/state", r, time.time_ns(), sequence=i)
        paced.append((clock() - t0) / 1e3)
        i += 1
        nxt += 0.001
        d = nxt - time.monotonic()
        if d > 0:
            time.sleep(d)
        overshoot.append(max(0.0, (time.monotonic() - nxt) * 1e6))
    t0 = time.monotonic()
    log.close()
    close_s = time.monotonic() - t0
    baseline: list[float] = []  # the same paced loop without logging
    nxt = time.monotonic()
    t_stop = nxt + seconds_paced
    while nxt < t_stop:
        r = dict(rec, k=i)
        nxt += 0.001
        d = nxt - time.monotonic()
        if d > 0:
            time.sleep(d)
        baseline.append(max(0.0, (time.monotonic() - nxt) * 1e6))
    return {
        "tight_us": _summary(tight),
        "paced_1kHz_us": _summary(paced),
        "paced_wakeup_late_us": _summary(overshoot),
        "baseline_wakeup_late_us": _summary(baseline),
        "stats": log.stats(),
        "close_s": close_s,
        "file_bytes": path.stat().st_size,
    }


def _fmt(d: dict[str, float], unit: str) -> str:
    return (
        f"p50 {d['p50']:.1f} {unit}  p90 {d['p90']:.1f}  p99 {d['p99']:.1f}  "
        f"p99.9 {d['p99.9']:.1f}  max {d['max']:.1f}  (n={int(d['n'])})"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--role", default="main", choices=["main", "recv"])
    ap.add_argument("--endpoint", default="")
    ap.add_argument("--n", type=int, default=3000, help="packets per latency run")
    ap.add_argument("--rate", type=float, default=1000.0, help="packets per second")
    ap.add_argument("--json", action="store_true", help="print raw results as JSON")
    args = ap.parse_args()
    if args.role == "recv":
        receiver(args.endpoint, args.n, timeout_s=args.n / 100 + 60)
        return

    router = subprocess.Popen(
        [sys.executable, "-m", "rpbc_dist.cli", "router"], stdout=subprocess.PIPE, text=True
    )
    assert router.stdout is not None
    endpoint = router.stdout.readline().strip()
    results: dict[str, object] = {"endpoint": endpoint}
    try:
        for express in (True, False):
            r = zenoh_latency(endpoint, args.n, args.rate, express)
            results[f"zenoh_express_{express}"] = r
            print(
                f"zenoh one-way via router, express={express!s:5}, {args.rate:g}/s: "
                f"{_fmt(r, 'µs')}  lost {r['lost']}",
                flush=True,
            )
    finally:
        router.terminate()
        router.wait(10)
    with tempfile.TemporaryDirectory() as d:
        m = mcaplog_cost(Path(d) / "bench.mcap")
    results["mcaplog"] = m
    print(f"McapLog.log caller cost, tight loop:  {_fmt(m['tight_us'], 'µs')}")
    print(f"McapLog.log caller cost, 1 kHz loop:  {_fmt(m['paced_1kHz_us'], 'µs')}")
    print(f"1 kHz loop wake-up lateness (logging on): {_fmt(m['paced_wakeup_late_us'], 'µs')}")
    print(f"1 kHz loop wake-up lateness (no logging): {_fmt(m['baseline_wakeup_late_us'], 'µs')}")
    print(
        f"McapLog stats {m['stats']}, close {m['close_s'] * 1e3:.0f} ms, "
        f"{m['file_bytes'] / 1e6:.1f} MB"
    )
    if args.json:
        print(json.dumps(results))


if __name__ == "__main__":
    main()
