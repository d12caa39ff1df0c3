"""Configuration of one directed network channel (the scenario's ``network`` section).

A channel is a fixed pipeline of independent impairments, each a registered component with its
own documented parameters (in the spirit of Toxiproxy's *toxics*)::

    packet sent at t_s ──► down windows ──► loss ──► duplication ──► delay ──► arrival time(s)

Every impairment is optional; a channel without any delivers each packet at its send time.
Times are in seconds of the sender's run clock (t = 0 at the experiment start).
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


# --------------------------------------------------------------------------- delay models
class ConstantDelay(_Strict):
    """T(t) = value_s."""

    kind: Literal["constant"] = "constant"
    value_s: float = Field(0.0, ge=0.0, description="one-way delay [s]")


class UniformDelay(_Strict):
    """T ~ U[min_s, max_s], drawn independently per packet (may reorder packets)."""

    kind: Literal["uniform"] = "uniform"
    min_s: float = Field(ge=0.0, description="lower bound [s]")
    max_s: float = Field(ge=0.0, description="upper bound [s]")

    @model_validator(mode="after")
    def _bounds(self) -> UniformDelay:
        if self.max_s < self.min_s:
            raise ValueError("max_s must be >= min_s")
        return self


class RandomWalkDelay(_Strict):
    """Bounded random walk with slope limit (the paper's model).

    Between consecutive packets sent at t_{k-1} and t_k the delay changes by
    ΔT = max_slope · (t_k − t_{k−1}) · u, u ~ U[−1, 1], reflected into [min_s, max_s], so
    |dT/dt| ≤ max_slope < 1 and packets never overtake each other (paper Assumption 1, eq. 9).
    """

    kind: Literal["random_walk"] = "random_walk"
    min_s: float = Field(ge=0.0, description="lower bound [s]")
    max_s: float = Field(ge=0.0, description="upper bound [s]")
    max_slope: float = Field(0.5, ge=0.0, lt=1.0, description="bound on |dT/dt| [s/s], < 1")
    initial_s: float | None = Field(
        None, ge=0.0, description="delay of the first packet [s]; default: drawn in bounds"
    )

    @model_validator(mode="after")
    def _bounds(self) -> RandomWalkDelay:
        if self.max_s < self.min_s:
            raise ValueError("max_s must be >= min_s")
        if self.initial_s is not None and not (self.min_s <= self.initial_s <= self.max_s):
            raise ValueError("initial_s must lie in [min_s, max_s]")
        return self


class TraceDelay(_Strict):
    """Replay of a recorded delay trace: a text/CSV file of ``t_s,delay_s`` rows (``#`` comments).

    The delay at send time t is the trace value at the last row with t_row ≤ t (zero-order
    hold); before the first row the first value is used.  With ``loop`` the trace repeats.
    """

    kind: Literal["trace"] = "trace"
    path: str = Field(description="trace file; relative paths are relative to the scenario file")
    loop: bool = False
    scale: float = Field(1.0, ge=0.0, description="multiplier applied to every delay")


DelayModel = Annotated[
    ConstantDelay | UniformDelay | RandomWalkDelay | TraceDelay, Field(discriminator="kind")
]


# --------------------------------------------------------------------------- loss models
class NoLoss(_Strict):
    kind: Literal["none"] = "none"


class BernoulliLoss(_Strict):
    """Each packet is dropped independently with probability p."""

    kind: Literal["bernoulli"] = "bernoulli"
    p: float = Field(ge=0.0, le=1.0, description="drop probability")


class GilbertElliottLoss(_Strict):
    """Two-state Markov (bursty) loss, one transition per packet.

    Good→Bad with p_gb, Bad→Good with p_bg; drop probability loss_good / loss_bad in each
    state.  Stationary loss rate = (p_bg·loss_good + p_gb·loss_bad) / (p_gb + p_bg).
    """

    kind: Literal["gilbert_elliott"] = "gilbert_elliott"
    p_gb: float = Field(ge=0.0, le=1.0, description="P(good → bad) per packet")
    p_bg: float = Field(ge=0.0, le=1.0, description="P(bad → good) per packet")
    loss_good: float = Field(0.0, ge=0.0, le=1.0, description="drop probability in good state")
    loss_bad: float = Field(1.0, ge=0.0, le=1.0, description="drop probability in bad state")

    @model_validator(mode="after")
    def _ergodic(self) -> GilbertElliottLoss:
        if self.p_gb + self.p_bg <= 0.0:
            raise ValueError("p_gb + p_bg must be > 0")
        return self

    @property
    def stationary_loss(self) -> float:
        return (self.p_bg * self.loss_good + self.p_gb * self.loss_bad) / (self.p_gb + self.p_bg)


LossModel = Annotated[NoLoss | BernoulliLoss | GilbertElliottLoss, Field(discriminator="kind")]


# --------------------------------------------------------------------------- other impairments
class Duplication(_Strict):
    """With probability p a delivered packet is delivered twice; the copy arrives
    ``extra_delay_s`` after the original."""

    p: float = Field(0.0, ge=0.0, le=1.0, description="duplication probability")
    extra_delay_s: float = Field(0.0, ge=0.0, description="copy lag after the original [s]")


class DownWindow(_Strict):
    """Link down (partition): every packet sent in [start_s, end_s) is lost."""

    start_s: float = Field(ge=0.0)
    end_s: float = Field(ge=0.0)

    @model_validator(mode="after")
    def _order(self) -> DownWindow:
        if self.end_s <= self.start_s:
            raise ValueError("end_s must be > start_s")
        return self


class ChannelModel(_Strict):
    """Full model of one directed channel."""

    delay: DelayModel = Field(default_factory=ConstantDelay)
    loss: LossModel = Field(default_factory=NoLoss)
    duplicate: Duplication = Field(default_factory=Duplication)
    down: list[DownWindow] = Field(default_factory=list)


class ChannelOverride(_Strict):
    """Per-channel override: fields given here replace the defaults' fields."""

    delay: DelayModel | None = None
    loss: LossModel | None = None
    duplicate: Duplication | None = None
    down: list[DownWindow] | None = None

    def apply(self, base: ChannelModel) -> ChannelModel:
        data = base.model_copy()
        for name in ("delay", "loss", "duplicate", "down"):
            value = getattr(self, name)
            if value is not None:
                setattr(data, name, value)
        return data
