"""In-process (virtual-time) speed of the shipped scenarios, single core.

Usage: ``python bench/bench_sim.py [--duration S]``.  Prints, from one run:

* the consensus scenario (5 point masses, 1 kHz control): simulated seconds per wall second;
* the paper scenario (Panda at 1 kHz, two diff-drive robots at 100 Hz, navigation coupling):
  simulated seconds per wall second, and the cost of one Panda control tick in µs (the agent
  core's control_tick: plant read, task state, CMM, control law, plant step) next to the bare
  pinocchio dynamics cost (one RNEA + one ABA) measured in the same run;
* the same with MCAP logging (``rpbc-dist sim`` default) for comparison.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

from rpbc_dist.agent_proc.core import AgentCore
from rpbc_dist.runner.sim import simulate
from rpbc_dist.schemas.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]


def speed(path: Path, duration: float, mcap: bool = False) -> float:
    s = load_scenario(path)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        simulate(s, duration, mcap_dir=Path(tmp) if mcap else None)
        return duration / (time.perf_counter() - t0)


def panda_tick_us(n: int = 5000) -> tuple[float, float]:
    s = load_scenario(ROOT / "rpbc_dist" / "data" / "scenarios" / "paper.yaml")
    core = AgentCore(s, 0)
    for _ in range(100):
        core.control_tick()
    t0 = time.perf_counter()
    for _ in range(n):
        core.control_tick()
    tick = (time.perf_counter() - t0) / n * 1e6
    model = core.plant.model if hasattr(core.plant, "model") else None
    if model is None:
        return tick, float("nan")
    data = model.createData()
    q = pin.neutral(model)
    v = np.zeros(model.nv)
    a = np.zeros(model.nv)
    t0 = time.perf_counter()
    for _ in range(n):
        pin.rnea(model, data, q, v, a)
        pin.aba(model, data, q, v, a)
    return tick, (time.perf_counter() - t0) / n * 1e6


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=20.0, help="simulated seconds per run")
    args = ap.parse_args()
    sc = ROOT / "rpbc_dist" / "data" / "scenarios"
    d = args.duration
    cons = speed(sc / "point_mass_consensus.yaml", d)
    paper = speed(sc / "paper.yaml", d)
    paper_log = speed(sc / "paper.yaml", min(d, 10.0), mcap=True)
    tick, dyn = panda_tick_us()
    print(f"{'figure':52s} {'value':>10s}  target")
    print(f"{'consensus (5 point masses, 1 kHz): sim s / wall s':52s} {cons:10.1f}  >= 20 (aim 50)")
    print(f"{'paper scenario: sim s / wall s':52s} {paper:10.1f}  >= 5 (aim 20)")
    print(f"{'paper scenario with MCAP logs: sim s / wall s':52s} {paper_log:10.1f}")
    print(f"{'Panda control tick (core.control_tick) [us]':52s} {tick:10.1f}")
    print(f"{'bare pinocchio rnea + aba [us]':52s} {dyn:10.1f}")
    print(f"{'ratio tick / bare dynamics':52s} {tick / dyn:10.1f}")


if __name__ == "__main__":
    main()
