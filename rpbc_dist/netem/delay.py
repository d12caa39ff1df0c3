"""Delay processes: the one-way delay T_k [s] of each packet of a directed channel.

A :class:`DelayProcess` is built from its configuration (:mod:`rpbc_dist.schemas.network`) by
:func:`build_delay`, which looks the implementation up by the configuration's ``kind``.  Its
:meth:`DelayProcess.delay` is called once per packet, in send order, with the send time t_k [s];
the packet arrives at t_k + T_k.  Randomness comes only from the injected uniform stream, time
only from the argument: the processes are pure and reproducible.

=============  =====================================  ===========================================
kind           implementation                         parameters
=============  =====================================  ===========================================
constant       :class:`ConstantDelayProcess`          value_s
uniform        :class:`UniformDelayProcess`           min_s, max_s (independent per packet)
random_walk    :class:`RandomWalkDelayProcess`        min_s, max_s, max_slope, initial_s
trace          :class:`TraceDelayProcess`             path, loop, scale
=============  =====================================  ===========================================

New kinds: subclass :class:`DelayProcess`, set ``kind`` and ``config_type``, implement
``from_config`` and ``delay``, and decorate the class with :func:`register_delay`.
"""

from __future__ import annotations

import bisect
import math
from abc import ABC, abstractmethod
from pathlib import Path
from typing import Any, ClassVar, TypeVar

import numpy as np

from rpbc_dist.netem.rng import UniformSource, as_uniform_source
from rpbc_dist.schemas.network import ConstantDelay, RandomWalkDelay, TraceDelay, UniformDelay


class DelayProcess(ABC):
    """One directed channel's delay process."""

    kind: ClassVar[str]
    config_type: ClassVar[type]

    @classmethod
    @abstractmethod
    def from_config(
        cls, cfg: Any, src: UniformSource, base_dir: Path | None = None
    ) -> DelayProcess:
        """Build the process from its configuration, a uniform stream and the folder that
        relative file paths in the configuration refer to."""

    @abstractmethod
    def delay(self, t_send: float) -> float:
        """Delay T ≥ 0 [s] of the packet sent at ``t_send`` [s].

        Called once per packet in send order (non-decreasing ``t_send``)."""

    def resume(self, t_last: float, delay_last: float) -> None:
        """Continue from another process's state after a run-time reconfiguration: the previous
        packet was sent at ``t_last`` [s] with delay ``delay_last`` [s].  Default: ignored
        (memoryless processes)."""
        del t_last, delay_last


_D = TypeVar("_D", bound=type[DelayProcess])
_DELAY_KINDS: dict[str, type[DelayProcess]] = {}


def register_delay(cls: _D) -> _D:
    """Class decorator: make ``cls`` the implementation of delay kind ``cls.kind``."""
    _DELAY_KINDS[cls.kind] = cls
    return cls


def delay_kinds() -> dict[str, type[DelayProcess]]:
    """Registered delay kinds → implementation classes."""
    return dict(_DELAY_KINDS)


def build_delay(
    cfg: Any,
    rng: np.random.Generator | UniformSource,
    base_dir: str | Path | None = None,
) -> DelayProcess:
    """Build the delay process for configuration ``cfg`` (looked up by ``cfg.kind``).

    ``rng`` is the channel's ``"delay"`` stream (a generator, or a :class:`UniformSource` to
    continue an existing stream); ``base_dir`` is the folder relative trace paths refer to
    (default: the current directory).
    """
    kind = getattr(cfg, "kind", None)
    cls = _DELAY_KINDS.get(kind) if isinstance(kind, str) else None
    if cls is None:
        raise ValueError(f"unknown delay kind {kind!r} (known: {sorted(_DELAY_KINDS)})")
    if not isinstance(cfg, cls.config_type):
        raise TypeError(f"delay kind {kind!r} expects {cls.config_type.__name__}, got "
                        f"{type(cfg).__name__}")
    return cls.from_config(cfg, as_uniform_source(rng), None if base_dir is None else
                           Path(base_dir))


# --------------------------------------------------------------------------- constant
@register_delay
class ConstantDelayProcess(DelayProcess):
    """T_k = value_s."""

    kind = "constant"
    config_type = ConstantDelay

    def __init__(self, value_s: float):
        self.value_s = float(value_s)

    @classmethod
    def from_config(
        cls, cfg: ConstantDelay, src: UniformSource, base_dir: Path | None = None
    ) -> ConstantDelayProcess:
        return cls(cfg.value_s)

    def delay(self, t_send: float) -> float:
        return self.value_s


# --------------------------------------------------------------------------- uniform
@register_delay
class UniformDelayProcess(DelayProcess):
    """T_k ~ U[min_s, max_s], independent per packet (packets may overtake each other)."""

    kind = "uniform"
    config_type = UniformDelay

    def __init__(self, min_s: float, max_s: float, src: UniformSource):
        self.min_s = float(min_s)
        self.width_s = float(max_s) - self.min_s
        self._next = src.next

    @classmethod
    def from_config(
        cls, cfg: UniformDelay, src: UniformSource, base_dir: Path | None = None
    ) -> UniformDelayProcess:
        return cls(cfg.min_s, cfg.max_s, src)

    def delay(self, t_send: float) -> float:
        return self.min_s + self.width_s * self._next()


