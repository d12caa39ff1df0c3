"""Seeded random streams of the channel emulator (rpbc_dist.netem.rng)."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from rpbc_dist.netem.rng import UniformSource, channel_rng, stable_hash


def test_stable_hash_is_pinned() -> None:
    # Must never change: it decides every run's packet fates (and Python's hash() is salted).
    assert stable_hash("delay") == stable_hash("delay")
    assert stable_hash("delay") != stable_hash("loss")
    assert stable_hash("delay") == 0x5AE28AD6953EB794
    assert channel_rng(7, 1, 2, "delay").random() == 0.546137060464443


def test_channel_rng_streams_differ() -> None:
    draws = {
        key: tuple(channel_rng(*key).random(3))
        for key in [
            (0, 1, 2, "delay"),
            (0, 2, 1, "delay"),
            (0, 1, 2, "loss"),
            (1, 1, 2, "delay"),
            (0, 1, 3, "delay"),
            (-1, 1, 2, "delay"),
        ]
    }
    assert len(set(draws.values())) == len(draws)


def test_channel_rng_stable_across_processes() -> None:
    import subprocess
    import sys

    code = (
        "from rpbc_dist.netem.rng import channel_rng;"
        "print(repr(channel_rng(3, 0, 1, 'dup').random()))"
    )
    outs = {
        subprocess.run(
            [sys.executable, "-c", code],
            capture_output=True,
            text=True,
            check=True,
            env={"PYTHONHASHSEED": str(h)},
        ).stdout
        for h in (1, 2)
    }
    assert outs == {repr(channel_rng(3, 0, 1, "dup").random()) + "\n"}


@given(block=st.integers(1, 50), n=st.integers(0, 200))
def test_uniform_source_matches_generator(block: int, n: int) -> None:
    src = UniformSource(np.random.default_rng(5), block=block)
    got = [src.next() for _ in range(n)]
    np.testing.assert_array_equal(got, np.random.default_rng(5).random(n))
