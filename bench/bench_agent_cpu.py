"""Where an agent process spends its CPU: thread CPU time per call of the loop's parts.

Usage: ``python bench/bench_agent_cpu.py [--agents 4] [--rates 1000,100] [--duration 15]``

Runs ``rpbc-dist run`` of a point-mass ring (the capacity bench's scenario:
``bench_capacity.scenario_yaml``) per control rate, with a probe in agent 0 only: a
``sitecustomize`` module on ``PYTHONPATH`` (nothing in the package changes) wraps the loop's
parts and accumulates the **CPU time of the calling thread** (``time.thread_time_ns``, so time
spent waiting for the GIL or a core is not counted) per call.  Printed per part: calls, µs per
call and µs per network tick (100 Hz); parts nest (a network tick contains the period's finish,
consume, encode, …), so the rows do not add up.  ``_on_packet`` and ``decode`` run in the Zenoh
callback thread, the rest in the control loop.  The probe's own cost (two clock reads per
call, ≈ 0.2 µs) is included.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_capacity import scenario_yaml  # noqa: E402

PROBE = r"""
import atexit, builtins, json, os, sys, time
_OUT = os.environ.get("RPBC_CPU_PROBE")
_ME = open(f"/proc/{os.getpid()}/cmdline", "rb").read().split(b"\0")
if _OUT and b"agent" in _ME and b"--id" in _ME and _ME[_ME.index(b"--id") + 1] == b"0":
    acc = {}
    clock = time.thread_time_ns

    def _timed(key, f):
        def w(*a, **k):
            t0 = clock()
            try:
                return f(*a, **k)
            finally:
                s = acc.setdefault(key, [0, 0])
                s[0] += 1
                s[1] += clock() - t0
        return w

    def _patch():
        from rpbc_dist.agent_proc.core import AgentCore
        from rpbc_dist.logs.agent_layout import AgentLogger
        from rpbc_dist.runtime import agent as A
        from rpbc_dist.runtime.loopstats import LoopStats
        from rpbc_dist.wvm.cmm import Cmm
        from rpbc_dist.wvm.edge import EdgeSide
        for cls, names in (
            (A.AgentProcess, ("_network_tick", "_on_packet", "_update_status")),
            (AgentCore, ("control_tick", "finish_period", "consume", "receive")),
            (Cmm, ("_refold",)),
            (EdgeSide, ("finish_period", "consume")),
            (AgentLogger, ("state", "tick", "tx", "rx", "flush_states")),
            (LoopStats, ("tick",)),
        ):
            for n in names:
                setattr(cls, n, _timed(f"{cls.__name__}.{n}", getattr(cls, n)))
        for n in ("encode", "decode"):
            setattr(A, n, _timed(n, getattr(A, n)))

    _orig = builtins.__import__
    _done = []

    def _import(name, *a, **k):
        m = _orig(name, *a, **k)
        mods = sys.modules
        if not _done and hasattr(mods.get("rpbc_dist.runtime.agent"), "AgentProcess"):
            _done.append(1)
            _patch()
        return m

    builtins.__import__ = _import
    atexit.register(lambda: open(_OUT, "w").write(json.dumps(acc)))
"""

PARTS = [
    ("AgentProcess._network_tick", "network tick (all of it)"),
    ("AgentCore.finish_period", "  close the period: compress, book, packets"),
    ("EdgeSide.finish_period", "    one edge side's part"),
    ("AgentCore.consume", "  take the due slots, refold the coupling"),
    ("Cmm._refold", "    refold"),
    ("encode", "  encode + HMAC (per packet)"),
    ("AgentCore.receive", "  hand a packet to its edge (per packet)"),
    ("AgentLogger.tick", "  log the period"),
    ("AgentLogger.tx", "  log a sent packet"),
    ("AgentLogger.rx", "  log a received packet"),
    ("AgentCore.control_tick", "control tick"),
    ("AgentLogger.state", "log a control tick's state"),
    ("LoopStats.tick", "deadline statistics"),
    ("AgentProcess._update_status", "status (every 0.5 s)"),
    ("AgentProcess._on_packet", "Zenoh callback: a received packet (all of it)"),
    ("decode", "  decode + validate + HMAC"),
]


def run_one(n: int, rate: int, duration: float, tmp: Path) -> dict[str, list[int]]:
    """One run with the probe in agent 0; its {part: [calls, thread ns]}."""
    (tmp / "probe").mkdir(exist_ok=True)
    (tmp / "probe" / "sitecustomize.py").write_text(PROBE)
    scen = tmp / f"ring_{n}_{rate}.yaml"
    scen.write_text(scenario_yaml(n, rate, duration))
    out = tmp / f"probe_{rate}.json"
    env = dict(os.environ, RPBC_CPU_PROBE=str(out))
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(tmp / "probe"), env.get("PYTHONPATH")]))
    cmd = [
        sys.executable,
        "-m",
        "rpbc_dist.cli",
        "run",
        str(scen),
        "-q",
        "-o",
        str(tmp / f"r{rate}"),
    ]
    # exit 1 (not converged in a short run) is still a measured run; no probe file is not
    proc = subprocess.run(cmd, env=env, stdout=subprocess.DEVNULL, timeout=duration + 120)
    if not out.exists():
        raise RuntimeError(f"the run wrote no probe data (exit {proc.returncode})")
    return json.loads(out.read_text())


def main(argv: list[str] | None = None) -> int:
    """Run and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--agents", type=int, default=4)
    ap.add_argument("--rates", default="1000,100", help="control rates [Hz], comma separated")
    ap.add_argument("--duration", type=float, default=15.0, help="run length [s]")
    args = ap.parse_args(argv)
    rates = [int(r) for r in args.rates.split(",") if r]
    with tempfile.TemporaryDirectory(prefix="bench_agent_cpu_") as d:
        res = {r: run_one(args.agents, r, args.duration, Path(d)) for r in rates}
    print(
        f"bench_agent_cpu: agent 0 of a {args.agents}-agent point-mass ring, 100 Hz network, "
        f"{args.duration:g} s; thread CPU time per call [µs] and per network tick [µs]"
    )
    head = "".join(f"{f'{r} Hz: calls':>14s} {'us/call':>8s} {'us/net tick':>11s}" for r in rates)
    print(f"{'part':48s}{head}")
    for key, label in PARTS:
        cells = ""
        for r in rates:
            calls, ns = res[r].get(key, [0, 0])
            periods = max(1, res[r].get("AgentProcess._network_tick", [1, 0])[0])
            per = ns / 1e3 / calls if calls else 0.0
            cells += f"{calls:14d} {per:8.1f} {ns / 1e3 / periods:11.1f}"
        print(f"{label:48s}{cells}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
