"""Loss processes: whether each packet of a directed channel is dropped.

A :class:`LossProcess` is built from its configuration (:mod:`rpbc_dist.schemas.network`) by
:func:`build_loss`, which looks the implementation up by the configuration's ``kind``.  Its
:meth:`LossProcess.drop` is called once per packet, in send order, with the send time [s].
Every implementation draws a fixed number of uniforms per packet from its own stream, so the
decision for packet k depends only on the seed, the channel and k.

===============  ====================================  =========================================
kind             implementation                        parameters
===============  ====================================  =========================================
none             :class:`NoLossProcess`                —
bernoulli        :class:`BernoulliLossProcess`         p
gilbert_elliott  :class:`GilbertElliottLossProcess`    p_gb, p_bg, loss_good, loss_bad
===============  ====================================  =========================================

New kinds: subclass :class:`LossProcess`, set ``kind`` and ``config_type``, implement
``from_config`` and ``drop``, and decorate the class with :func:`register_loss`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, ClassVar, TypeVar

import numpy as np

from rpbc_dist.netem.rng import UniformSource, as_uniform_source
from rpbc_dist.schemas.network import BernoulliLoss, GilbertElliottLoss, NoLoss


class LossProcess(ABC):
    """One directed channel's loss process."""

    kind: ClassVar[str]
    config_type: ClassVar[type]

    @classmethod
    @abstractmethod
    def from_config(cls, cfg: Any, src: UniformSource) -> LossProcess:
        """Build the process from its configuration and a uniform stream."""

    @abstractmethod
    def drop(self, t_send: float) -> bool:
        """True if the packet sent at ``t_send`` [s] is lost.  Called once per packet in send
        order."""

    def resume(self, previous: LossProcess) -> None:
        """Take over the state of ``previous`` after a run-time reconfiguration.  Default:
        nothing to take over (memoryless processes)."""
        del previous


_L = TypeVar("_L", bound=type[LossProcess])
_LOSS_KINDS: dict[str, type[LossProcess]] = {}


def register_loss(cls: _L) -> _L:
    """Class decorator: make ``cls`` the implementation of loss kind ``cls.kind``."""
    _LOSS_KINDS[cls.kind] = cls
    return cls


def loss_kinds() -> dict[str, type[LossProcess]]:
    """Registered loss kinds → implementation classes."""
    return dict(_LOSS_KINDS)


def build_loss(cfg: Any, rng: np.random.Generator | UniformSource) -> LossProcess:
    """Build the loss process for configuration ``cfg`` (looked up by ``cfg.kind``);
    ``rng`` is the channel's ``"loss"`` stream (a generator, or a :class:`UniformSource` to
    continue an existing stream)."""
    kind = getattr(cfg, "kind", None)
    cls = _LOSS_KINDS.get(kind) if isinstance(kind, str) else None
    if cls is None:
        raise ValueError(f"unknown loss kind {kind!r} (known: {sorted(_LOSS_KINDS)})")
    if not isinstance(cfg, cls.config_type):
        raise TypeError(f"loss kind {kind!r} expects {cls.config_type.__name__}, got "
                        f"{type(cfg).__name__}")
    return cls.from_config(cfg, as_uniform_source(rng))


@register_loss
class NoLossProcess(LossProcess):
    """Never drops; draws nothing."""

    kind = "none"
    config_type = NoLoss

    @classmethod
    def from_config(cls, cfg: NoLoss, src: UniformSource) -> NoLossProcess:
        return cls()

    def drop(self, t_send: float) -> bool:
        return False


@register_loss
class BernoulliLossProcess(LossProcess):
    """Drops each packet independently with probability p (one uniform per packet)."""

    kind = "bernoulli"
    config_type = BernoulliLoss

    def __init__(self, p: float, src: UniformSource):
        if not 0.0 <= p <= 1.0:
            raise ValueError("p must lie in [0, 1]")
        self.p = float(p)
        self._next = src.next

    @classmethod
    def from_config(cls, cfg: BernoulliLoss, src: UniformSource) -> BernoulliLossProcess:
        return cls(cfg.p, src)

    def drop(self, t_send: float) -> bool:
        return self._next() < self.p


@register_loss
class GilbertElliottLossProcess(LossProcess):
    """Two-state Markov (bursty) loss with one transition per packet.

    For each packet: drop with probability loss_good or loss_bad according to the current
    state, then move Good→Bad with p_gb or Bad→Good with p_bg (two uniforms per packet).  The
    initial state (argument ``bad``; default None: drawn at the first packet with one more
    uniform) comes from the stationary distribution, P(bad) = p_gb / (p_gb + p_bg), so the loss
    process is stationary from the first packet; its mean loss rate is :attr:`stationary_loss`.
    Mean length of a bad sojourn: 1 / p_bg packets.
    """

    kind = "gilbert_elliott"
    config_type = GilbertElliottLoss

    def __init__(
        self,
        p_gb: float,
        p_bg: float,
        loss_good: float,
        loss_bad: float,
        src: UniformSource,
        bad: bool | None = None,
    ):
        for name, v in (("p_gb", p_gb), ("p_bg", p_bg), ("loss_good", loss_good),
                        ("loss_bad", loss_bad)):
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"{name} must lie in [0, 1]")
        if p_gb + p_bg <= 0.0:
            raise ValueError("p_gb + p_bg must be > 0")
        self.p_gb = float(p_gb)
        self.p_bg = float(p_bg)
        self.loss_good = float(loss_good)
        self.loss_bad = float(loss_bad)
        self._next = src.next
        self.bad: bool | None = bad
        """Current state (True: bad); None until the first packet draws it."""

    @classmethod
    def from_config(
        cls, cfg: GilbertElliottLoss, src: UniformSource
    ) -> GilbertElliottLossProcess:
        return cls(cfg.p_gb, cfg.p_bg, cfg.loss_good, cfg.loss_bad, src)

    @property
    def stationary_loss(self) -> float:
        """Long-run fraction of dropped packets: (p_bg·loss_good + p_gb·loss_bad)/(p_gb + p_bg)."""
        return (self.p_bg * self.loss_good + self.p_gb * self.loss_bad) / (self.p_gb + self.p_bg)

    def resume(self, previous: LossProcess) -> None:
        """Keep the Markov state of a previous Gilbert–Elliott process."""
        if isinstance(previous, GilbertElliottLossProcess) and previous.bad is not None:
            self.bad = previous.bad

    def drop(self, t_send: float) -> bool:
        nxt = self._next
        bad = self.bad
        if bad is None:  # first packet: stationary initial state
            bad = self.bad = nxt() < self.p_gb / (self.p_gb + self.p_bg)
        if bad:
            lost = nxt() < self.loss_bad
            if nxt() < self.p_bg:
                self.bad = False
        else:
            lost = nxt() < self.loss_good
            if nxt() < self.p_gb:
                self.bad = True
        return lost
