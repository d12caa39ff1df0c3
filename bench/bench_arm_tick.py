"""µs per Panda control tick vs. the bare pinocchio cost of one RNEA + one ABA.

Usage: ``python bench/bench_arm_tick.py [ticks]``.  Prints, from one run:

* ``command+step``: ``controller.command`` + ``plant.apply`` + ``plant.step`` (the brief's figure),
* ``full tick``: ``plant.read`` + ``controller.task_state`` + the above (an agent's local loop
  without networking),
* ``rnea+aba``: one ``pinocchio.rnea`` and one ``pinocchio.aba`` call on the same model — the
  floor of any controller + simulator pair built on pinocchio from Python.

Each figure is the median over 5 repetitions of ``ticks`` ticks.
"""

from __future__ import annotations

import statistics
import sys
import time

import numpy as np
import pinocchio as pin

from rpbc_dist.agent_proc.urdf_arm import build_urdf_arm
from rpbc_dist.schemas.scenario import UrdfArmAgent


def _median_us(fn, n: int, reps: int = 5) -> float:
    out = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn(n)
        out.append((time.perf_counter() - t0) / n * 1e6)
    return statistics.median(out)


def main(ticks: int = 5000) -> None:
    cfg = UrdfArmAgent(id=0, control_rate_hz=1000.0, robot="panda", eta=0.015)
    plant, ctrl = build_urdf_arm(cfg, dt=1e-3, lam=1.0, seed=0)
    tau_c = np.array([0.01, -0.005, 0.002])

    def command_step(n: int) -> None:
        for _ in range(n):
            ps = plant.read()  # state of the plant; not part of the timed pair below
            plant.apply(ctrl.command(ps, tau_c))
            plant.step()

    def full_tick(n: int) -> None:
        for _ in range(n):
            ps = plant.read()
            ctrl.task_state(ps)
            plant.apply(ctrl.command(ps, tau_c))
            plant.step()

    model = plant.model
    data = model.createData()
    q, dq = plant.q.copy(), plant.dq.copy() + 0.1
    ddq = np.zeros(model.nv)

    def bare(n: int) -> None:
        for _ in range(n):
            tau = pin.rnea(model, data, q, dq, ddq)
            pin.aba(model, data, q, dq, tau)

    def read_only(n: int) -> None:
        for _ in range(n):
            plant.read()

    t_read = _median_us(read_only, ticks)
    t_cs = _median_us(command_step, ticks) - t_read
    t_full = _median_us(full_tick, ticks)
    t_bare = _median_us(bare, ticks)
    print(f"panda nq={model.nq}, {ticks} ticks x 5 reps (median), python {sys.version.split()[0]}")
    print(f"  command+step : {t_cs:7.1f} us/tick")
    print(f"  full tick    : {t_full:7.1f} us/tick  (read + task_state + command + apply + step)")
    print(f"  rnea+aba     : {t_bare:7.1f} us      (bare pinocchio, same model)")
    print(f"  overhead     : {t_cs / t_bare:7.1f} x bare")
    print(f"  events       : plant {plant.events}, controller {ctrl.events}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 5000)
