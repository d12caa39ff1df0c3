"""Scale of the in-process runner: the vector engine from 5 to 1000 agents.

Usage: ``python bench/bench_scale.py [--repeats R] [--duration S] [--logs]``.

Point masses, 1 kHz control, 100 Hz network, random-walk delays 0.2–0.4 s (|dT/dt| ≤ 0.5),
5 % Bernoulli loss, consensus.  For each case: simulated seconds per wall second
(min / median / max over R runs), the cost per agent-tick [µs] (wall time / (agents × control
ticks)), and, measured in the same process between the runs, the *vectorized lower bound*: a
bare array loop of the same point-mass wave coupling (all agents in one (N, 2) array, edges as
index arrays, a constant delay line, the reservoir bound, no loss, no playout, no ledgers, no
statistics) — what any engine with per-tick numpy calls costs at least.  Also: set-up time of
the 1000-ring (scenario validation, engine construction), and the per-agent runner at N = 5
and 64 for comparison.  ``--logs``: N = 5, 64 and 1000 with MCAP logs (the vector engine writes
the per-agent runner's records) against the same runs without logs.

Targets (issue 10): N = 1000 ≥ 5× real time without logs, ≥ 2.5× with logs; N = 64 ≥ 30×;
N = 5 consensus ≥ 50×; complete graph of 64 ≥ 1×; set-up of the 1000-ring < 1 s.
"""

from __future__ import annotations

import argparse
import math
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from rpbc_dist.runner.sim import simulate
from rpbc_dist.runner.vector import VectorSim
from rpbc_dist.runner.vector_logs import VecLogs
from rpbc_dist.schemas.scenario import Scenario, load_scenario, parse_scenario

ROOT = Path(__file__).resolve().parents[1]


def scenario(n: int, topology: str = "ring", duration: float = 10.0) -> Scenario:
    """The benchmark scenario: n point masses on a circle of 0.3 m, consensus."""
    agents = [
        {
            "id": k,
            "kind": "point_mass",
            "dim": 2,
            "control_rate_hz": 1000,
            "eta": 1.0,
            "gamma": 1.0,
            "z0": [0.3 * math.cos(2 * math.pi * k / n), 0.3 * math.sin(2 * math.pi * k / n)],
        }
        for k in range(n)
    ]
    delay = {"kind": "random_walk", "min_s": 0.2, "max_s": 0.4, "max_slope": 0.5}
    doc = {
        "name": f"{topology}{n}",
        "seed": 7,
        "duration_s": duration,
        "network": {
            "rate_hz": 100,
            "default": {"delay": delay, "loss": {"kind": "bernoulli", "p": 0.05}},
        },
        "cmm": {"reconstruction": "wvm"},
        "coupling": {"kind": "quadratic"},
        "graph": {"topology": topology, "K": 1.5, "b": 1.0},
        "formation": {"kind": "consensus"},
        "agents": agents,
    }
    return parse_scenario(doc)


def lower_bound_us(n: int, topology: str, periods: int = 200) -> float:
    """µs per agent-tick of the bare vectorized coupling loop (see the module docstring)."""
    if topology == "ring":
        src = np.r_[np.arange(n), np.arange(n)]
        dst = np.r_[(np.arange(n) + 1) % n, (np.arange(n) - 1) % n]
    else:
        src, dst = (a.ravel() for a in np.meshgrid(np.arange(n), np.arange(n), indexing="ij"))
        keep = src != dst
        src, dst = src[keep], dst[keep]
    E, M, lag = src.size, 10, 30
    b, K, dt, lam = 1.0, 1.5, 1e-3, 1.0
    sig = np.where(src < dst, 1.0, -1.0)[:, None]
    ang = 2 * np.pi * np.arange(n) / n
    Z = np.c_[0.3 * np.cos(ang), 0.3 * np.sin(ang)]
    V = np.zeros_like(Z)
    line = np.zeros((lag, E, 2))  # waves in flight, a constant delay of `lag` periods
    s_in = np.zeros((E, 2))
    arrived, used = np.zeros(E), np.zeros(E)
    t0 = time.perf_counter()
    for k in range(periods):
        C = -sig * math.sqrt(2 * b) * s_in / (b + K)
        A = K / (b + K)
        g = np.zeros_like(Z)
        h = np.zeros_like(Z)
        np.add.at(g, src, K * (A - 1.0))
        np.add.at(h, src, K * C)
        rows = np.empty((M, n, 2))
        for m in range(M):
            r = V + lam * Z
            rows[m] = r
            tau = g * r + h
            V = V + (tau - 2.0 * V) * dt
            Z = Z + V * dt
        x = rows.sum(axis=0)[src] / M
        rs = A * x + C
        s_out = sig * (b * rs - K * (rs - x)) / math.sqrt(2 * b)
        line[k % lag] = s_out
        e_out = 0.5 * np.einsum("ij,ij->i", s_out, s_out) * 0.01
        arrived += e_out
        s = line[(k + 1) % lag]
        e = 0.5 * np.einsum("ij,ij->i", s, s) * 0.01
        over = e > arrived + 0.2 - used
        s = np.where(over[:, None], 0.0, s)
        used += np.where(over, 0.0, e)
        s_in = s
    return (time.perf_counter() - t0) / (periods * M * n) * 1e6


