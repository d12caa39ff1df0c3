"""What an agent writes to its MCAP file: one layout for the agent process and the sim.

Topics (JSON; raw packets as base64 in ``data``):

=================  =====================  ==================================================
topic              when                   content
=================  =====================  ==================================================
``/agent/state``   every control tick     tick, t, q, dq (after the step), z, zdot, r, tau_c,
                                          command (before the step)
``/agent/tick``    every network tick     period, t, t_consume_ns, z, zdot, consumed
                                          (seq per neighbour or null), drained, ledger
``/agent/pose``    every network tick     foxglove.PoseInFrame of z (3D panels)
``/net/tx``        each packet sent       raw, dst, seq, period, energy, e_sent (cumulative)
``/net/rx``        each packet drained    raw, src, seq, t_recv_ns, drained_period, status
                                          (log time = receive time, publish time = sender's
                                          stamp, sequence = packet sequence number)
``/net/rejected``  each invalid packet    raw, key, reason, detail
``/loop/summary``  at the end             loop timing, rejects, ledgers, events
``/events``        lifecycle              ready, started, ...
=================  =====================  ==================================================

Replay (:mod:`rpbc_dist.analysis.replay`) needs exactly: the scenario (metadata), the packets
of ``/net/rx`` with their ``drained_period`` in file order, ``t_consume_ns`` of every tick.
"""

from __future__ import annotations

import numpy as np

from rpbc_dist.agent_proc.core import AgentCore, TickRecord
from rpbc_dist.mcaplog import McapLog
from rpbc_dist.schemas.packet import WavePacket

POSE_SCHEMA = {
    "title": "foxglove.PoseInFrame",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
        },
        "frame_id": {"type": "string"},
        "pose": {
            "type": "object",
            "properties": {
                "position": {
                    "type": "object",
                    "properties": {"x": {"type": "number"}, "y": {"type": "number"},
                                   "z": {"type": "number"}},
                },
                "orientation": {
                    "type": "object",
                    "properties": {"x": {"type": "number"}, "y": {"type": "number"},
                                   "z": {"type": "number"}, "w": {"type": "number"}},
                },
            },
        },
    },
}


class AgentLogger:
    """Writes one agent's records; every call is O(1) on the caller (queue only)."""

    def __init__(self, log: McapLog, core: AgentCore, states: bool = True) -> None:
        self.log = log
        self.core = core
        self.states = states
        self._pos_idx = [core.axes.index(a) if a in core.axes else None for a in "xyz"]
        log.register("/agent/pose", POSE_SCHEMA, name="foxglove.PoseInFrame")

    def tx(self, t_ns: int, j: int, wp: WavePacket, raw: bytes, period: int) -> None:
        self.log.log_bytes("/net/tx", raw, t_ns, wp.t_send_ns, wp.seq, fields={
            "dst": j, "seq": wp.seq, "period": period, "energy": wp.energy,
            "e_sent": self.core.edges[j].ledger.sent_j,
        })

    def rx(self, t_recv_ns: int, pkt: WavePacket, raw: bytes, period: int, status: str) -> None:
        self.log.log_bytes("/net/rx", raw, t_recv_ns, pkt.t_send_ns, pkt.seq, fields={
            "src": pkt.src, "seq": pkt.seq, "t_recv_ns": t_recv_ns, "drained_period": period,
            "status": status,
        })

    def tick(self, t_ns: int, k: int, t_consume_ns: int, consumed: dict, drained: list) -> None:
        core = self.core
        ts = core.task_state()
        self.log.log("/agent/tick", {
            "period": k,
            "t": k * core.period_s,
            "t_consume_ns": t_consume_ns,
            "z": ts.z.tolist(),
            "zdot": ts.zdot.tolist(),
            "consumed": {str(j): v for j, v in consumed.items()},
            "drained": drained,
            "ledger": {str(j): {"sent": e.ledger.sent_j, "arrived": e.ledger.arrived_j,
                                "used": e.ledger.used_j, "highest_seq": e.highest_seq,
                                "stale": e.ledger.stale, "duplicate": e.ledger.duplicate,
                                "reconstructed": e.ledger.reconstructed,
                                "recovered": e.ledger.recovered,
                                "clipped": e.ledger.reservoir_clipped}
                       for j, e in core.edges.items()},
            "events": core.events(),
        }, t_ns, sequence=k)
        p = [float(ts.z[i]) if i is not None else 0.0 for i in self._pos_idx]
        self.log.log("/agent/pose", {
            "timestamp": {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000},
            "frame_id": "world",
            "pose": {"position": {"x": p[0], "y": p[1], "z": p[2]},
                     "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
        }, t_ns, sequence=k)

    def state(self, t_ns: int, n: int, rec: TickRecord) -> None:
        if not self.states:
            return
        ps = self.core.plant.true_state()
        self.log.log("/agent/state", {
            "tick": n, "t": n * self.core.dt, "q": ps.q.tolist(), "dq": ps.dq.tolist(),
            "z": rec.z.tolist(), "zdot": rec.zdot.tolist(), "r": rec.r.tolist(),
            "tau_c": rec.tau_c.tolist(), "command": rec.command.tolist(),
        }, t_ns, sequence=n)


def wave_packet(tag: int, src: int, j: int, t_send_ns: int, pkt) -> WavePacket:
    """The wire packet of an :class:`rpbc_dist.wvm.edge.OutPacket`."""
    return WavePacket(tag, src, j, pkt.seq, t_send_ns, max(pkt.period, 0),
                      tuple(pkt.wave.tolist()), pkt.energy, tuple(pkt.prev_wave.tolist()))


def receive_packet(core: AgentCore, pkt: WavePacket, t_recv_ns: int) -> str:
    """Hand a validated packet to the CMM (times in seconds from integer ns, as in replay)."""
    return core.receive(pkt.src, pkt.seq, np.array(pkt.wave), pkt.t_send_ns * 1e-9,
                        t_recv_ns * 1e-9, np.array(pkt.prev_wave))
