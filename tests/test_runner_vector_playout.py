"""VecPlayout against Playout, the per-channel reference: random arrivals (jitter, reordering,
losses, bursts, delay steps that trigger resyncs, clock drift), fixed and adaptive depth;
every decision and counter equal at every tick."""

from __future__ import annotations

import numpy as np
import pytest

from rpbc_dist.runner.vector_playout import VecPlayout
from rpbc_dist.wvm.playout import Playout, PlayoutConfig

T = 10_000_000  # ns


def _cfgs(adaptive: bool) -> list[PlayoutConfig]:
    return [
        PlayoutConfig(T, depth_ns=d, margin_ns=T, adaptive=adaptive, resync_after=5, window=64)
        for d in (0, 3 * T, 7 * T, 20 * T)
    ]


@pytest.mark.parametrize("adaptive", [False, True], ids=["fixed", "adaptive"])
def test_vector_playout_equals_playout(adaptive: bool) -> None:
    rng = np.random.default_rng(3 if adaptive else 4)
    cfgs = _cfgs(adaptive)
    n, R = len(cfgs), 3
    ref = [Playout(c) for c in cfgs]
    vec = VecPlayout(cfgs, 1, 4)
    base = np.array([20, 35, 5, 60]) * T  # transit per channel, with steps below
    pending: list[tuple[int, int, int]] = []  # (t_recv, channel, seq)
    for k in range(1, 1500):
        t = k * T
        if k in (500, 900):
            base = base + np.array([40, 0, 90, 15]) * T  # delay steps: late runs, resyncs
        for c in range(n):
            if rng.random() < 0.15 or (700 < k < 720 and c == 1):
                continue  # lost (a burst longer than the redundancy on channel 1)
            jitter = int(rng.integers(0, 6 * T))
            pending.append((t + int(base[c]) + jitter + k * 20, c, k))  # + clock drift
        due = sorted(p for p in pending if p[0] <= t)
        pending = [p for p in pending if p[0] > t]
        rounds: dict[int, list] = {}
        seen: dict[int, int] = {}
        for tr, c, q in due:
            r = seen.get(c, 0)
            seen[c] = r + 1
            rounds.setdefault(r, []).append((tr, c, q))
        for r in sorted(rounds):
            tr, c, q = (np.array(x, dtype=np.int64) for x in zip(*rounds[r]))
            nw = np.minimum(q, R + 1)
            late = vec.arrive(c, q, tr, nw)
            for i in range(len(c)):
                pl = ref[c[i]]
                before = pl.late
                waves = np.zeros((int(nw[i]), 1))
                pl.arrive(int(q[i]), waves, int(tr[i]))
                assert bool(late[i]) == (pl.late > before)
        slot, present = vec.take(np.full(n, t, dtype=np.int64))
        for c, pl in enumerate(ref):
            s, w = pl.take(t)
            assert (s if s is not None else -1) == slot[c], (k, c)
            assert (w is not None) == bool(present[c]), (k, c)
    for c, pl in enumerate(ref):
        for name, arr in (
            ("o_ns", vec.o),
            ("o_play_ns", vec.o_play),
            ("depth_ns", vec.depth),
            ("next_slot", vec.next_slot),
        ):
            assert getattr(pl, name) == arr[c], (c, name)
        for name in ("played", "lost", "skipped", "gaps", "late", "buffered", "resyncs"):
            assert getattr(pl, name) == getattr(vec, name)[c], (c, name)
    assert vec.L > 16  # the slot ring grew
    assert sum(p.resyncs for p in ref) > 0 and sum(p.skipped for p in ref) > 0
    assert sum(p.lost for p in ref) > 0 and sum(p.late for p in ref) > 0
