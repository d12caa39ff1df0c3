"""Deadline statistics of a control loop in bounded memory.

Lateness (tick start − deadline) goes into a histogram of 10 µs bins up to 100 ms (plus an
overflow bin) and a ring of the last 2 048 values (for the live status); misses and skipped
ticks are counted.  Memory is constant however long the run.
"""

from __future__ import annotations

__all__ = ["LoopStats"]

BIN_NS = 10_000
BINS = 10_000  # 100 ms
RECENT = 2048


class LoopStats:
    """Lateness histogram, recent values, misses and stalls of one loop."""

    __slots__ = ("hist", "n", "max_ns", "misses", "skipped", "stalls", "_recent", "_ri")

    def __init__(self) -> None:
        self.hist = [0] * (BINS + 1)
        self.n = 0
        self.max_ns = 0
        self.misses = 0
        self.skipped = 0  #: control ticks skipped after stalls
        self.stalls = 0  #: stalls that made the loop skip ticks
        self._recent = [0] * RECENT
        self._ri = 0

    def tick(self, late_ns: int) -> None:
        """One tick started ``late_ns`` after its deadline."""
        b = late_ns // BIN_NS
        self.hist[b if 0 <= b < BINS else (0 if b < 0 else BINS)] += 1
        self.n += 1
        if late_ns > self.max_ns:
            self.max_ns = late_ns
        self._recent[self._ri] = late_ns
        self._ri = (self._ri + 1) % RECENT

    def quantile_us(self, q: float) -> float | None:
        """The q-quantile of lateness [µs] (bin upper edge; None before the first tick)."""
        if not self.n:
            return None
        target = q * self.n
        c = 0
        for b, k in enumerate(self.hist):
            c += k
            if c >= target and k:
                return (b + 1) * BIN_NS / 1e3 if b < BINS else self.max_ns / 1e3
        return self.max_ns / 1e3

    def recent_p99_us(self) -> float | None:
        """p99 of the last 2 048 ticks [µs]."""
        vals = sorted(self._recent[: min(self.n, RECENT)])
        return vals[int(0.99 * (len(vals) - 1))] / 1e3 if vals else None

    def summary(self) -> dict[str, float | int | None]:
        """Ticks, misses (count and fraction), p50/p99/max lateness [µs], stalls."""
        return {
            "ticks": self.n,
            "misses": self.misses,
            "miss_fraction": self.misses / self.n if self.n else 0.0,
            "lateness_p50_us": self.quantile_us(0.5),
            "lateness_p99_us": self.quantile_us(0.99),
            "lateness_max_us": self.max_ns / 1e3 if self.n else None,
            "stalls": self.stalls,
            "skipped_ticks": self.skipped,
        }
