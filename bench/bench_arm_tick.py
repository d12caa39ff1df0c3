"""µs per Panda control tick vs. the bare pinocchio cost of one RNEA + one ABA.

Usage: ``python bench/bench_arm_tick.py [ticks]``.  Prints, from one run:

* ``command+step``: ``controller.command`` + ``plant.apply`` + ``plant.step`` (the brief's figure),
* ``full tick``: ``plant.read`` + ``controller.task_state`` + a leader τ_c + the above (an
  agent's local loop without networking),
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
    # a leader spring on all axes, τ_c = K(λ z* − r), towards a point 5 cm from the start: keeps
    # the arm in a nominal working range for any number of ticks (a constant τ_c would drift)
    z_star = ctrl.task_state(plant.read()).z + 0.05
    gain, lam = 1.0, ctrl.lam

    def leader(ps):
        ts = ctrl.task_state(ps)
        return ts, gain * (lam * z_star - (ts.zdot + lam * ts.z))

    def command_step(n: int) -> float:
        """Only controller.command + plant.apply + plant.step are inside the clock."""
        spent = 0.0
        clock = time.perf_counter
        for _ in range(n):
            ps = plant.read()
            _, tau_c = leader(ps)
            t0 = clock()
            plant.apply(ctrl.command(ps, tau_c))
            plant.step()
            spent += clock() - t0
        return spent

    def full_tick(n: int) -> None:
        for _ in range(n):
            ps = plant.read()
            _, tau_c = leader(ps)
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

    t_cs = statistics.median(command_step(ticks) / ticks * 1e6 for _ in range(5))
    t_full = _median_us(full_tick, ticks)
    t_bare = _median_us(bare, ticks)
    print(f"panda nq={model.nq}, {ticks} ticks x 5 reps (median), python {sys.version.split()[0]}")
    print(f"  command+step : {t_cs:7.1f} us/tick  (controller.command + plant.apply + plant.step)")
    print(f"  full tick    : {t_full:7.1f} us/tick  (read + task_state + leader τ_c + the above)")
    print(f"  rnea+aba     : {t_bare:7.1f} us       (one bare pinocchio rnea + aba, same model)")
    print(f"  ratio        : {t_cs / t_bare:7.1f} x bare")
    print(f"  events       : plant {plant.events}, controller {ctrl.events}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 5000)
