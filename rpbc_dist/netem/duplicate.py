"""Duplication impairment ``duplicate`` (family ``"duplicate"``): an extra copy of a packet."""

from __future__ import annotations

from pathlib import Path

from rpbc_dist.netem.base import PASS, Effect, Impairment
from rpbc_dist.netem.rng import UniformSource
from rpbc_dist.schemas.network import Duplicate


class Duplicator(Impairment):
    """With probability p a packet gets one more copy, arriving ``extra_delay_s`` [s] after the
    original (both get the delays of the stack's delay impairments).  One uniform per packet
    sent (dropped or not); none at all if p = 0 (passive), so the stream is where it was when
    p becomes positive at run time."""

    kind = "duplicate"
    family = "duplicate"
    params_type = Duplicate

    def __init__(self, p: float, extra_delay_s: float, src: UniformSource):
        if not 0.0 <= p <= 1.0:
            raise ValueError("p must lie in [0, 1]")
        if extra_delay_s < 0.0:
            raise ValueError("extra_delay_s must be >= 0")
        self.p = float(p)
        self.extra_delay_s = float(extra_delay_s)
        self.passive = self.p == 0.0
        self._next = src.next
        self._copy = (False, 0.0, self.extra_delay_s)

    @classmethod
    def from_params(
        cls, params: Duplicate, src: UniformSource, base_dir: Path | None = None
    ) -> Duplicator:
        """From ``p`` and ``extra_delay_s``."""
        return cls(params.p, params.extra_delay_s, src)

    def apply(self, t_send: float) -> Effect:
        """One copy lagging ``extra_delay_s`` if u < p, u ~ U[0, 1) (no draw if p = 0)."""
        if self.p > 0.0 and self._next() < self.p:
            return self._copy
        return PASS

    @property
    def max_delay_s(self) -> float:
        """extra_delay_s [s] (the copy's lag)."""
        return self.extra_delay_s
