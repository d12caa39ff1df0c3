"""One directed network channel: the impairment pipeline of :mod:`rpbc_dist.schemas.network`.

    packet sent at t_s ──► down windows ──► loss ──► duplication ──► delay ──► arrival time(s)

:class:`Channel` is pure: time is the argument of :meth:`Channel.transmit`, randomness comes from
per-channel, per-impairment streams (:func:`rpbc_dist.netem.rng.channel_rng` with the stream
names ``"delay"``, ``"loss"`` and ``"dup"``).  Each impairment is evaluated for *every* packet
sent, whether or not an earlier stage drops it, so the fate of packet k in one impairment
depends only on (seed, src, dst, its own parameters, the send times) — never on another
impairment's parameters and never on another channel.  E.g. raising the loss probability leaves
the delay of every delivered packet unchanged, and a link-down window does not shift the loss
pattern after it.

The same object serves the virtual-time runner (called millions of times in sweeps) and the
real-time netem router (called ~100×/s per channel); :meth:`Channel.transmit` costs about 1 µs.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rpbc_dist.netem.delay import DelayProcess, build_delay
from rpbc_dist.netem.loss import LossProcess, build_loss
from rpbc_dist.netem.rng import UniformSource, channel_rng
from rpbc_dist.schemas.network import ChannelModel, DownWindow, Duplication

if TYPE_CHECKING:
    from rpbc_dist.schemas.scenario import Scenario

STREAMS = ("delay", "loss", "dup")
"""Names of the per-channel random streams."""


# --------------------------------------------------------------------------- down windows
class DownSchedule:
    """Link-down windows: a packet sent at t is lost if t ∈ [start_s, end_s) of any window.

    Overlapping or touching windows are merged at construction; a lookup is a bisection."""

    __slots__ = ("starts", "ends")

    def __init__(self, windows: Iterable[DownWindow]):
        merged: list[list[float]] = []
        for w in sorted(windows, key=lambda w: (w.start_s, w.end_s)):
            if merged and w.start_s <= merged[-1][1]:
                merged[-1][1] = max(merged[-1][1], w.end_s)
            else:
                merged.append([w.start_s, w.end_s])
        self.starts = [a for a, _ in merged]
        self.ends = [b for _, b in merged]

    def __bool__(self) -> bool:
        return bool(self.starts)

    def is_down(self, t_send: float) -> bool:
        """True if the link is down at send time ``t_send`` [s]."""
        i = bisect.bisect_right(self.starts, t_send) - 1
        return i >= 0 and t_send < self.ends[i]


# --------------------------------------------------------------------------- duplication
class Duplicator:
    """With probability p a delivered packet is delivered twice, the copy ``extra_delay_s``
    [s] after the original.  One uniform per packet sent (none if p = 0)."""

    __slots__ = ("p", "extra_delay_s", "_next")

    def __init__(self, cfg: Duplication, src: UniformSource):
        self.p = float(cfg.p)
        self.extra_delay_s = float(cfg.extra_delay_s)
        self._next = src.next

    def duplicate(self) -> bool:
        """Draw the duplication decision for the next packet."""
        return self.p > 0.0 and self._next() < self.p


# --------------------------------------------------------------------------- statistics
@dataclass(frozen=True)
class ChannelStats:
    """Counters of one directed channel since construction (or :meth:`Channel.reset_stats`).

    ``delivered`` counts packets, not copies (arrivals = delivered + duplicated).  Delay
    statistics [s] are over the delivered packets' realised delays (originals only); they are
    None before the first delivery.
    """

    src: int
    dst: int
    sent: int
    delivered: int
    dropped_down: int
    dropped_loss: int
    duplicated: int
    delay_min_s: float | None
    delay_mean_s: float | None
    delay_max_s: float | None

    @property
    def dropped(self) -> int:
        """Packets dropped for any reason."""
        return self.dropped_down + self.dropped_loss

    @property
    def loss_rate(self) -> float:
        """Fraction of sent packets dropped (0 if nothing was sent)."""
        return self.dropped / self.sent if self.sent else 0.0

    def as_dict(self) -> dict[str, Any]:
        """Plain dict (JSON-safe: no NaN), including ``dropped``."""
        d = asdict(self)
        d["dropped"] = self.dropped
        return d


# --------------------------------------------------------------------------- channel
class Channel:
    """The directed channel ``src → dst`` with impairment model ``model``.

    ``seed`` is the scenario seed; ``base_dir`` is the folder relative trace paths refer to
    (normally the scenario file's folder; default: the current directory).
    """

    def __init__(
        self,
        model: ChannelModel,
        seed: int,
        src: int,
        dst: int,
        base_dir: Path | None = None,
    ):
        self.src = int(src)
        self.dst = int(dst)
        self.seed = int(seed)
        self.base_dir = None if base_dir is None else Path(base_dir)
        self._streams = {
            name: UniformSource(channel_rng(self.seed, self.src, self.dst, name))
            for name in STREAMS
        }
        self._t_last: float | None = None  # send time of the previous packet [s]
        self._d_last = 0.0  # delay process value at the previous packet [s]
        self.reset_stats()
        self._install(model, None, None)

    # ------------------------------------------------------------------ configuration
    def _install(
        self,
        model: ChannelModel,
        old_delay: DelayProcess | None,
        old_loss: LossProcess | None,
    ) -> None:
        # Build everything first so that a bad model (e.g. a broken trace file) leaves the
        # channel unchanged.
        delay = build_delay(model.delay, self._streams["delay"], self.base_dir)
        loss = build_loss(model.loss, self._streams["loss"])
        dup = Duplicator(model.duplicate, self._streams["dup"])
        down = DownSchedule(model.down)
        if old_loss is not None:
            loss.resume(old_loss)
        if old_delay is not None and self._t_last is not None:
            delay.resume(self._t_last, self._d_last)
        self.model = model
        self.delay_process = delay
        self.loss_process = loss
        self.duplicator = dup
        self.down = down
        self._delay = delay.delay
        self._drop = loss.drop
        self._dup_p = dup.p
        self._dup_next = dup._next
        self._dup_extra = dup.extra_delay_s
        self._is_down = down.is_down if down else None

    def set_model(self, model: ChannelModel) -> None:
        """Reconfigure the channel at run time, from the next packet on.

        The random streams continue (no reseeding); a Gilbert–Elliott state carries over; a
        random-walk delay continues from the current delay clipped into the new bounds.
        Counters are kept."""
        self._install(model, self.delay_process, self.loss_process)

    # ------------------------------------------------------------------ packets
    def transmit(self, t_send: float) -> list[float]:
        """Arrival times [s] of the packet sent at ``t_send`` [s]: [] if dropped, one time if
        delivered, two (original, copy) if duplicated.  Call once per packet in send order."""
        self.sent += 1
        d = self._delay(t_send)
        self._t_last = t_send
        self._d_last = d
        lost = self._drop(t_send)
        dup = self._dup_p > 0.0 and self._dup_next() < self._dup_p
        if self._is_down is not None and self._is_down(t_send):
            self.dropped_down += 1
            return []
        if lost:
            self.dropped_loss += 1
            return []
        self.delivered += 1
        self._d_sum += d
        if d < self._d_min:
            self._d_min = d
        if d > self._d_max:
            self._d_max = d
        arrival = t_send + d
        if dup:
            self.duplicated += 1
            return [arrival, arrival + self._dup_extra]
        return [arrival]

    # ------------------------------------------------------------------ statistics
    def reset_stats(self) -> None:
        """Zero the counters and delay statistics."""
        self.sent = 0
        self.delivered = 0
        self.dropped_down = 0
        self.dropped_loss = 0
        self.duplicated = 0
        self._d_sum = 0.0
        self._d_min = math.inf
        self._d_max = -math.inf

    @property
    def dropped(self) -> int:
        """Packets dropped for any reason."""
        return self.dropped_down + self.dropped_loss

    def stats(self) -> ChannelStats:
        """Snapshot of the counters and delay statistics."""
        n = self.delivered
        return ChannelStats(
            src=self.src,
            dst=self.dst,
            sent=self.sent,
            delivered=n,
            dropped_down=self.dropped_down,
            dropped_loss=self.dropped_loss,
            duplicated=self.duplicated,
            delay_min_s=self._d_min if n else None,
            delay_mean_s=self._d_sum / n if n else None,
            delay_max_s=self._d_max if n else None,
        )

    def __repr__(self) -> str:
        return (f"Channel({self.src}->{self.dst}, delay={self.model.delay.kind}, "
                f"loss={self.model.loss.kind}, sent={self.sent}, dropped={self.dropped})")


# --------------------------------------------------------------------------- all channels
class ChannelSet(Mapping[tuple[int, int], Channel]):
    """All directed channels of a scenario, keyed by (src, dst)."""

    def __init__(self, channels: Mapping[tuple[int, int], Channel]):
        self._channels = dict(channels)

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> ChannelSet:
        """One :class:`Channel` per directed channel of the scenario's graph, with the model
        ``scenario.channel_model(src, dst)``, the scenario seed, and trace paths relative to
        the scenario file's folder."""
        from rpbc_dist.schemas.scenario import scenario_dir

        base = scenario_dir(scenario)
        return cls({
            (s, d): Channel(scenario.channel_model(s, d), scenario.seed, s, d, base)
            for s, d in scenario.directed_channels()
        })

    def __getitem__(self, key: tuple[int, int]) -> Channel:
        return self._channels[key]

    def __iter__(self) -> Iterator[tuple[int, int]]:
        return iter(self._channels)

    def __len__(self) -> int:
        return len(self._channels)

    def transmit(self, src: int, dst: int, t_send: float) -> list[float]:
        """Arrival times [s] of a packet sent on ``src → dst`` at ``t_send`` [s]."""
        return self._channels[(src, dst)].transmit(t_send)

    def set_model(self, src: int, dst: int, model: ChannelModel) -> None:
        """Reconfigure channel ``src → dst`` at run time (see :meth:`Channel.set_model`)."""
        self._channels[(src, dst)].set_model(model)

    def stats(self) -> dict[tuple[int, int], ChannelStats]:
        """Snapshot of every channel's statistics."""
        return {k: c.stats() for k, c in self._channels.items()}
