"""The link-down impairment (rpbc_dist.netem.down)."""

from __future__ import annotations

import numpy as np

from rpbc_dist.netem.base import DROP, PASS
from rpbc_dist.netem.down import DownSchedule
from rpbc_dist.netem.registry import build_impairment
from rpbc_dist.schemas.network import DownWindow, LinkDown


def test_down_schedule_merges() -> None:
    s = DownSchedule(
        [
            DownWindow(start_s=2, end_s=3),
            DownWindow(start_s=1, end_s=2),
            DownWindow(start_s=2.5, end_s=4),
            DownWindow(start_s=6, end_s=7),
        ]
    )
    assert s.starts == [1, 6] and s.ends == [4, 7]
    assert not DownSchedule([])


def test_down_effect_and_passivity() -> None:
    d = build_impairment(
        LinkDown(windows=[DownWindow(start_s=1.0, end_s=2.0)]), np.random.default_rng(0)
    )
    assert (d.name, d.family, d.passive) == ("down", "down", False)
    assert [d.apply(t) for t in (0.5, 1.0, 1.5, 2.0)] == [PASS, DROP, DROP, PASS]
    assert d.max_delay_s == 0.0
    assert build_impairment(LinkDown(), np.random.default_rng(0)).passive