# --------------------------------------------------------------------------- random walk
def fold_into(x: float, lo: float, hi: float) -> float:
    """Reflect ``x`` into [lo, hi] at both bounds, as often as needed (a triangle wave).

    The map is 1-Lipschitz and the identity on [lo, hi], so a step of size d from a point
    inside the interval moves the result by at most |d|."""
    if lo <= x <= hi:
        return x
    w = hi - lo
    if w <= 0.0:
        return lo
    if x > hi:
        x = 2.0 * hi - x  # one reflection covers every step shorter than the width
    else:
        x = 2.0 * lo - x
    if not lo <= x <= hi:
        y = (x - lo) % (2.0 * w)
        x = lo + (2.0 * w - y if y > w else y)
    return min(max(x, lo), hi)


@register_delay
class RandomWalkDelayProcess(DelayProcess):
    """Bounded, slope-limited random walk (the paper's delay model).

    Between consecutive packets sent at t_{k−1} and t_k the delay moves by
    ΔT = max_slope · (t_k − t_{k−1}) · u, u ~ U[−1, 1], reflected into [min_s, max_s].  Hence
    min_s ≤ T_k ≤ max_s, |T_k − T_{k−1}| ≤ max_slope · (t_k − t_{k−1}), and, since
    max_slope < 1, t_k + T_k ≥ t_{k−1} + T_{k−1}: packets never overtake each other.  The last
    property is also enforced against floating-point rounding (the arrival time t_k + T_k, as
    computed in floats, never decreases), which can only nudge T_k by an ulp.

    The first packet gets ``initial_s`` (default: drawn uniformly in the bounds).  A send time
    earlier than the previous one (a caller error) is treated as Δt = 0, without the FIFO
    guarantee for that packet.
    """

    kind = "random_walk"
    config_type = RandomWalkDelay

    def __init__(
        self,
        min_s: float,
        max_s: float,
        max_slope: float,
        src: UniformSource,
        initial_s: float | None = None,
    ):
        if not 0.0 <= min_s <= max_s:
            raise ValueError("need 0 <= min_s <= max_s")
        if not 0.0 <= max_slope < 1.0:
            raise ValueError("need 0 <= max_slope < 1")
        self.min_s = float(min_s)
        self.max_s = float(max_s)
        self.max_slope = float(max_slope)
        self._two_slope = 2.0 * self.max_slope
        self._initial = None if initial_s is None else min(max(float(initial_s), min_s), max_s)
        self._next = src.next
        self._t: float | None = None  # send time of the previous packet [s]
        self._T = 0.0  # walk value at the previous packet [s]
        self._arr = -math.inf  # arrival time of the previous packet [s]

    @classmethod
    def from_config(
        cls, cfg: RandomWalkDelay, src: UniformSource, base_dir: Path | None = None
    ) -> RandomWalkDelayProcess:
        return cls(cfg.min_s, cfg.max_s, cfg.max_slope, src, cfg.initial_s)

    @property
    def current_s(self) -> float | None:
        """Walk value at the last packet [s] (None before the first packet)."""
        return None if self._t is None else self._T

    def resume(self, t_last: float, delay_last: float) -> None:
        """Continue the walk from ``delay_last`` clipped into this process's bounds, as if the
        previous packet had been sent at ``t_last``.  If the clip moves the value, packets sent
        around the reconfiguration may overtake each other once."""
        T = min(max(float(delay_last), self.min_s), self.max_s)
        self._t = float(t_last)
        self._T = T
        self._arr = self._t + T if T == delay_last else -math.inf

    def delay(self, t_send: float) -> float:
        t_prev = self._t
        if t_prev is None:
            T = self._initial
            if T is None:
                T = self.min_s + (self.max_s - self.min_s) * self._next()
        else:
            dt = t_send - t_prev
            if dt < 0.0:
                dt = 0.0
            T = self._T + self._two_slope * dt * (self._next() - 0.5)
            if T > self.max_s or T < self.min_s:
                T = fold_into(T, self.min_s, self.max_s)
        self._t = t_send
        self._T = T
        arr = t_send + T
        if arr < self._arr and t_prev is not None and t_send >= t_prev:
            # only possible through rounding: keep FIFO order exactly
            T = self._arr - t_send
            while t_send + T < self._arr:
                T = math.nextafter(T, math.inf)
            arr = t_send + T
        self._arr = arr
        return T


# --------------------------------------------------------------------------- trace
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
            raise TraceFileError(
                f"{where}: expected two values 't_s,delay_s', got {raw.strip()!r}"
            )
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


@register_delay
class TraceDelayProcess(DelayProcess):
    """Replay of a recorded delay trace with zero-order hold.

    T(t) = scale · d_i for the last row i with t_i ≤ t; before the first row, the first value.
    Without ``loop`` the last value holds for ever.  With ``loop`` the trace repeats with period
    P = t_{n−1} − t_0 + h, where h = t_{n−1} − t_{n−2} is the last row spacing (each row of an
    evenly sampled trace is held for one sample interval; a one-row trace is constant):
    T(t) = T(t_0 + (t − t_0) mod P) for t ≥ t_0.
    """

    kind = "trace"
    config_type = TraceDelay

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
    def from_config(
        cls, cfg: TraceDelay, src: UniformSource, base_dir: Path | None = None
    ) -> TraceDelayProcess:
        path = Path(cfg.path).expanduser()
        if not path.is_absolute():
            path = (base_dir if base_dir is not None else Path.cwd()) / path
        times, delays = load_trace(path)
        return cls(times, delays, loop=cfg.loop, scale=cfg.scale, source=str(path))

    def delay(self, t_send: float) -> float:
        if t_send > self.t_end and self.loop and self.period_s > 0.0:
            t_send = self.t0 + (t_send - self.t0) % self.period_s
        i = bisect.bisect_right(self.times, t_send) - 1
        return self.delays[i if i > 0 else 0]

