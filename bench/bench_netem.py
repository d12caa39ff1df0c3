"""Timing of the netem router: scheduling error next to bare Zenoh latency, in one run.

Usage: ``python bench/bench_netem.py [--duration S] [--rates 600,3000] [--keep DIR]``

One Zenoh router (``python -m rpbc_dist.cli router``) on loopback; a scenario with 3 agents on a
complete graph (6 directed channels), constant delay 0.05 s, no loss.  For each total load
(default: the paper's 6 channels × 100 packets/s = 600/s, and 3000/s = 6 × 500/s):

* **bare**: this process publishes 64-byte packets (round robin over 6 keys) that it also
  subscribes to, through the same router, no netem: one-way latency = t_recv − t_send;
* **netem**: a fresh netem process (``python -m rpbc_dist.cli netem``) forwards the same
  traffic ``out`` → ``in``; reported are the netem's own scheduling error ``actual − scheduled``
  (from its ``/netem/out`` MCAP records: the time it calls ``put`` minus the due time) and the
  end-to-end extra delay seen by the subscriber, t_recv − t_send − 0.05 s (which contains two
  Zenoh hops in addition to the scheduling error).

All processes run on this machine, so ``time.monotonic_ns`` is one clock for publisher and
subscriber.  The first 0.5 s of every phase is discarded (warm-up).
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import zenoh

from rpbc_dist.logs.scan import read_metadata, read_records
from rpbc_dist.runtime.netem import query_status
from rpbc_dist.runtime.session import client_config, close_session, open_session
from rpbc_dist.schemas import keys

PY = sys.executable
DELAY_S = 0.05
WARMUP_S = 0.5
PKT = struct.Struct("<QII")  # t_send_ns, counter, channel index
PAYLOAD_LEN = 64
CHANNELS = [(0, 1), (1, 0), (0, 2), (2, 0), (1, 2), (2, 1)]

SCENARIO = f"""\
name: bench-netem
seed: 7
network:
  rate_hz: 100
  default: {{delay: {{kind: constant, value_s: {DELAY_S}}}, loss: {{kind: none}}}}
graph: {{topology: complete}}
agents:
  - {{id: 0, kind: point_mass, control_rate_hz: 100, z0: [0, 0]}}
  - {{id: 1, kind: point_mass, control_rate_hz: 100, z0: [1, 0]}}
  - {{id: 2, kind: point_mass, control_rate_hz: 100, z0: [0, 1]}}
