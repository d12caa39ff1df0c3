"""Delay impairment ``trace`` (family ``"delay"``): replay of a recorded delay trace file."""

from __future__ import annotations

import bisect
import math
from pathlib import Path

from rpbc_dist.netem.delay import DelayProcess
from rpbc_dist.netem.rng import UniformSource
from rpbc_dist.schemas.network import TraceDelay


class TraceFileError(ValueError):
    """A delay trace file cannot be read or has bad content; the message names the file
    (and the line)."""


def load_trace(path: str | Path) -> tuple[list[float], list[float]]:
    """Read a delay trace: rows ``t_s,delay_s`` (comma or whitespace separated).

    ``#`` starts a comment; blank lines are ignored; an optional header line ``t_s,delay_s``
    is allowed before the first row.  Times must be finite and strictly increasing, delays
    finite and ≥ 0, and there must be at least one row.  Returns (times [s], delays [s]).
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise TraceFileError(f"{path}: cannot read delay trace: {err.strerror or err}") from None
    times: list[float] = []
    delays: list[float] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        fields = line.replace(",", " ").split()
        if not times and [f.lower() for f in fields] == ["t_s", "delay_s"]:
            continue  # header
        where = f"{path}:{lineno}"
        if len(fields) != 2:
            raise TraceFileError(f"{where}: expected two values 't_s,delay_s', got {raw.strip()!r}")
        try:
            t, d = float(fields[0]), float(fields[1])
        except ValueError:
            raise TraceFileError(
                f"{where}: not a number in {raw.strip()!r} (expected 't_s,delay_s')"
            ) from None
        if not (math.isfinite(t) and math.isfinite(d)):
            raise TraceFileError(f"{where}: values must be finite, got {raw.strip()!r}")
        if d < 0.0:
            raise TraceFileError(f"{where}: delay must be >= 0 s, got {d:g}")
        if times and t <= times[-1]:
            raise TraceFileError(
                f"{where}: times must increase strictly, got {t:g} after {times[-1]:g}"
            )
        times.append(t)
        delays.append(d)
    if not times:
        raise TraceFileError(f"{path}: delay trace has no data rows")
    return times, delays


class TraceDelayProcess(DelayProcess):
    """Replay of a recorded delay trace with zero-order hold.

    T(t) = scale · d_i for the last row i with t_i ≤ t; before the first row, the first value.
    Without ``loop`` the last value holds for ever.  With ``loop`` the trace repeats with period
    P = t_{n−1} − t_0 + h, where h = t_{n−1} − t_{n−2} is the last row spacing (each row of an
    evenly sampled trace is held for one sample interval; a one-row trace is constant):
    T(t) = T(t_0 + (t − t_0) mod P) for t ≥ t_0.
    """

    kind = "trace"
    params_type = TraceDelay

    def __init__(
        self,
        times: list[float],
        delays: list[float],
        loop: bool = False,
        scale: float = 1.0,
        source: str = "<trace>",
    ):
        if not times or len(times) != len(delays):
            raise ValueError("need equally many (>= 1) times and delays")
        if any(b <= a for a, b in zip(times, times[1:], strict=False)):
            raise ValueError("trace times must increase strictly")
        if scale < 0.0 or any(d < 0.0 for d in delays):
            raise ValueError("trace delays and scale must be >= 0")
        self.source = source
        self.times = [float(t) for t in times]
        self.delays = [float(scale) * float(d) for d in delays]
        self.loop = bool(loop)
        self.t0 = self.times[0]
        self.t_end = self.times[-1]
        n = len(self.times)
        self.period_s = (self.t_end - self.t0 + (self.t_end - self.times[-2])) if n > 1 else 0.0

    @classmethod
    def from_params(
        cls, params: TraceDelay, src: UniformSource, base_dir: Path | None = None
    ) -> TraceDelayProcess:
        """Read the trace file ``path`` (relative to ``base_dir``, default the current
        directory); raises :class:`TraceFileError`."""
        path = Path(params.path).expanduser()
        if not path.is_absolute():
            path = (base_dir if base_dir is not None else Path.cwd()) / path
        times, delays = load_trace(path)
        return cls(times, delays, loop=params.loop, scale=params.scale, source=str(path))

    @property
    def max_delay_s(self) -> float:
        """The largest (scaled) delay of the trace [s]."""
        return max(self.delays)

    def delay(self, t_send: float) -> float:
        """Scale · d_i of the last row i with t_i ≤ t_send (looped if ``loop``) [s]."""
        if t_send > self.t_end and self.loop and self.period_s > 0.0:
            t_send = self.t0 + (t_send - self.t0) % self.period_s
        i = bisect.bisect_right(self.times, t_send) - 1
        return self.delays[i if i > 0 else 0]
