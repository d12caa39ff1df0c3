"""Delay impairments (family ``"delay"``): the one-way delay T_k [s] each packet gets.

Each kind is an :class:`~rpbc_dist.netem.base.Impairment` whose :meth:`DelayProcess.delay` is
called once per packet, in send order, with the send time t_k [s]; the packet arrives at
t_k + T_k (plus the delays of the other delay impairments of the stack).  Randomness comes only
from the injected uniform stream, time only from the argument: the processes are pure and
reproducible.

* ``constant`` — :class:`ConstantDelayProcess` (value_s);
* ``uniform`` — :class:`UniformDelayProcess` (min_s, max_s; independent per packet);
* ``random_walk`` — :class:`RandomWalkDelayProcess` (min_s, max_s, max_slope, initial_s);
* ``trace`` — :class:`rpbc_dist.netem.trace.TraceDelayProcess` (path, loop, scale).
"""

from __future__ import annotations

import math
from abc import abstractmethod
from pathlib import Path

from rpbc_dist.netem.base import Effect, Impairment
from rpbc_dist.netem.rng import UniformSource
from rpbc_dist.schemas.network import ConstantDelay, RandomWalkDelay, UniformDelay


class DelayProcess(Impairment):
    """Base of the delay kinds: :meth:`apply` delays every copy by :meth:`delay`."""

    family = "delay"
    last_s: float | None = None
    """Delay of the last packet [s] (None before the first): what a replacing walk resumes
    from."""

    @abstractmethod
    def delay(self, t_send: float) -> float:
        """Delay T ≥ 0 [s] of the packet sent at ``t_send`` [s].

        Called once per packet in send order (non-decreasing ``t_send``)."""

    def apply(self, t_send: float) -> Effect:
        """Delay the packet by T = :meth:`delay` (t_send) [s]."""
        d = self.last_s = self.delay(t_send)
        return (False, d, None)

    def resume(self, previous: Impairment, t_last: float | None) -> None:
        """Take over the delay of the last packet (:attr:`last_s`) of ``previous`` if it is a
        delay impairment, so that it survives replacements with no packet in between."""
        if isinstance(previous, DelayProcess):
            self.last_s = previous.last_s


# --------------------------------------------------------------------------- constant
class ConstantDelayProcess(DelayProcess):
    """T_k = value_s [s]; draws nothing."""

    kind = "constant"
    params_type = ConstantDelay

    def __init__(self, value_s: float):
        self.value_s = float(value_s)
        self._effect = (False, self.value_s, None)

    @classmethod
    def from_params(
        cls, params: ConstantDelay, src: UniformSource, base_dir: Path | None = None
    ) -> ConstantDelayProcess:
        """From ``value_s``."""
        return cls(params.value_s)

    def delay(self, t_send: float) -> float:
        """value_s [s]."""
        return self.value_s

    def apply(self, t_send: float) -> Effect:
        """Delay by value_s [s]."""
        self.last_s = self.value_s
        return self._effect

    @property
    def max_delay_s(self) -> float:
        """value_s [s]."""
        return self.value_s


# --------------------------------------------------------------------------- uniform
class UniformDelayProcess(DelayProcess):
    """T_k ~ U[min_s, max_s] [s], independent per packet (packets may overtake each other);
    one uniform per packet."""

    kind = "uniform"
    params_type = UniformDelay

    def __init__(self, min_s: float, max_s: float, src: UniformSource):
        self.min_s = float(min_s)
        self.width_s = float(max_s) - self.min_s
        self._next = src.next

    @classmethod
    def from_params(
        cls, params: UniformDelay, src: UniformSource, base_dir: Path | None = None
    ) -> UniformDelayProcess:
        """From ``min_s``, ``max_s``."""
        return cls(params.min_s, params.max_s, src)

    def delay(self, t_send: float) -> float:
        """min_s + (max_s − min_s)·u, u ~ U[0, 1) [s]."""
        return self.min_s + self.width_s * self._next()

    @property
    def max_delay_s(self) -> float:
        """max_s [s]."""
        return self.min_s + self.width_s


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
    params_type = RandomWalkDelay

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
    def from_params(
        cls, params: RandomWalkDelay, src: UniformSource, base_dir: Path | None = None
    ) -> RandomWalkDelayProcess:
        """From ``min_s``, ``max_s``, ``max_slope``, ``initial_s``."""
        return cls(params.min_s, params.max_s, params.max_slope, src, params.initial_s)

    @property
    def max_delay_s(self) -> float:
        """max_s [s]."""
        return self.max_s

    @property
    def current_s(self) -> float | None:
        """Walk value at the last packet [s] (None before the first packet)."""
        return None if self._t is None else self._T

    def resume(self, previous: Impairment, t_last: float | None) -> None:
        """Continue from the delay of the last packet of ``previous`` (any delay kind), see
        :meth:`continue_from`; nothing to continue before the channel's first packet or
        after a non-delay impairment."""
        super().resume(previous, t_last)
        if t_last is not None and self.last_s is not None:
            self.continue_from(t_last, self.last_s)

    def continue_from(self, t_last: float, delay_last: float) -> None:
        """Continue the walk from ``delay_last`` [s] clipped into this process's bounds, as if
        the previous packet had been sent at ``t_last`` [s].  If the clip moves the value,
        packets sent around the reconfiguration may overtake each other once."""
        T = min(max(float(delay_last), self.min_s), self.max_s)
        self._t = float(t_last)
        self._T = T
        self._arr = self._t + T if T == delay_last else -math.inf

    def delay(self, t_send: float) -> float:
        """T_k = fold(T_{k−1} + max_slope·(t_k − t_{k−1})·u), u ~ U[−1, 1) [s] (first packet:
        ``initial_s`` or U[min_s, max_s)); FIFO-safe against rounding."""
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
