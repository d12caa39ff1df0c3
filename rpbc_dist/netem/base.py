"""The impairment abstraction: one named, seeded, pure step of a channel's pipeline.

An :class:`Impairment` is built from a stack entry (its ``name`` and the parameter model of its
``kind``, :mod:`rpbc_dist.schemas.network`) and a uniform random stream.  For every packet sent
on its channel, in send order, :meth:`Impairment.apply` is called with the send time t [s] and
returns an :class:`Effect`: drop it or not, the delay it adds [s], the lag [s] of one extra
copy (or None).  Time is only the argument and randomness only the injected stream, so the
step is pure and reproducible; a fixed number of uniforms is drawn per call (independent of
what other impairments decide), which is what keeps impairments independent of each other.

The ``family`` of an impairment says what it does to packets, and is the ``reason`` recorded
for the packets it drops (``"down"``, ``"loss"``; ``"delay"`` and ``"duplicate"`` never drop).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from pathlib import Path
from typing import Any, ClassVar

from rpbc_dist.netem.rng import UniformSource

Effect = tuple[bool, float, "float | None"]
"""What one impairment does to one packet, ``(drop, delay_s, copy_lag_s)``:

* ``drop`` — the packet is lost (the first dropping impairment of the stack is its cause);
* ``delay_s`` — delay added to every copy of the packet [s] (≥ 0);
* ``copy_lag_s`` — one extra copy arriving this long after the original [s], or None.

A plain tuple, not a NamedTuple: it is built for every packet and every impairment, and a
tuple costs ~25 ns where a NamedTuple costs ~300 ns."""

PASS: Effect = (False, 0.0, None)
"""The packet goes through untouched."""
DROP: Effect = (True, 0.0, None)
"""The packet is lost."""


class Impairment(ABC):
    """One named impairment of a directed channel.

    Subclasses set ``kind`` (the key of the registry and of the parameter model),
    ``family`` and ``params_type``, and implement :meth:`from_params` and :meth:`apply`.
    The builder (:func:`rpbc_dist.netem.registry.build_impairment`) sets :attr:`name` and
    :attr:`params` after construction.
    """

    kind: ClassVar[str]
    """Kind name (``"bernoulli"``, ``"random_walk"``, …)."""
    family: ClassVar[str]
    """``"delay"``, ``"loss"``, ``"duplicate"``, ``"down"`` (or a new family): the drop reason."""
    params_type: ClassVar[type]
    """Parameter model of the kind (a class of :mod:`rpbc_dist.schemas.network`)."""

    name: str = ""
    """Name on the channel (and of the random stream it draws from)."""
    params: Any = None
    """The stack entry it was built from (name + parameters)."""
    passive: bool = False
    """True if :meth:`apply` is :data:`PASS` for every packet and draws nothing (the channel
    then skips the call; a pure optimisation)."""

    @classmethod
    @abstractmethod
    def from_params(cls, params: Any, src: UniformSource, base_dir: Path | None) -> Impairment:
        """Build from the parameter model ``params``, the uniform stream ``src`` and the folder
        relative file paths of the parameters refer to (None: the current directory)."""

    @abstractmethod
    def apply(self, t_send: float) -> Effect:
        """The effect on the packet sent at ``t_send`` [s]; called once per packet sent on the
        channel, in send order (non-decreasing ``t_send``), whatever other impairments do."""

    def resume(self, previous: Impairment, t_last: float | None) -> None:
        """Continue from ``previous``, the impairment of the same name this one replaces at run
        time; ``t_last`` is the send time of the channel's last packet [s] (None before the
        first).  Default: nothing to take over (memoryless impairments)."""
        del previous, t_last

    @property
    def max_delay_s(self) -> float:
        """Upper bound of the delay this impairment adds to any copy [s] (copy lag included)."""
        return 0.0

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r})"
