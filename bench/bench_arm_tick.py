"""µs per Panda control tick vs. the bare pinocchio cost of one RNEA + one ABA.

Usage: ``python bench/bench_arm_tick.py [ticks] [repeats]``.  Prints min / median / max over
``repeats`` (default 7) of ``ticks`` ticks (default 3000) each, the three figures of a repeat
measured back to back on the same machine load, and the ratios per repeat:

* ``command+step``: ``controller.command`` + ``plant.apply`` + ``plant.step``,
* ``local tick``: ``plant.read`` + ``controller.task_state`` + a leader τ_c + the above (an
  agent's local loop without networking: everything of a tick except the CMM),
* ``rnea+aba``: one ``pinocchio.rnea`` and one ``pinocchio.aba`` call on the same model — the
  floor of any controller + simulator pair built on pinocchio from Python.
"""

from __future__ import annotations

import statistics
import sys
import time

import numpy as np
import pinocchio as pin

from rpbc_dist.agent_proc.urdf_arm import build_urdf_arm
from rpbc_dist.schemas.scenario import UrdfArmAgent


def main(ticks: int = 3000, repeats: int = 7) -> None:
    cfg = UrdfArmAgent(id=0, control_rate_hz=1000.0, robot="panda", eta=0.015)
    plant, ctrl = build_urdf_arm(cfg, dt=1e-3, lam=1.0, seed=0)
    # a leader spring on all axes, τ_c = K(λ z* − r), towards a point 5 cm from the start: keeps
    # the arm in a nominal working range for any number of ticks (a constant τ_c would drift)
    z_star = ctrl.task_state(plant.read()).z + 0.05
    gain, lam = 1.0, ctrl.lam
    clock = time.perf_counter

    def leader(ps):
        ts = ctrl.task_state(ps)
        return gain * (lam * z_star - (ts.zdot + lam * ts.z))

    def command_step(n: int) -> float:
        """Only controller.command + plant.apply + plant.step are inside the clock."""
        spent = 0.0
        for _ in range(n):
            ps = plant.read()
            tau_c = leader(ps)
            t0 = clock()
            plant.apply(ctrl.command(ps, tau_c))
            plant.step()
            spent += clock() - t0
        return spent

    def local_tick(n: int) -> float:
        t0 = clock()
        for _ in range(n):
            ps = plant.read()
            tau_c = leader(ps)
            plant.apply(ctrl.command(ps, tau_c))
            plant.step()
        return clock() - t0

    model = plant.model
    data = model.createData()
    q, dq = plant.q.copy(), plant.dq.copy() + 0.1
    ddq = np.zeros(model.nv)

    def bare(n: int) -> float:
        t0 = clock()
        for _ in range(n):
            tau = pin.rnea(model, data, q, dq, ddq)
            pin.aba(model, data, q, dq, tau)
        return clock() - t0

    cs, lt, br = [], [], []
    for _ in range(repeats):
        cs.append(command_step(ticks) / ticks * 1e6)
        lt.append(local_tick(ticks) / ticks * 1e6)
        br.append(bare(ticks) / ticks * 1e6)

    def fmt(xs: list[float]) -> str:
        return f"{min(xs):7.2f} {statistics.median(xs):7.2f} {max(xs):7.2f}"

    print(
        f"panda nq={model.nq}, {ticks} ticks x {repeats} repeats, python {sys.version.split()[0]}"
    )
    print(f"  {'':34s} {'min':>7s} {'median':>7s} {'max':>7s}")
    print(f"  {'command+step [us]':34s} {fmt(cs)}")
    print(f"  {'local tick [us]':34s} {fmt(lt)}")
    print(f"  {'rnea+aba [us]':34s} {fmt(br)}")
    print(f"  {'ratio command+step / bare':34s} {fmt([a / b for a, b in zip(cs, br)])}")
    print(f"  {'ratio local tick / bare':34s} {fmt([a / b for a, b in zip(lt, br)])}")
    print(f"  events: plant {plant.events}, controller {ctrl.events}")


if __name__ == "__main__":
    args = [int(a) for a in sys.argv[1:3]]
    main(*args)
