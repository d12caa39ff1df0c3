"""A dependency-free progress bar on stderr (redrawn in place on a terminal, else every 10 %)."""

from __future__ import annotations

import sys
import time


class Progress:
    """A one-line progress display on stderr (only when it is a terminal, or when forced)."""

    def __init__(self, total: float, label: str = "", enabled: bool = True) -> None:
        self.total = max(total, 1e-12)
        self.label = label
        self.enabled = enabled
        self.tty = sys.stderr.isatty()
        self._last_draw = 0.0
        self._last_decile = -1
        self.t0 = time.perf_counter()

    def update(self, done: float, note: str = "") -> None:
        """Show ``done`` of the total (and a note); at most a few redraws per second."""
        if not self.enabled:
            return
        frac = min(1.0, done / self.total)
        now = time.perf_counter()
        if self.tty:
            if now - self._last_draw < 0.2 and frac < 1.0:
                return
            self._last_draw = now
            bar = "#" * int(30 * frac)
            sys.stderr.write(f"\r{self.label} [{bar:<30}] {100 * frac:5.1f}% {note}   ")
            if frac >= 1.0:
                sys.stderr.write("\n")
        else:
            decile = int(10 * frac)
            if decile == self._last_decile:
                return
            self._last_decile = decile
            sys.stderr.write(f"{self.label} {100 * frac:5.1f}% {note}\n")
        sys.stderr.flush()
