"""Network emulation: seeded, pure models of impaired directed channels (DESIGN §2).

:mod:`~rpbc_dist.schemas.network` holds the pydantic configuration, :mod:`~rpbc_dist.netem.delay`
and :mod:`~rpbc_dist.netem.loss` the impairment processes, :mod:`~rpbc_dist.netem.channel` the
per-channel pipeline and :mod:`~rpbc_dist.netem.rng` the per-channel random streams.
"""

from rpbc_dist.netem.channel import Channel, ChannelSet, ChannelStats, DownSchedule, Duplicator
from rpbc_dist.netem.delay import (
    ConstantDelayProcess,
    DelayProcess,
    RandomWalkDelayProcess,
    TraceDelayProcess,
    TraceFileError,
    UniformDelayProcess,
    build_delay,
    load_trace,
    register_delay,
)
from rpbc_dist.netem.loss import (
    BernoulliLossProcess,
    GilbertElliottLossProcess,
    LossProcess,
    NoLossProcess,
    build_loss,
    register_loss,
)
from rpbc_dist.netem.rng import UniformSource, channel_rng

__all__ = [
    "BernoulliLossProcess",
    "Channel",
    "ChannelSet",
    "ChannelStats",
    "ConstantDelayProcess",
    "DelayProcess",
    "DownSchedule",
    "Duplicator",
    "GilbertElliottLossProcess",
    "LossProcess",
    "NoLossProcess",
    "RandomWalkDelayProcess",
    "TraceDelayProcess",
    "TraceFileError",
    "UniformDelayProcess",
    "UniformSource",
    "build_delay",
    "build_loss",
    "channel_rng",
    "load_trace",
    "register_delay",
    "register_loss",
]
