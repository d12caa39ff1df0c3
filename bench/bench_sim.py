"""In-process (virtual-time) speed of the shipped scenarios, single core.

Usage: ``python bench/bench_sim.py [--duration S] [--repeats N]``.  Prints min / median / max
over N repeats (default 3) of, from one run:

* the consensus scenario (5 point masses, 1 kHz control): simulated seconds per wall second;
* the paper scenario (Panda at 1 kHz, two diff-drive robots at 100 Hz, navigation coupling):
  simulated seconds per wall second;
* one Panda control tick of the paper scenario in µs — ``AgentCore.control_tick``: plant read,
  task state, CMM with both navigation-coupled edges *started* (the state after 2 s of the
  scenario, so the coupling's Newton solve runs on every tick), control law, plant step — next
  to the bare pinocchio dynamics cost (one RNEA + one ABA on the same model), measured
  alternately in the same repeat; the ratio is taken per repeat;
* the paper scenario with MCAP logging (``rpbc-dist sim`` default), once, for comparison.

Speeds are given per wall second and per CPU second of the benchmark process (the latter is
less sensitive to other load on a shared machine).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

from rpbc_dist.runner.sim import simulate
from rpbc_dist.schemas.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SC = ROOT / "rpbc_dist" / "data" / "scenarios"


def speed(path: Path, duration: float, mcap: bool = False) -> tuple[float, float]:
    """(simulated s per wall s, simulated s per CPU s of this process)."""
    s = load_scenario(path)
    with tempfile.TemporaryDirectory() as tmp:
        t0, c0 = time.perf_counter(), time.process_time()
        simulate(s, duration, mcap_dir=Path(tmp) if mcap else None)
        return duration / (time.perf_counter() - t0), duration / (time.process_time() - c0)


def panda_core():
    """The Panda's AgentCore after 2 s of the paper scenario (both edges started)."""
    res = simulate(load_scenario(SC / "paper.yaml"), 2.0)
    core = res.agents[0]
    assert all(e.started for e in core.edges.values())
    return core


def tick_vs_bare(core, n: int = 3000, chunks: int = 5) -> tuple[float, float]:
    """(µs per core.control_tick, µs per bare rnea + aba), alternating in chunks of n/chunks so
    that both see the same machine load."""
    model = core.plant.model
    data = model.createData()
    q = core.plant.q.copy()
    v = core.plant.dq.copy()
    a = np.zeros(model.nv)
    tick = bare = 0.0
    m = n // chunks
    for _ in range(chunks):
        t0 = time.perf_counter()
        for _ in range(m):
            core.control_tick()
        t1 = time.perf_counter()
        for _ in range(m):
            pin.rnea(model, data, q, v, a)
            pin.aba(model, data, q, v, a)
        t2 = time.perf_counter()
        tick += t1 - t0
        bare += t2 - t1
    return tick / (m * chunks) * 1e6, bare / (m * chunks) * 1e6


def _fmt(xs: list[float]) -> str:
    return f"{min(xs):8.1f} {statistics.median(xs):8.1f} {max(xs):8.1f}"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=20.0, help="simulated seconds per run")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    d = args.duration
    cons, paper, cons_cpu, paper_cpu, tick, bare, ratio = [], [], [], [], [], [], []
    core = panda_core()
    for _ in range(args.repeats):
        w, c = speed(SC / "point_mass_consensus.yaml", d)
        cons.append(w)
        cons_cpu.append(c)
        w, c = speed(SC / "paper.yaml", d)
        paper.append(w)
        paper_cpu.append(c)
        t, b = tick_vs_bare(core)
        tick.append(t)
        bare.append(b)
        ratio.append(t / b)
    paper_log = speed(SC / "paper.yaml", min(d, 10.0), mcap=True)[0]
    print(f"{args.repeats} repeats, {d:g} s simulated per run")
    print(f"{'figure':56s} {'min':>8s} {'median':>8s} {'max':>8s}  target")
    print(f"{'consensus (5 point masses, 1 kHz): sim s / wall s':56s} {_fmt(cons)}  >= 20")
    print(f"{'consensus: sim s / CPU s of the process':56s} {_fmt(cons_cpu)}")
    print(f"{'paper scenario: sim s / wall s':56s} {_fmt(paper)}  >= 20")
    print(f"{'paper scenario: sim s / CPU s of the process':56s} {_fmt(paper_cpu)}")
    print(f"{'Panda control tick, paper, edges started [us]':56s} {_fmt(tick)}")
    print(f"{'bare pinocchio rnea + aba, same repeats [us]':56s} {_fmt(bare)}")
    print(f"{'ratio tick / bare (per repeat)':56s} {_fmt(ratio)}")
    print(f"{'paper scenario with MCAP logs: sim s / wall s (once)':56s} {paper_log:8.1f}")


if __name__ == "__main__":
    main()
