"""Loss impairments (family ``"loss"``): whether each packet of a directed channel is dropped.

Each kind is an :class:`~rpbc_dist.netem.base.Impairment` whose :meth:`LossProcess.drop` is
called once per packet, in send order, with the send time [s].  Every implementation draws a
fixed number of uniforms per packet from its own stream, so the decision for packet k depends
only on the seed, the channel, the impairment's name and k.

===============  ====================================  =========================================
kind             implementation                        parameters
===============  ====================================  =========================================
none             :class:`NoLossProcess`                —
bernoulli        :class:`BernoulliLossProcess`         p
gilbert_elliott  :class:`GilbertElliottLossProcess`    p_gb, p_bg, loss_good, loss_bad
===============  ====================================  =========================================
"""

from __future__ import annotations

from abc import abstractmethod
from pathlib import Path

from rpbc_dist.netem.base import DROP, PASS, Effect, Impairment
from rpbc_dist.netem.rng import UniformSource
from rpbc_dist.schemas.network import BernoulliLoss, GilbertElliottLoss, NoLoss


class LossProcess(Impairment):
    """Base of the loss kinds: :meth:`apply` drops the packet when :meth:`drop` says so."""

    family = "loss"

    @abstractmethod
    def drop(self, t_send: float) -> bool:
        """True if the packet sent at ``t_send`` [s] is lost.  Called once per packet in send
        order."""

    def apply(self, t_send: float) -> Effect:
        """:data:`DROP` if :meth:`drop`, else :data:`PASS`."""
        return DROP if self.drop(t_send) else PASS


class NoLossProcess(LossProcess):
    """Never drops; draws nothing."""

    kind = "none"
    params_type = NoLoss

    passive = True

    @classmethod
    def from_params(
        cls, params: NoLoss, src: UniformSource, base_dir: Path | None = None
    ) -> NoLossProcess:
        """No parameters."""
        return cls()

    def drop(self, t_send: float) -> bool:
        """Never."""
        return False


class BernoulliLossProcess(LossProcess):
    """Drops each packet independently with probability p (one uniform per packet)."""

    kind = "bernoulli"
    params_type = BernoulliLoss

    def __init__(self, p: float, src: UniformSource):
        if not 0.0 <= p <= 1.0:
            raise ValueError("p must lie in [0, 1]")
        self.p = float(p)
        self._next = src.next

    @classmethod
    def from_params(
        cls, params: BernoulliLoss, src: UniformSource, base_dir: Path | None = None
    ) -> BernoulliLossProcess:
        """From ``p``."""
        return cls(params.p, src)

    def drop(self, t_send: float) -> bool:
        """U < p, u ~ U[0, 1)."""
        return self._next() < self.p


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
    params_type = GilbertElliottLoss

    def __init__(
        self,
        p_gb: float,
        p_bg: float,
        loss_good: float,
        loss_bad: float,
        src: UniformSource,
        bad: bool | None = None,
    ):
        for name, v in (
            ("p_gb", p_gb),
            ("p_bg", p_bg),
            ("loss_good", loss_good),
            ("loss_bad", loss_bad),
        ):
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
    def from_params(
        cls, params: GilbertElliottLoss, src: UniformSource, base_dir: Path | None = None
    ) -> GilbertElliottLossProcess:
        """From ``p_gb``, ``p_bg``, ``loss_good``, ``loss_bad``."""
        return cls(params.p_gb, params.p_bg, params.loss_good, params.loss_bad, src)

    @property
    def stationary_loss(self) -> float:
        """Long-run fraction of dropped packets: (p_bg·loss_good + p_gb·loss_bad)/(p_gb + p_bg)."""
        return (self.p_bg * self.loss_good + self.p_gb * self.loss_bad) / (self.p_gb + self.p_bg)

    def resume(self, previous: Impairment, t_last: float | None = None) -> None:
        """Keep the Markov state of a previous Gilbert–Elliott process."""
        if isinstance(previous, GilbertElliottLossProcess) and previous.bad is not None:
            self.bad = previous.bad

    def drop(self, t_send: float) -> bool:
        """Drop with the current state's probability, then one Markov transition."""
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
