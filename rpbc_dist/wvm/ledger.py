"""Energy ledger of one edge side (DESIGN §1.4).

For the directed channel i→j the sender i books ``sent``; for j→i the receiver i books
``arrived`` (energy of every distinct, in-order packet received) and ``used`` (energy of the
waves actually applied, ½|s_in|² T_N per network period).  The passivity criterion compares
E_used_i with the sender's E_sent_j on every network tick.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass


@dataclass
class EdgeLedger:
    sent_j: float = 0.0  #: energy sent on i→j [J]
    arrived_j: float = 0.0  #: energy of accepted packets on j→i [J]
    used_j: float = 0.0  #: energy of applied waves on j→i [J]
    # packet counters
    packets_sent: int = 0
    received: int = 0
    accepted: int = 0
    stale: int = 0
    duplicate: int = 0
    superseded: int = 0
    recovered: int = 0  #: lost packets whose energy a successor's redundant copy credited
    consumed: int = 0
    reconstructed: int = 0
    reservoir_clipped: int = 0

    @property
    def available_j(self) -> float:
        """Reservoir E_avail = E_arrived − E_used [J]."""
        return self.arrived_j - self.used_j

    def as_dict(self) -> dict[str, float | int]:
        return asdict(self)