CPU: list[float] = []  #: simulated seconds per CPU second of the runs, in order


def run(s: Scenario, duration: float, engine: str, mcap: bool = False) -> float:
    """Simulated seconds per wall second of one run (the run loop, as ``SimResult.wall_s``);
    appends the same per CPU second of the process to :data:`CPU` (the machine may be shared:
    CPU time leaves out the waits for other processes)."""
    with tempfile.TemporaryDirectory() as tmp:
        if engine == "vector":
            vs = VectorSim(s, duration)
            log = VecLogs(vs, Path(tmp)) if mcap else None
            c0 = time.process_time()
            wall = vs.run(False, log)
        else:
            c0 = time.process_time()
            wall = simulate(s, duration, mcap_dir=Path(tmp) if mcap else None, engine=engine).wall_s
        CPU.append(duration / (time.process_time() - c0))
    return duration / wall


def stats(xs: list[float]) -> str:
    return f"{min(xs):7.2f} {statistics.median(xs):7.2f} {max(xs):7.2f}"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds (N = 1000)")
    ap.add_argument("--logs", action="store_true", help="also the 1000-ring with MCAP logs")
    args = ap.parse_args()
    d = args.duration
    consensus = load_scenario(
        ROOT / "rpbc_dist" / "data" / "scenarios" / "point_mass_consensus.yaml"
    )
    cases = [
        ("N=5 consensus (shipped)", consensus, 5, "ring", 4 * d, 50.0),
        ("N=64 ring", scenario(64), 64, "ring", 2 * d, 30.0),
        ("N=1000 ring", scenario(1000), 1000, "ring", d, 5.0),
        ("complete graph of 64", scenario(64, "complete"), 64, "complete", d / 2, 1.0),
    ]
    print(
        f"{'case':28s} {'engine':9s} {'x real time: min  median   max':>31s}  "
        f"{'us/agent-tick':>13s} {'bound':>7s}  target"
    )
    for name, s, n, topo, dur, target in cases:
        speeds, bounds, cpu = [], [], []
        for _ in range(args.repeats):
            speeds.append(run(s, dur, "vector"))
            cpu.append(CPU[-1])
            bounds.append(lower_bound_us(n, topo))
        per_tick = 1e6 / (statistics.median(speeds) * n * 1000)
        print(
            f"{name:28s} {'vector':9s} {stats(speeds):>31s}  {per_tick:13.3f} "
            f"{statistics.median(bounds):7.3f}  >= {target:g}x  (CPU time: {stats(cpu)})"
        )
        if n <= 64 and topo == "ring":
            ref = [run(s, min(dur, 5.0), "per-agent") for _ in range(max(1, args.repeats // 2))]
            cpu = CPU[-len(ref) :]
            per_tick = 1e6 / (statistics.median(ref) * n * 1000)
            print(
                f"{name:28s} {'per-agent':9s} {stats(ref):>31s}  {per_tick:13.3f} "
                f"{'':7s}            (CPU time: {stats(cpu)})"
            )
    setups, parses = [], []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        s = scenario(1000)
        t1 = time.perf_counter()
        VectorSim(s, 1.0)
        parses.append(t1 - t0)
        setups.append(time.perf_counter() - t1)
    print(
        f"{'set-up of the 1000-ring [s]':28s} {'vector':9s} {stats(setups):>31s}  "
        f"(scenario validation {statistics.median(parses):.3f} s)  target < 1 s"
    )
    if args.logs:
        for name, s, _n, dur in (
            ("N=5 consensus, MCAP logs", consensus, 5, 5.0),
            ("N=64 ring, MCAP logs", scenario(64), 64, 2.0),
            ("N=1000 ring, MCAP logs", scenario(1000), 1000, 0.3),
        ):
            plain = [run(s, dur, "vector") for _ in range(args.repeats)]
            logged = [run(s, dur, "vector", mcap=True) for _ in range(args.repeats)]
            cpu = CPU[-len(logged) :]
            ratio = statistics.median(logged) / statistics.median(plain)
            print(
                f"{name:28s} {'vector':9s} {stats(logged):>31s}  "
                f"logs at {100 * ratio:.0f} % of the no-log speed   (CPU time: {stats(cpu)})"
            )
        ref = run(consensus, 5.0, "per-agent", mcap=True)
        print(f"{'N=5 consensus, MCAP logs':28s} {'per-agent':9s} {ref:31.2f}")


if __name__ == "__main__":
    main()