"""


def _pct(vals: list[float], q: float) -> float:
    s = sorted(vals)
    return s[min(len(s) - 1, max(0, int(round(q * (len(s) - 1)))))]


def _fmt(vals: list[float]) -> str:
    if not vals:
        return "no samples"
    return (
        f"p50 {_pct(vals, 0.5) * 1e3:6.3f}  p99 {_pct(vals, 0.99) * 1e3:6.3f}  "
        f"max {max(vals) * 1e3:7.3f} ms  (n={len(vals)})"
    )


class _Receiver:
    """Subscriber callback: (t_recv − t_send) per packet, after the warm-up."""

    def __init__(self) -> None:
        self.lat: list[float] = []
        self.count = 0
        self.t_keep_ns = 0

    def __call__(self, sample: zenoh.Sample) -> None:
        t = time.monotonic_ns()
        t_send, _n, _c = PKT.unpack_from(sample.payload.to_bytes())
        self.count += 1
        if t_send >= self.t_keep_ns:
            self.lat.append((t - t_send) * 1e-9)


def _drive(pubs: list[zenoh.Publisher], rate: float, duration: float) -> int:
    """Publish round robin over ``pubs`` at ``rate`` packets/s for ``duration`` s."""
    pad = bytes(PAYLOAD_LEN - PKT.size)
    period_ns = int(1e9 / rate)
    t0 = time.monotonic_ns()
    n_total = int(rate * duration)
    for i in range(n_total):
        due = t0 + i * period_ns
        now = time.monotonic_ns()
        if due > now:
            time.sleep((due - now) * 1e-9)
        k = i % len(pubs)
        pubs[k].put(PKT.pack(time.monotonic_ns(), i, k) + pad)
    return n_total


def _bare(
    session: zenoh.Session, sub_session: zenoh.Session, run: str, rate: float, duration: float
) -> list[float]:
    rx = _Receiver()
    sub = sub_session.declare_subscriber(f"rpbc/{run}/bench/bare/*", rx)
    pubs = [
        session.declare_publisher(
            f"rpbc/{run}/bench/bare/{k}",
            express=True,
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        for k in range(len(CHANNELS))
    ]
    time.sleep(0.3)
    rx.t_keep_ns = time.monotonic_ns() + int(WARMUP_S * 1e9)
    n = _drive(pubs, rate, duration)
    t_end = time.monotonic() + 2.0
    while rx.count < n and time.monotonic() < t_end:
        time.sleep(0.02)
    for p in pubs:
        p.undeclare()
    sub.undeclare()
    if rx.count < n:
        print(f"  warning: bare phase received {rx.count}/{n}", file=sys.stderr)
    return rx.lat


def _netem(
    session: zenoh.Session,
    sub_session: zenoh.Session,
    endpoint: str,
    scen: Path,
    out: Path,
    run: str,
    rate: float,
    duration: float,
    extra_args: list[str],
) -> tuple[list[float], list[float], int, int, dict[str, Any] | None]:
    """One netem phase → (netem errors, e2e extra delays, sent, received, final status)."""
    out.mkdir(parents=True, exist_ok=True)
    proc = subprocess.Popen(
        [
            PY,
            "-m",
            "rpbc_dist.cli",
            "netem",
            str(scen),
            "--connect",
            endpoint,
            "--run",
            run,
            "-o",
            str(out),
            "--insecure",  # the bench's own publishers carry no run credentials
            *extra_args,
        ],
        stdout=subprocess.PIPE,
        stderr=open(out / "netem.stderr", "wb"),
        text=True,
    )
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        if "netem ready" not in line:
            raise RuntimeError(f"netem did not start: {line!r}")
        rx = _Receiver()
        sub = sub_session.declare_subscriber(f"rpbc/{run}/in/*/*", rx)
        pubs = [
            session.declare_publisher(
                keys.out_key(run, s, d),
                express=True,
                congestion_control=zenoh.CongestionControl.BLOCK,
            )
            for s, d in CHANNELS
        ]
        time.sleep(0.3)
        rx.t_keep_ns = time.monotonic_ns() + int(WARMUP_S * 1e9)
        t_keep = time.monotonic_ns()
        n = _drive(pubs, rate, duration)
        t_end = time.monotonic() + DELAY_S + 3.0
        while rx.count < n and time.monotonic() < t_end:
            time.sleep(0.02)
        for p in pubs:
            p.undeclare()
        sub.undeclare()
        status = query_status(session, run, timeout_s=2.0)
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    # netem-local time of t_keep: its t0 is in the metadata (same host, same monotonic clock)
    t0 = int(read_metadata(out / "netem.mcap")["netem"]["t0_monotonic_ns"])
    keep_s = (t_keep - t0) * 1e-9 + WARMUP_S
    errs = [
        o["error_s"]
        for _t, _l, _p, _s, o in read_records(out / "netem.mcap", {"/netem/out"})
        if o["t_in"] >= keep_s
    ]
    extra = [x - DELAY_S for x in rx.lat]
    return errs, extra, n, rx.count, status


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=8.0, help="seconds per phase (default 8)")
    ap.add_argument("--rates", default="600,3000", help="total packets/s, comma separated")
    ap.add_argument("--keep", type=Path, default=None, help="keep the netem MCAP files here")
    ap.add_argument(
        "--netem-arg",
        action="append",
        default=[],
        help="extra argument for the netem process (repeatable), e.g. --express",
    )
    args = ap.parse_args(argv)
    rates = [float(r) for r in args.rates.split(",") if r]
    tmp = tempfile.TemporaryDirectory(prefix="bench_netem_")
    base = args.keep if args.keep is not None else Path(tmp.name)
    base.mkdir(parents=True, exist_ok=True)
    scen = base / "scenario.yaml"
    scen.write_text(SCENARIO)
    router = subprocess.Popen(
        [PY, "-m", "rpbc_dist.cli", "router"],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    session = sub_session = None
    try:
        assert router.stdout is not None
        endpoint = router.stdout.readline().strip()
        session = open_session(client_config(endpoint), deadline_s=10)
        sub_session = open_session(client_config(endpoint), deadline_s=10)
        print(
            f"bench_netem: router {endpoint}, {len(CHANNELS)} channels, constant delay "
            f"{DELAY_S * 1e3:g} ms, {PAYLOAD_LEN}-byte packets, {args.duration:g} s per phase, "
            f"{os.cpu_count()} CPUs"
        )
        for rate in rates:
            run = f"bench{int(rate)}"
            bare = _bare(session, sub_session, run, rate, args.duration)
            errs, extra, sent, got, status = _netem(
                session,
                sub_session,
                endpoint,
                scen,
                base / run,
                run,
                rate,
                args.duration,
                args.netem_arg,
            )
            print(f"  => load {rate:g} packets/s ({rate / len(CHANNELS):g}/s per channel)")
            print(f"  bare Zenoh one-way (pub→router→sub)   {_fmt(bare)}")
            print(f"  netem error actual−scheduled          {_fmt(errs)}")
            print(f"  netem end-to-end extra (rx−tx−{DELAY_S:g})   {_fmt(extra)}")
            if status is not None:
                de = status["delay_error"]
                print(
                    f"  netem's own status (histogram, incl. warm-up): p50 "
                    f"{de['p50_s'] * 1e3:.3f}  p99 {de['p99_s'] * 1e3:.3f}  max "
                    f"{de['max_s'] * 1e3:.3f} ms  (n={de['n']})"
                )
            mean = f"{statistics.fmean(errs) * 1e3:.3f} ms" if errs else "n/a"
            print(f"  delivered {got}/{sent}; netem error mean {mean}\n")
            sys.stdout.flush()
    finally:
        for z in (session, sub_session):
            if z is not None:
                close_session(z)
        router.send_signal(signal.SIGTERM)
        try:
            router.wait(10)
        except subprocess.TimeoutExpired:
            router.kill()
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    threading.current_thread().name = "bench"
    sys.exit(main())
