"""One side of an edge: the Communication Management Module's per-edge state (DESIGN §1.4).

Network-rate duties (called by the agent loop, single-threaded):

* :meth:`EdgeSide.receive` — a packet arrived: newest wins; stale (older sequence number) and
  duplicate packets are dropped; the energy of every accepted packet enters the reservoir.
* :meth:`EdgeSide.finish_period` — the period's outgoing waves are compressed into one packet
  (energy-preserving) and booked as sent.
* :meth:`EdgeSide.consume` — at the network tick: take the newest packet received since the
  last tick (or reconstruct one by the policy), apply the optional delay-dependent gain and the
  reservoir bound, and hold the result for the next M control ticks (zero-order hold).

Control-rate duty: :meth:`EdgeSide.control_tick` maps r_i to τ_ij via the coupling and the
scattering transformation and accumulates the outgoing wave.  For the quadratic coupling
:class:`rpbc_dist.wvm.cmm.Cmm` uses the equivalent affine form instead (see there).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rpbc_dist.wvm.coupling import Coupling
from rpbc_dist.wvm.ledger import EdgeLedger
from rpbc_dist.wvm.reconstruction import POLICIES
from rpbc_dist.wvm.scattering import compress_sums, packet_energy, startup_wave, wave_out

#: shrink factor applied when float rounding would let a clipped wave exceed the reservoir
_SAFETY = 1.0 - 1e-12


@dataclass
class OutPacket:
    """What an edge side sends at the end of a network period."""

    seq: int
    period: int
    wave: np.ndarray
    energy: float
    #: the previous period's wave (redundancy: lets the receiver credit a lost packet's energy)
    prev_wave: np.ndarray


@dataclass
class _Pending:
    seq: int
    wave: np.ndarray
    t_send: float
    t_recv: float


class EdgeSide:
    """Agent i's side of edge i–j.

    Parameters: ``idx`` the positions of the edge's axes in agent i's task vector, ``r_hat``
    = (λ/2) z*_ij on those axes (eq. 21), ``sigma`` (±1), impedance ``b``, gain ``K``,
    ``period_s`` T_N, ``policy`` (zero | hold | wvm), ``delay_gain`` (Lozano's f ≤ 1 − dT/dt).
    """

    def __init__(
        self,
        i: int,
        j: int,
        idx: np.ndarray,
        r_hat: np.ndarray,
        sigma: float,
        b: float,
        K: float,
        period_s: float,
        coupling: Coupling,
        policy: str = "wvm",
        delay_gain: bool = False,
        energy_recovery: bool = True,
    ) -> None:
        if policy not in POLICIES:
            raise ValueError(f"unknown reconstruction policy {policy!r} (known: {list(POLICIES)})")
        self.i, self.j = i, j
        self.idx = np.asarray(idx, dtype=int)
        self.dim = len(self.idx)
        self.r_hat = np.asarray(r_hat, dtype=float)
        self.sigma, self.b, self.K = float(sigma), float(b), float(K)
        self.period_s = float(period_s)
        self.coupling = coupling
        self.policy_name = policy
        self._policy = POLICIES[policy]
        self.delay_gain = delay_gain
        self.energy_recovery = energy_recovery
        self.ledger = EdgeLedger()
        # incoming
        self._pending: _Pending | None = None
        self.highest_seq = -1
        self.started = False
        self.s_in = np.zeros(self.dim)  # wave held for the current period
        self.s_last = np.zeros(self.dim)  # last received wave
        self._last_consumed: tuple[float, float] | None = None  # (t_send, t_recv)
        self.last_gain = 1.0
        # outgoing
        self.seq = 0
        self._sum = np.zeros(self.dim)
        self._sq = np.zeros(self.dim)
        self._m = 0
        self.s_send_last = np.zeros(self.dim)

    # ------------------------------------------------------------------ incoming
    def receive(
        self,
        seq: int,
        wave: np.ndarray,
        t_send: float,
        t_recv: float,
        prev_wave: np.ndarray | None = None,
    ) -> str:
        """Buffer a packet; returns 'accepted', 'stale' or 'duplicate'.

        Energy booked as arrived: the packet's own, plus — when packet ``seq − 1`` never arrived
        — that of ``prev_wave`` (the sender's wave of period seq − 1, carried redundantly).
        Each sequence number's energy is booked at most once, so E_arrived ≤ E_sent exactly.
        """
        lg = self.ledger
        lg.received += 1
        if seq == self.highest_seq or (self._pending is not None and seq == self._pending.seq):
            lg.duplicate += 1
            return "duplicate"
        if seq < self.highest_seq:
            lg.stale += 1
            return "stale"
        wave = np.array(wave, dtype=float)
        if (
            self.energy_recovery
            and prev_wave is not None
            and seq - 1 > self.highest_seq
            and seq > 1
        ):
            lg.arrived_j += packet_energy(np.asarray(prev_wave, dtype=float), self.period_s)
            lg.recovered += 1
        self.highest_seq = seq
        lg.accepted += 1
        lg.arrived_j += packet_energy(wave, self.period_s)
        if self._pending is not None:
            lg.superseded += 1
        self._pending = _Pending(seq, wave, t_send, t_recv)
        return "accepted"

    def consume(self, t: float) -> int | None:
        """Network tick at local time t: choose the wave held for the next period.

        Returns the sequence number of the packet consumed, or None (reconstruction/start-up).
        """
        lg = self.ledger
        pkt, self._pending = self._pending, None
        consumed: int | None = None
        if pkt is not None:
            s = pkt.wave
            self.s_last = pkt.wave
            self.started = True
            consumed = pkt.seq
            lg.consumed += 1
            gain = 1.0
            if self.delay_gain and self._last_consumed is not None:
                ts0, tr0 = self._last_consumed
                dts = pkt.t_send - ts0
                if dts > 0.0:
                    # dT/dt from consecutive packets' (t_recv − t_send); each clock's offset
                    # cancels in the difference
                    dT = ((pkt.t_recv - pkt.t_send) - (tr0 - ts0)) / dts
                    gain = math.sqrt(min(1.0, max(0.0, 1.0 - dT)))  # f² ≤ 1 − dT/dt, eq. (8)
            self._last_consumed = (pkt.t_send, pkt.t_recv)
            self.last_gain = gain
            if gain != 1.0:
                s = gain * s
        elif self.started:
            s = self._policy(self.s_last, self.s_send_last)
            lg.reconstructed += 1
        else:
            s = np.zeros(self.dim)
        # reservoir bound: never apply more energy than has arrived
        e = packet_energy(s, self.period_s)
        avail = lg.available_j
        if e > avail:
            lg.reservoir_clipped += 1
            s = s * (math.sqrt(max(avail, 0.0) / e) * _SAFETY)
            e = packet_energy(s, self.period_s)
            while e > avail and e > 0.0:
                s = s * _SAFETY
                e = packet_energy(s, self.period_s)
        lg.used_j += e
        self.s_in = s
        return consumed

    # ------------------------------------------------------------------ outgoing
    def accumulate(self, s_sum: np.ndarray, s_sq: np.ndarray, m: int) -> None:
        """Add m ticks of outgoing waves given as Σ s_out and Σ s_out²."""
        self._sum += s_sum
        self._sq += s_sq
        self._m += m

    def finish_period(self, period: int) -> OutPacket | None:
        """Compress this period's outgoing waves into one packet and book its energy."""
        if self._m == 0:
            return None
        s_send = compress_sums(self._sum, self._sq, self._m)
        self._sum = np.zeros(self.dim)
        self._sq = np.zeros(self.dim)
        self._m = 0
        e = packet_energy(s_send, self.period_s)
        self.ledger.sent_j += e
        self.ledger.packets_sent += 1
        prev, self.s_send_last = self.s_send_last, s_send
        self.seq += 1
        return OutPacket(self.seq, period, s_send, e, prev)

    # ------------------------------------------------------------------ control rate
    def control_tick(self, r_edge: np.ndarray) -> np.ndarray:
        """τ_ij for r_i on the edge's axes; accumulates s_out (general, any coupling)."""
        x = r_edge + self.r_hat
        if self.started:
            r_s, tau = self.coupling.solve(x, self.s_in, self.sigma, self.b, self.K)
            s_out = wave_out(r_s, tau, self.b, self.sigma)
        else:  # start-up rule: no pull, transmit the wave of r^s = x
            tau = np.zeros(self.dim)
            s_out = startup_wave(x, self.b, self.sigma)
        self._sum += s_out
        self._sq += s_out * s_out
        self._m += 1
        return tau
