"""Seeded random streams for the channel impairments.

Every directed channel ``src → dst`` and every impairment on it (``"delay"``, ``"loss"``,
``"dup"``, …) draws from its own :class:`numpy.random.Generator`, derived from
``(seed, src, dst, stream)`` with :class:`numpy.random.SeedSequence`.  The streams are
statistically independent, so one channel's decisions never depend on the traffic on another
channel, and changing one impairment's parameters never changes another impairment's draws.

The stream name enters through a *stable* hash (BLAKE2b), not Python's per-process salted
``hash()``, so a given seed reproduces the same run in every process and on every host.
"""

from __future__ import annotations

import hashlib

import numpy as np

# Domain tag: keeps netem streams apart from other components that derive streams from the
# same scenario seed with their own SeedSequence.
_DOMAIN = "rpbc_dist.netem"
_MASK64 = (1 << 64) - 1


def stable_hash(name: str) -> int:
    """64-bit hash of ``name`` that is identical in every process (BLAKE2b of its UTF-8)."""
    return int.from_bytes(hashlib.blake2b(name.encode("utf-8"), digest_size=8).digest(), "little")


def channel_seed_sequence(seed: int, src: int, dst: int, stream: str) -> np.random.SeedSequence:
    """The SeedSequence of stream ``stream`` on the directed channel ``src → dst``.

    ``seed`` may be any Python int (negative seeds are mapped modulo 2⁶⁴); ``src`` and ``dst``
    are agent ids (≥ 0).
    """
    if src < 0 or dst < 0:
        raise ValueError(f"agent ids must be >= 0, got src={src}, dst={dst}")
    return np.random.SeedSequence(
        entropy=seed & _MASK64,
        spawn_key=(stable_hash(_DOMAIN), int(src), int(dst), stable_hash(stream)),
    )


def channel_rng(seed: int, src: int, dst: int, stream: str) -> np.random.Generator:
    """Independent generator for impairment ``stream`` of the directed channel ``src → dst``."""
    return np.random.Generator(np.random.PCG64(channel_seed_sequence(seed, src, dst, stream)))


class UniformSource:
    """Buffered source of U[0, 1) floats drawn from a generator in blocks.

    Drawing one number at a time from numpy costs ~1 µs; drawing ``block`` at once and handing
    them out as Python floats costs a few tens of ns per number.  The sequence of values is
    exactly ``rng.random()`` called repeatedly, whatever the block size.
    """

    __slots__ = ("rng", "_block", "_buf", "_i")

    def __init__(self, rng: np.random.Generator, block: int = 1024):
        if block < 1:
            raise ValueError("block must be >= 1")
        self.rng = rng
        self._block = block
        self._buf: list[float] = []
        self._i = 0

    def next(self) -> float:
        """The next uniform number in [0, 1)."""
        i = self._i
        buf = self._buf
        if i >= len(buf):
            buf = self._buf = self.rng.random(self._block).tolist()
            i = 0
        self._i = i + 1
        return buf[i]


def as_uniform_source(rng: np.random.Generator | UniformSource) -> UniformSource:
    """Wrap a generator in a :class:`UniformSource` (a source is returned unchanged, so
    several processes built in turn from one source continue the same stream)."""
    return rng if isinstance(rng, UniformSource) else UniformSource(rng)
