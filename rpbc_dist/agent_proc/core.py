"""The agent core: plant, local controller and CMM of one agent, with explicit time.

The same object runs inside the in-process runner (virtual time) and the agent process (wall
clock).  Tick structure with M = control_rate / network_rate control ticks per network period::

    network tick k (t = k T_N):  packets = finish_period(k - 1)   → send on every edge
                                 deliver(...)                     ← packets received so far
                                 consume(t)                       ZOH of the newest wave
    control ticks n = kM … kM+M−1:  control_tick()
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rpbc_dist.agent_proc.factory import build_dynamics
from rpbc_dist.agent_proc.plant import LocalController, Plant
from rpbc_dist.schemas.packet import WavePacket
from rpbc_dist.schemas.scenario import Scenario
from rpbc_dist.wvm.cmm import Cmm
from rpbc_dist.wvm.coupling import Coupling, NavigationCoupling, QuadraticCoupling
from rpbc_dist.wvm.edge import EdgeSide, OutPacket
from rpbc_dist.wvm.scattering import side_sign


def build_coupling(scenario: Scenario) -> Coupling:
    c = scenario.coupling
    if c.kind == "navigation":
        return NavigationCoupling(
            R_w=c.R_w,
            epsilon=c.epsilon,
            alpha=c.alpha,
            lam=scenario.lambda_,
            tol=c.tol,
            max_iter=c.max_iter,
        )
    return QuadraticCoupling()


@dataclass(slots=True)
class TickRecord:
    """What one control tick computed (logged every tick)."""

    z: np.ndarray
    zdot: np.ndarray
    r: np.ndarray
    tau_c: np.ndarray
    command: np.ndarray


class AgentCore:
    def __init__(
        self,
        scenario: Scenario,
        agent_id: int,
        dynamics: tuple[Plant, LocalController] | None = None,
    ) -> None:
        self.scenario = scenario
        self.id = agent_id
        self.cfg = scenario.agent(agent_id)
        self.plant, self.controller = dynamics or build_dynamics(scenario, agent_id)
        self.axes = self.controller.axes
        self.lam = scenario.lambda_
        # common output origin: r = ż + λ (z − z_o)
        self.z_o = np.array([scenario.origin["xyz".index(a)] for a in self.axes])
        self._lam_z_o = self.lam * self.z_o if np.any(self.z_o) else None
        self.M = scenario.control_ticks_per_network_tick(agent_id)
        self.dt = 1.0 / self.cfg.control_rate_hz
        self.period_s = 1.0 / scenario.network.rate_hz
        coupling = build_coupling(scenario)
        edges: dict[int, EdgeSide] = {}
        for j in scenario.neighbours(agent_id):
            ax = scenario.edge_axes(agent_id, j)
            K, b = scenario.edge_params(agent_id, j)
            edges[j] = EdgeSide(
                i=agent_id,
                j=j,
                idx=np.array([self.axes.index(a) for a in ax]),
                r_hat=0.5 * self.lam * scenario.offset(agent_id, j),  # eq. (21)
                sigma=side_sign(agent_id, j),
                b=b,
                K=K,
                period_s=self.period_s,
                coupling=coupling,
                policy=scenario.cmm.reconstruction,
                delay_gain=scenario.cmm.delay_gain,
                energy_recovery=scenario.cmm.energy_recovery,
            )
        lead_axes = [a for a in self.axes if a in self.cfg.leader]
        self.leader_idx = np.array([self.axes.index(a) for a in lead_axes], dtype=int)
        # the leader term K*(λ z* − r) in shifted outputs: z* − z_o
        self.leader_ref = np.array(
            [self.cfg.leader[a].ref - scenario.origin["xyz".index(a)] for a in lead_axes]
        )
        self.cmm = Cmm(
            dim=len(self.axes),
            edges=edges,
            leader_idx=self.leader_idx,
            leader_ref=self.leader_ref,
            leader_gain=np.array([self.cfg.leader[a].gain for a in lead_axes]),
            lam=self.lam,
            coupling=coupling,
        )
        self.edges = edges
        self.tick = 0  # control ticks done
        self.period = 0  # network ticks done

    # ------------------------------------------------------------------ network tick
    def finish_period(self) -> dict[int, OutPacket]:
        """Outgoing packets of the period that just ended (one per neighbour)."""
        return self.cmm.finish_period(self.period - 1)

    def receive(
        self,
        src: int,
        seq: int,
        wave: np.ndarray,
        t_send: float,
        t_recv: float,
        prev_wave: np.ndarray | None = None,
    ) -> str:
        return self.edges[src].receive(seq, wave, t_send, t_recv, prev_wave)

    def consume(self, t: float) -> dict[int, int | None]:
        used = self.cmm.consume(t)
        self.period += 1
        return used

    # ------------------------------------------------------------------ control tick
    def control_tick(self) -> TickRecord:
        plant, ctrl = self.plant, self.controller
        ps = plant.read()
        ts = ctrl.task_state(ps)
        r = ts.zdot + self.lam * ts.z
        if self._lam_z_o is not None:
            r = r - self._lam_z_o
        tau_c = self.cmm.control_tick(r)
        cmd = ctrl.command(ps, tau_c)
        plant.apply(cmd)
        plant.step()
        self.tick += 1
        return TickRecord(ts.z, ts.zdot, r, tau_c, cmd)

    def task_state(self):
        """Noise-free task state (for metrics/logging)."""
        return self.controller.task_state(self.plant.true_state())

    def events(self) -> dict[str, int]:
        return {**self.plant.events, **self.controller.events}


def wave_packet(tag: int, src: int, j: int, t_send_ns: int, pkt) -> WavePacket:
    """The wire packet of an :class:`rpbc_dist.wvm.edge.OutPacket`."""
    return WavePacket(tag, src, j, pkt.seq, t_send_ns, max(pkt.period, 0),
                      tuple(pkt.wave.tolist()), pkt.energy, tuple(pkt.prev_wave.tolist()))


def receive_packet(core: AgentCore, pkt: WavePacket, t_recv_ns: int) -> str:
    """Hand a validated packet to the CMM (times in seconds from integer ns, as in replay)."""
    return core.receive(pkt.src, pkt.seq, np.array(pkt.wave), pkt.t_send_ns * 1e-9,
                        t_recv_ns * 1e-9, np.array(pkt.prev_wave))
