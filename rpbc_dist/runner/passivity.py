"""The passivity audit: one accumulator for the in-process runner and for the logs
(docs/design.md §1.7).

Per directed channel j → i and receiver network tick k, with h_i(k) the highest sequence number
receiver i had accepted by tick k and E_sent_j(h) the sender's cumulative energy through packet
h (its E_cum):

* **transport**:   margin(k) = E_sent_j(h_i(k)) − E_used_i(k) ≥ −β   (E_used ≤ E_sent + β, the
  declared bound; a tick below −β − tolerance is a *violation*);
* **credit used**: E_used_i(k) − (E_sent_j(h) − E_startup_j(h)) — what i extracted beyond the
  energy j's agent supplied; the start-up waves (sent with τ = 0 before j's side started) are
  energy no agent supplied, so they count against β together with the transport deficit.  A
  tick above β is reported as ``credit_exceeded``.

Per port (agent i's side of edge i–j) and network period after start-up, the scattering
identity must hold: ½|s_send|²T_N − ½|s_in|²T_N (channel side, from the ledger) equals the
energy the agent delivered, −Σ τᵀ r^s Δt (agent side), within float tolerance.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

VIOLATION_TOL_J = 1e-12  #: float slack of the transport check [J]
PORT_REL_TOL = 1e-9  #: relative tolerance of the port identity
PORT_ABS_TOL_J = 1e-13  #: absolute tolerance of the port identity [J]


@dataclass
class ChannelAudit:
    """The audit of one directed channel (accumulated tick by tick)."""

    margins: list[float] = field(default_factory=list)
    credit_used: list[float] = field(default_factory=list)
    startup_j: float = 0.0  #: the sender's total start-up energy [J]
    #: receiver ticks that booked a sequence number beyond the sender's complete log
    phantom: int = 0

    def tick(self, used_j: float, sent_h_j: float, startup_h_j: float) -> None:
        """One receiver tick: E_used_i, E_sent_j(h) and E_startup_j(h) [J]."""
        self.margins.append(sent_h_j - used_j)
        self.credit_used.append(used_j - (sent_h_j - startup_h_j))


@dataclass
class PortAudit:
    """The port identity of one edge side, over the periods after start-up."""

    periods: int = 0
    mismatches: int = 0
    max_error_j: float = 0.0

    def period(
        self, e_send: float, e_in: float, port: float, startup: bool, partial: bool = False
    ) -> None:
        """One closed network period's energy flows [J] (start-up and partial periods, cut
        short by a stall of the control loop, are not checked)."""
        if startup or partial:
            return
        err = abs(e_send - e_in - port)
        self.periods += 1
        self.max_error_j = max(self.max_error_j, err)
        if err > PORT_REL_TOL * max(e_send, e_in, abs(port)) + PORT_ABS_TOL_J:
            self.mismatches += 1


def passivity_section(
    credit_j: float, channels: dict[str, ChannelAudit], ports: dict[str, PortAudit]
) -> dict:
    """The ``passivity`` section of summary.json (fixed field order).

    The first tick of every channel (nothing sent, nothing used) is left out of the minimum,
    which it would hide.
    """
    per = {}
    violations = exceeded = 0
    mins, used = [], []
    for key in sorted(channels):
        a = channels[key]
        m = np.asarray(a.margins[1:], dtype=float)
        c = np.asarray(a.credit_used[1:], dtype=float)
        v = int(np.sum(m < -credit_j - VIOLATION_TOL_J)) + a.phantom
        x = int(np.sum(c > credit_j + VIOLATION_TOL_J))
        violations += v
        exceeded += x
        per[key] = {
            "min_margin_j": float(m.min()) if m.size else 0.0,
            "startup_j": a.startup_j,
            "credit_used_j": float(c.max()) if c.size else 0.0,
            "violations": v,
        }
        if m.size:
            mins.append(per[key]["min_margin_j"])
            used.append(per[key]["credit_used_j"])
    return {
        "criterion": "E_used <= E_sent + credit_j on every channel at every tick",
        "credit_j": credit_j,
        "violations": violations,
        "min_margin_j": min(mins) if mins else 0.0,
        "credit_used_j_max": max(used) if used else 0.0,
        "credit_exceeded": exceeded,
        "port": {
            "periods": sum(p.periods for p in ports.values()),
            "mismatches": sum(p.mismatches for p in ports.values()),
            "max_error_j": max((p.max_error_j for p in ports.values()), default=0.0),
        },
        "channels": per,
    }
