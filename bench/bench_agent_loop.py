"""Agent loop cost and lateness with and without MCAP logging, in one run.

Usage: ``python bench/bench_agent_loop.py [--duration S]``.  Prints:

1. the in-process cost of one Panda control tick of the paper scenario (agent core +
   :class:`AgentLogger` writing to a real :class:`McapLog`) with logging on and off,
   interleaved in blocks so that machine noise hits both alike, and the ratio;
2. the wall-clock loop lateness (p50/p99) and deadline misses of real agent processes of the
   paper scenario (``rpbc-dist run``, real router and netem) with and without the per-tick
   state log (``--no-state-log``).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from rpbc_dist.agent_proc.core import AgentCore
from rpbc_dist.logs.agent_layout import AgentLogger
from rpbc_dist.logs.writer import McapLog
from rpbc_dist.runtime.experiment import run_experiment
from rpbc_dist.schemas.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "rpbc_dist" / "data" / "scenarios" / "paper.yaml"


def tick_costs(blocks: int = 20, block: int = 500) -> tuple[float, float]:
    s = load_scenario(PAPER)
    with tempfile.TemporaryDirectory() as tmp:
        cores = {on: AgentCore(s, 0) for on in (True, False)}
        log = McapLog(Path(tmp) / "a.mcap")
        alog = AgentLogger(log, cores[True])
        cost = {True: [], False: []}
        n = {True: 0, False: 0}
        for b in range(blocks):
            for on in (True, False) if b % 2 == 0 else (False, True):
                core = cores[on]
                t0 = time.perf_counter()
                for _ in range(block):
                    rec = core.control_tick()
                    if on:
                        alog.state(n[on] * 1_000_000, n[on], rec)
                    n[on] += 1
                cost[on].append((time.perf_counter() - t0) / block * 1e6)
        log.close()
    return float(np.median(cost[True])), float(np.median(cost[False]))


def caller_cost(n: int = 20000) -> float:
    """µs of one AgentLogger.state() call (what the control loop itself pays)."""
    s = load_scenario(PAPER)
    core = AgentCore(s, 0)
    with tempfile.TemporaryDirectory() as tmp:
        log = McapLog(Path(tmp) / "a.mcap")
        alog = AgentLogger(log, core)
        rec = core.control_tick()
        t0 = time.perf_counter()
        for k in range(n):
            alog.state(k * 1_000_000, k, rec)
        cost = (time.perf_counter() - t0) / n * 1e6
        log.close()
    return cost


def lateness(duration: float) -> dict[str, dict]:
    s = load_scenario(PAPER)
    out = {}
    for label, extra in (("state log on", []), ("state log off", ["--no-state-log"])):
        with tempfile.TemporaryDirectory() as tmp:
            sm, _ = run_experiment(
                PAPER,
                s,
                Path(tmp),
                duration_s=duration,
                live=False,
                agent_args={a.id: extra for a in s.agents},
            )
        out[label] = sm["loop"]
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=20.0)
    args = ap.parse_args()
    on, off = tick_costs()
    caller = caller_cost()
    print("1. Panda control tick, in-process (median of interleaved blocks)")
    print(f"   with AgentLogger -> McapLog : {on:8.1f} us")
    print(f"   without logging             : {off:8.1f} us")
    print(
        f"   logging adds (end to end)   : {100 * (on / off - 1):8.1f} %   "
        f"(includes the writer thread sharing the GIL)"
    )
    print(
        f"   AgentLogger.state() call    : {caller:8.1f} us = {100 * caller / off:.1f} % of a "
        f"tick   (target <= 5 %)"
    )
    print(f"2. real processes, paper scenario, {args.duration:g} s each")
    res = lateness(args.duration)
    print(
        f"   {'agent':>6s} {'':14s} {'p50 [us]':>10s} {'p99 [us]':>10s} {'misses':>8s} "
        f"{'miss %':>7s}"
    )
    for label, loop in res.items():
        for aid, lp in loop.items():
            print(
                f"   {aid:>6s} {label:14s} {lp['lateness_p50_us']:10.1f} "
                f"{lp['lateness_p99_us']:10.1f} {lp['misses']:8d} "
                f"{100 * lp['miss_fraction']:7.2f}"
            )


if __name__ == "__main__":
    main()
