"""VecNet against Channel.send (the fate of every packet, to the bit) and Buckets against the
heap runner's delivery rule."""

from __future__ import annotations

import numpy as np
import pytest

from rpbc_dist.netem.channel import Channel
from rpbc_dist.runner.vector_net import Buckets, VecNet
from rpbc_dist.schemas.scenario import parse_scenario

STACKS = {
    "walk_bernoulli": {
        "delay": {"kind": "random_walk", "min_s": 0.2, "max_s": 0.21, "max_slope": 0.9},
        "loss": {"kind": "bernoulli", "p": 0.3},
    },
    "uniform_ge": {
        "delay": {"kind": "uniform", "min_s": 0.0, "max_s": 0.05},
        "loss": {"kind": "gilbert_elliott", "p_gb": 0.2, "p_bg": 0.3},
    },
    "walk_initial_constant": {
        "impairments": [
            {"name": "a", "kind": "constant", "value_s": 0.01},
            {"name": "b", "kind": "random_walk", "min_s": 0.0, "max_s": 0.002, "initial_s": 0.001},
        ]
    },
    "objects_dup_down": {
        "delay": {"kind": "constant", "value_s": 0.03},
        "duplicate": {"p": 0.5, "extra_delay_s": 0.004},
        "down": [{"start_s": 0.2, "end_s": 0.5}],
    },
}


def _scenario(model: dict):
    agents = [
        {"id": k, "kind": "point_mass", "dim": 2, "control_rate_hz": 100, "z0": [0.0, k]}
        for k in range(4)
    ]
    doc = {
        "seed": 11,
        "network": {"rate_hz": 100, "default": model},
        "graph": {"topology": "ring"},
        "agents": agents,
    }
    return parse_scenario(doc)


@pytest.mark.parametrize("name", list(STACKS))
def test_fates_equal_channel_send(name: str) -> None:
    s = _scenario(STACKS[name])
    ends = [(a, b) for a, b in s.directed_channels()]
    net = VecNet(s, ends, None)
    net.want_causes = True
    ref = [Channel(s.channel_model(a, b), s.seed, a, b) for a, b in ends]
    if name == "objects_dup_down":
        assert len(net.objects) == len(ends)
    else:
        assert not net.objects
    drops = 0
    for k in range(1, 3000):  # beyond the 1024-uniform blocks
        t = k * 0.01
        f = net.send(t)
        arr = {c: [] for c in range(len(ends))}
        for c, a, cp in zip(f.chan.tolist(), f.arrival.tolist(), f.copy.tolist()):
            assert cp == len(arr[c])
            arr[c].append(a)
        causes = dict(zip(f.dropped.tolist(), f.causes))
        for c, ch in enumerate(ref):
            fate = ch.send(t)
            assert tuple(arr[c]) == fate.arrivals, (k, c)
            assert causes.get(c, (None, None)) == (fate.dropped_by, fate.reason)
            drops += not fate.arrivals
    assert drops > 0 or name == "walk_initial_constant"


def test_buckets_deliver_at_the_heap_runner_tick_in_heap_order() -> None:
    T = 0.01
    b = Buckets(T, 50)
    rng = np.random.default_rng(5)
    sent: list[tuple[float, int]] = []
    got: list[tuple[float, int]] = []
    for k in range(400):
        n = 7
        arr = k * T + rng.choice([0.0, T, 2.5 * T, 0.3, 0.3 + 1e-13, 0.4999], n)
        keys = k * 100 + np.arange(n)
        b.put(k, keys, arr)
        sent += list(zip(arr.tolist(), keys.tolist()))
        out = b.pop(k)
        due = sorted((a, q) for a, q in sent if a <= k * T + 1e-12)
        sent = [x for x in sent if x[0] > k * T + 1e-12]
        if out is None:
            assert not due
        else:
            got = list(zip(out[1].tolist(), out[0].tolist()))
            assert got == due, k
    assert len(b) == len(sent)
