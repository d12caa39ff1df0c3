"""Network emulation: seeded, pure models of impaired directed channels (docs/design.md §2).

A channel is an ordered stack of named impairments (:mod:`~rpbc_dist.netem.channel`), each an
:class:`~rpbc_dist.netem.base.Impairment` of a registered kind (:mod:`~rpbc_dist.netem.registry`)
with its parameter model in :mod:`rpbc_dist.schemas.network`: delay kinds
(:mod:`~rpbc_dist.netem.delay`, :mod:`~rpbc_dist.netem.trace`), loss kinds
(:mod:`~rpbc_dist.netem.loss`), :mod:`~rpbc_dist.netem.duplicate`, :mod:`~rpbc_dist.netem.down`.
:mod:`~rpbc_dist.netem.rng` gives each impairment its random stream and
:mod:`~rpbc_dist.netem.reconfig` validates and applies run-time changes (``netem/set``).
"""

from rpbc_dist.netem.base import DROP, PASS, Effect, Impairment
from rpbc_dist.netem.channel import Channel, ChannelCounters, ChannelSet, Fate
from rpbc_dist.netem.delay import (
    ConstantDelayProcess,
    DelayProcess,
    RandomWalkDelayProcess,
    UniformDelayProcess,
)
from rpbc_dist.netem.down import DownSchedule
from rpbc_dist.netem.duplicate import Duplicator
from rpbc_dist.netem.loss import (
    BernoulliLossProcess,
    GilbertElliottLossProcess,
    LossProcess,
    NoLossProcess,
)
from rpbc_dist.netem.registry import build_impairment, impairment_kinds, register_impairment
from rpbc_dist.netem.rng import UniformSource, channel_rng
from rpbc_dist.netem.trace import TraceDelayProcess, TraceFileError, load_trace

__all__ = [
    "DROP",
    "PASS",
    "BernoulliLossProcess",
    "Channel",
    "ChannelCounters",
    "ChannelSet",
    "ConstantDelayProcess",
    "DelayProcess",
    "DownSchedule",
    "Duplicator",
    "Effect",
    "Fate",
    "GilbertElliottLossProcess",
    "Impairment",
    "LossProcess",
    "NoLossProcess",
    "RandomWalkDelayProcess",
    "TraceDelayProcess",
    "TraceFileError",
    "UniformDelayProcess",
    "UniformSource",
    "build_impairment",
    "channel_rng",
    "impairment_kinds",
    "load_trace",
    "register_impairment",
]
