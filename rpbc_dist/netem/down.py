"""Link-down impairment ``down`` (family ``"down"``): partitions in time windows."""

from __future__ import annotations

import bisect
from collections.abc import Iterable
from pathlib import Path

from rpbc_dist.netem.base import DROP, PASS, Effect, Impairment
from rpbc_dist.netem.rng import UniformSource
from rpbc_dist.schemas.network import DownWindow, LinkDown


class DownSchedule(Impairment):
    """Link-down windows: a packet sent at t [s] is dropped (reason ``"down"``) if
    t ∈ [start_s, end_s) of any window.  Draws nothing; passive without windows.

    Overlapping or touching windows are merged at construction; a lookup is a bisection."""

    kind = "down"
    family = "down"
    params_type = LinkDown

    def __init__(self, windows: Iterable[DownWindow]):
        merged: list[list[float]] = []
        for w in sorted(windows, key=lambda w: (w.start_s, w.end_s)):
            if merged and w.start_s <= merged[-1][1]:
                merged[-1][1] = max(merged[-1][1], w.end_s)
            else:
                merged.append([w.start_s, w.end_s])
        self.starts = [a for a, _ in merged]
        self.ends = [b for _, b in merged]
        self.passive = not self.starts

    @classmethod
    def from_params(
        cls, params: LinkDown, src: UniformSource, base_dir: Path | None = None
    ) -> DownSchedule:
        """From ``windows``."""
        return cls(params.windows)

    def __bool__(self) -> bool:
        return bool(self.starts)

    def is_down(self, t_send: float) -> bool:
        """True if the link is down at send time ``t_send`` [s]."""
        i = bisect.bisect_right(self.starts, t_send) - 1
        return i >= 0 and t_send < self.ends[i]

    def apply(self, t_send: float) -> Effect:
        """:data:`DROP` inside a window, else :data:`PASS`."""
        return DROP if self.is_down(t_send) else PASS
