"""The duplication impairment (rpbc_dist.netem.duplicate)."""

from __future__ import annotations

import numpy as np
import pytest

from rpbc_dist.netem.base import PASS
from rpbc_dist.netem.duplicate import Duplicator
from rpbc_dist.netem.registry import build_impairment
from rpbc_dist.netem.rng import UniformSource
from rpbc_dist.schemas.network import Duplicate


def test_one_uniform_per_packet_and_none_at_p0() -> None:
    src = UniformSource(np.random.default_rng(4))
    ref = np.random.default_rng(4).random(1000)
    d = build_impairment(Duplicate(p=0.3, extra_delay_s=0.01), src)
    effects = [d.apply(0.01 * k) for k in range(1000)]
    assert effects == [(False, 0.0, 0.01) if u < 0.3 else PASS for u in ref]
    assert d.family == "duplicate" and d.max_delay_s == 0.01
    idle = Duplicator(0.0, 0.5, src)
    assert idle.passive and idle.apply(0.0) == PASS
    # p = 0 drew nothing: the stream continues where it was
    assert src.next() == np.random.default_rng(4).random(1001)[-1]


def test_rejects_bad_parameters() -> None:
    src = UniformSource(np.random.default_rng(0))
    with pytest.raises(ValueError):
        Duplicator(1.5, 0.0, src)
    with pytest.raises(ValueError):
        Duplicator(0.5, -1.0, src)
