"""The directed-channel pipeline (rpbc_dist.netem.channel): determinism, stream independence,
down windows, duplication, statistics and run-time reconfiguration."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from rpbc_dist.netem.channel import Channel, ChannelSet
from rpbc_dist.netem.trace import TraceFileError
from rpbc_dist.schemas.network import (
    BernoulliLoss,
    ChannelModel,
    ConstantDelay,
    DownWindow,
    Duplication,
    GilbertElliottLoss,
    RandomWalkDelay,
    TraceDelay,
    UniformDelay,
)
from rpbc_dist.schemas.scenario import load_scenario, parse_scenario

PAPER = ChannelModel(
    delay=RandomWalkDelay(min_s=0.2, max_s=0.4, max_slope=0.5), loss=BernoulliLoss(p=0.05)
)
SEND = [0.01 * k for k in range(2000)]


def _run(ch: Channel, times: list[float] = SEND) -> list[list[float]]:
    return [ch.transmit(t) for t in times]


def _delays(times: list[float], out: list[list[float]]) -> dict[int, float]:
    """Packet index → realised delay of the delivered packets."""
    return {k: a[0] - t for k, (t, a) in enumerate(zip(times, out, strict=True)) if a}


# --------------------------------------------------------------------------- determinism
def test_same_channel_same_sequence() -> None:
    model = PAPER.model_copy(
        update={
            "duplicate": Duplication(p=0.1, extra_delay_s=0.003),
            "down": [DownWindow(start_s=3.0, end_s=4.0)],
        }
    )
    assert _run(Channel(model, 42, 1, 2)) == _run(Channel(model, 42, 1, 2))


def test_different_channels_differ() -> None:
    outs = [
        _run(Channel(PAPER, seed, s, d))
        for seed, s, d in [(0, 1, 2), (0, 2, 1), (0, 1, 3), (1, 1, 2)]
    ]
    for i in range(len(outs)):
        for j in range(i):
            assert outs[i] != outs[j]


@settings(max_examples=30, deadline=None)
@given(
    p1=st.floats(0.0, 0.9),
    p2=st.floats(0.0, 0.9),
    ge=st.booleans(),
    dup=st.floats(0.0, 1.0),
    seed=st.integers(0, 2**32),
)
def test_loss_and_duplication_do_not_change_delays(
    p1: float, p2: float, ge: bool, dup: float, seed: int
) -> None:
    a = Channel(PAPER.model_copy(update={"loss": BernoulliLoss(p=p1)}), seed, 0, 1)
    loss2 = GilbertElliottLoss(p_gb=p2, p_bg=0.3) if ge else BernoulliLoss(p=p2)
    b = Channel(
        PAPER.model_copy(
            update={"loss": loss2, "duplicate": Duplication(p=dup, extra_delay_s=0.01)}
        ),
        seed,
        0,
        1,
    )
    times = SEND[:500]
    da, db = _delays(times, _run(a, times)), _delays(times, _run(b, times))
    common = da.keys() & db.keys()
    assert all(da[k] == db[k] for k in common)


def test_duplication_and_down_do_not_change_losses() -> None:
    base = PAPER.model_copy(update={"loss": BernoulliLoss(p=0.3)})
    other = base.model_copy(
        update={"duplicate": Duplication(p=0.5), "down": [DownWindow(start_s=2.0, end_s=5.0)]}
    )
    a, b = Channel(base, 9, 3, 4), Channel(other, 9, 3, 4)
    oa, ob = _run(a), _run(b)
    # outside the window, exactly the same packets are lost
    for t, x, y in zip(SEND, oa, ob, strict=True):
        if not 2.0 <= t < 5.0:
            assert bool(x) == bool(y)


def test_other_channels_traffic_is_irrelevant() -> None:
    alone = Channel(PAPER, 5, 1, 2)
    ref = _run(alone)
    chans = ChannelSet({(1, 2): Channel(PAPER, 5, 1, 2), (2, 1): Channel(PAPER, 5, 2, 1)})
    got = []
    for k, t in enumerate(SEND):
        for _ in range(k % 3):  # irregular traffic on the reverse channel
            chans.transmit(2, 1, t)
        got.append(chans.transmit(1, 2, t))
    assert got == ref


# --------------------------------------------------------------------------- down windows
windows = st.lists(
    st.tuples(st.floats(0.0, 10.0), st.floats(0.001, 3.0)).map(
        lambda w: DownWindow(start_s=w[0], end_s=w[0] + w[1])
    ),
    max_size=5,
)


@settings(max_examples=60, deadline=None)
@given(
    ws=windows,
    times=st.lists(st.floats(0.0, 14.0), max_size=200).map(sorted),
    extra=st.lists(st.sampled_from([0.0, 1.0, 2.5, 5.0, 10.0]), max_size=4),
)
def test_down_windows_drop_exactly_inside(
    ws: list[DownWindow], times: list[float], extra: list[float]
) -> None:
    # also probe the window edges themselves ([start, end) semantics)
    times = sorted(times + [w.start_s for w in ws] + [w.end_s for w in ws] + extra)
    ch = Channel(ChannelModel(delay=ConstantDelay(value_s=0.1), down=ws), 0, 0, 1)
    for t in times:
        inside = any(w.start_s <= t < w.end_s for w in ws)
        out = ch.transmit(t)
        assert out == ([] if inside else [t + 0.1])
    n_in = sum(any(w.start_s <= t < w.end_s for w in ws) for t in times)
    assert ch.dropped_down == n_in and ch.dropped_loss == 0
    assert ch.delivered == len(times) - n_in


def test_down_takes_precedence_over_loss() -> None:
    ch = Channel(
        ChannelModel(loss=BernoulliLoss(p=1.0), down=[DownWindow(start_s=1.0, end_s=2.0)]), 0, 0, 1
    )
    _run(ch, [0.5, 1.5, 2.5])
    assert (ch.dropped_down, ch.dropped_loss, ch.dropped) == (1, 2, 3)


# --------------------------------------------------------------------------- duplication
@given(extra=st.floats(0.0, 1.0), seed=st.integers(0, 1000))
def test_duplicate_arrives_extra_delay_after_original(extra: float, seed: int) -> None:
    model = PAPER.model_copy(update={"duplicate": Duplication(p=1.0, extra_delay_s=extra)})
    ch = Channel(model, seed, 0, 1)
    for t in SEND[:200]:
        out = ch.transmit(t)
        if out:
            first, second = out
            assert second == first + extra and second >= first
    assert ch.duplicated == ch.delivered


def test_duplication_rate() -> None:
    ch = Channel(ChannelModel(duplicate=Duplication(p=0.2, extra_delay_s=0.002)), 1, 0, 1)
    n = 20_000
    out = _run(ch, [0.01 * k for k in range(n)])
    assert sum(len(a) == 2 for a in out) == ch.duplicated
    assert abs(ch.duplicated / n - 0.2) < 0.015  # σ ≈ 0.003


# --------------------------------------------------------------------------- statistics
def test_stats_match_realised_delays() -> None:
    model = ChannelModel(
        delay=UniformDelay(min_s=0.1, max_s=0.3),
        loss=BernoulliLoss(p=0.2),
        duplicate=Duplication(p=0.1, extra_delay_s=0.05),
        down=[DownWindow(start_s=5.0, end_s=6.0)],
    )
    ch = Channel(model, 3, 0, 1)
    out = _run(ch)
    d = list(_delays(SEND, out).values())
    s = ch.stats()
    assert (s.sent, s.delivered, s.dropped_down) == (len(SEND), len(d), 100)
    assert s.dropped == s.dropped_down + s.dropped_loss == len(SEND) - len(d)
    assert s.duplicated == sum(len(a) == 2 for a in out)
    assert s.delay_min_s == pytest.approx(min(d))
    assert s.delay_max_s == pytest.approx(max(d))
    assert s.delay_mean_s == pytest.approx(sum(d) / len(d))
    assert s.loss_rate == pytest.approx(s.dropped / s.sent)
    json.dumps(s.as_dict(), allow_nan=False)
    ch.reset_stats()
    empty = ch.stats()
    assert empty.sent == 0 and empty.delay_mean_s is None
    json.dumps(empty.as_dict(), allow_nan=False)


# --------------------------------------------------------------------------- set_model
def test_set_model_same_model_continues_streams() -> None:
    model = ChannelModel(
        delay=RandomWalkDelay(min_s=0.2, max_s=0.4),
        loss=GilbertElliottLoss(p_gb=0.05, p_bg=0.3),
        duplicate=Duplication(p=0.1, extra_delay_s=0.01),
    )
    ref = _run(Channel(model, 11, 0, 1))
    ch = Channel(model, 11, 0, 1)
    got = []
    for k, t in enumerate(SEND):
        if k % 250 == 100:
            ch.set_model(model)
        got.append(ch.transmit(t))
    assert got == ref


def test_set_model_keeps_walk_continuous_and_takes_effect() -> None:
    ch = Channel(ChannelModel(delay=RandomWalkDelay(min_s=0.2, max_s=0.4, max_slope=0.5)), 2, 0, 1)
    before = _delays(SEND[:1000], _run(ch, SEND[:1000]))
    last = before[999]
    # wider bounds containing the current value: no jump, slope bound holds across the switch
    ch.set_model(ChannelModel(delay=RandomWalkDelay(min_s=0.0, max_s=1.0, max_slope=0.1)))
    t = SEND[1000]
    d = ch.transmit(t)[0] - t
    assert abs(d - last) <= 0.1 * 0.01 + 1e-12
    # bounds entirely above the current value: continues from the clipped value
    ch.set_model(ChannelModel(delay=RandomWalkDelay(min_s=0.8, max_s=0.9, max_slope=0.5)))
    later = [SEND[-1] + 0.01 * k for k in range(1, 500)]
    dl = list(_delays(later, _run(ch, later)).values())
    assert all(0.8 <= x <= 0.9 for x in dl)
    assert dl[0] <= 0.8 + 0.5 * (later[0] - t) + 1e-12
    # loss takes effect at once, counters are kept
    sent = ch.sent
    ch.set_model(ChannelModel(delay=ConstantDelay(value_s=0.05), loss=BernoulliLoss(p=1.0)))
    assert _run(ch, [100.0, 100.01]) == [[], []]
    assert ch.sent == sent + 2 and ch.dropped_loss == 2


def test_set_model_bad_trace_leaves_channel_unchanged(tmp_path: Path) -> None:
    ch = Channel(PAPER, 0, 0, 1, base_dir=tmp_path)
    with pytest.raises(TraceFileError):
        ch.set_model(ChannelModel(delay=TraceDelay(path="missing.csv")))
    assert ch.model is PAPER
    ref = Channel(PAPER, 0, 0, 1)
    assert _run(ch, SEND[:100]) == _run(ref, SEND[:100])


# --------------------------------------------------------------------------- ChannelSet
def _scenario_dict() -> dict:
    return {
        "seed": 4,
        "agents": [
            {"kind": "point_mass", "id": 0, "control_rate_hz": 100, "z0": [0, 0]},
            {"kind": "point_mass", "id": 1, "control_rate_hz": 100, "z0": [1, 0]},
            {"kind": "point_mass", "id": 2, "control_rate_hz": 100, "z0": [0, 1]},
        ],
        "graph": {"topology": "explicit", "edges": [[0, 1], [1, 2]]},
        "network": {
            "default": {
                "delay": {"kind": "random_walk", "min_s": 0.2, "max_s": 0.4},
                "loss": {"kind": "bernoulli", "p": 0.05},
            },
            "channels": {"2-1": {"delay": {"kind": "trace", "path": "d.csv", "scale": 2}}},
        },
    }


def test_channel_set_from_scenario(tmp_path: Path) -> None:
    (tmp_path / "d.csv").write_text("0,0.1\n1,0.2\n")
    path = tmp_path / "scenario.yaml"
    path.write_text(yaml.safe_dump(_scenario_dict()))
    sc = load_scenario(path)
    cs = ChannelSet.from_scenario(sc)
    assert set(cs) == {(0, 1), (1, 0), (1, 2), (2, 1)} and len(cs) == 4
    assert cs[(0, 1)].model == sc.channel_model(0, 1)
    # the override's trace is found next to the scenario file, the loss default kept
    assert cs.transmit(2, 1, 1.5) in ([1.5 + 0.4], [])
    assert cs[(2, 1)].model.loss == BernoulliLoss(p=0.05)
    # same seed and ids as a stand-alone channel
    assert _run(cs[(0, 1)]) == _run(Channel(sc.channel_model(0, 1), 4, 0, 1))
    cs.set_model(0, 1, ChannelModel())
    assert cs.transmit(0, 1, 50.0) == [50.0]
    stats = cs.stats()
    assert stats[(0, 1)].sent == len(SEND) + 1 and stats[(1, 2)].sent == 0


def test_channel_set_without_source_uses_cwd(tmp_path: Path, monkeypatch) -> None:
    (tmp_path / "d.csv").write_text("0,0.3\n")
    monkeypatch.chdir(tmp_path)
    cs = ChannelSet.from_scenario(parse_scenario(_scenario_dict()))
    out = cs.transmit(2, 1, 0.0)
    assert out == [] or math.isclose(out[0], 0.6)


# --------------------------------------------------------------------------- named stacks
def _stack(*entries: dict) -> ChannelModel:
    return ChannelModel.model_validate({"impairments": list(entries)})


def test_explicit_stack_with_the_shorthand_names_draws_the_same_streams() -> None:
    short = PAPER.model_copy(
        update={
            "duplicate": Duplication(p=0.2, extra_delay_s=0.003),
            "down": [DownWindow(start_s=3.0, end_s=4.0)],
        }
    )
    explicit = _stack(
        {"name": "down", "kind": "down", "windows": [{"start_s": 3.0, "end_s": 4.0}]},
        {"name": "loss", "kind": "bernoulli", "p": 0.05},
        {"name": "dup", "kind": "duplicate", "p": 0.2, "extra_delay_s": 0.003},
        {"name": "delay", "kind": "random_walk", "min_s": 0.2, "max_s": 0.4, "max_slope": 0.5},
    )
    assert _run(Channel(short, 8, 0, 1)) == _run(Channel(explicit, 8, 0, 1))
    # the order of delay and duplication does not matter; names decide the streams
    swapped = _stack(
        *[e.model_dump() for e in explicit.stack()[:2]],
        explicit.stack()[3].model_dump(),
        explicit.stack()[2].model_dump(),
    )
    assert _run(Channel(short, 8, 0, 1)) == _run(Channel(swapped, 8, 0, 1))
    renamed = _stack({"name": "other", "kind": "bernoulli", "p": 0.05})
    base = _stack({"name": "loss", "kind": "bernoulli", "p": 0.05})
    assert _run(Channel(renamed, 8, 0, 1)) != _run(Channel(base, 8, 0, 1))


def test_fate_names_the_dropping_impairment() -> None:
    ch = Channel(
        _stack(
            {"name": "outage", "kind": "down", "windows": [{"start_s": 1.0, "end_s": 2.0}]},
            {"name": "burst", "kind": "bernoulli", "p": 1.0},
        ),
        0,
        0,
        1,
    )
    assert ch.send(1.5) == ((), "outage", "down")  # the first dropping one is the cause
    assert ch.send(2.5) == ((), "burst", "loss")
    st = ch.stats()
    assert st.dropped_by == {"down": 1, "loss": 1} and st.dropped_by_name == {
        "outage": 1,
        "burst": 1,
    }
    assert (st.dropped, st.dropped_down, st.dropped_loss) == (2, 1, 1)
    ok = Channel(_stack({"name": "lag", "kind": "constant", "value_s": 0.25}), 0, 0, 1)
    assert ok.send(1.0) == ((1.25,), None, None)


def test_delays_add_up_and_copies_lag_the_original() -> None:
    ch = Channel(
        _stack(
            {"name": "a", "kind": "constant", "value_s": 0.25},
            {"name": "twice", "kind": "duplicate", "p": 1.0, "extra_delay_s": 0.5},
            {"name": "b", "kind": "constant", "value_s": 0.125},
            {"name": "thrice", "kind": "duplicate", "p": 1.0, "extra_delay_s": 1.0},
        ),
        0,
        0,
        1,
    )
    assert ch.send(1.0).arrivals == (1.375, 1.875, 2.375)
    assert ch.duplicated == 2 and ch.delivered == 1
    assert ch.max_delay_s == 0.25 + 0.5 + 0.125 + 1.0


def test_add_update_remove_by_name() -> None:
    ch = Channel(PAPER, 5, 0, 1)
    ref = Channel(PAPER, 5, 0, 1)
    burst = _stack({"name": "burst", "kind": "bernoulli", "p": 1.0}).stack()[0]
    for t in SEND[:100]:
        assert ch.send(t) == ref.send(t)
    ch.add(burst, index=0)
    assert [e.name for e in ch.entries] == ["burst", "down", "loss", "dup", "delay"]
    assert ch.model.impairments is not None  # no longer the shorthand's stack
    assert all(ch.send(t).dropped_by == "burst" for t in SEND[100:200])
    ch.update("burst", {"p": 0.0})
    ch.remove("burst")
    assert ch.model == PAPER
    # the other impairments' streams went on as if nothing had happened
    for t in SEND[100:200]:
        ref.send(t)
    for t in SEND[200:400]:
        assert ch.send(t) == ref.send(t)
    with pytest.raises(ValueError, match="exists already"):
        ch.add(_stack({"name": "loss", "kind": "none"}).stack()[0])
    with pytest.raises(KeyError, match="no impairment named 'nope'"):
        ch.update("nope", {"p": 0.5})
    with pytest.raises(KeyError):
        ch.remove("nope")


def test_removed_and_re_added_stream_continues() -> None:
    loss = _stack({"name": "x", "kind": "bernoulli", "p": 0.5})
    ch, ref = Channel(loss, 3, 0, 1), Channel(loss, 3, 0, 1)
    a = [ch.send(t).arrivals for t in SEND[:50]]
    ch.remove("x")
    assert all(ch.send(t).arrivals == (t,) for t in SEND[50:60])  # nothing drawn meanwhile
    ch.add(loss.stack()[0])
    b = [ch.send(t).arrivals for t in SEND[60:110]]
    times = SEND[:50] + SEND[60:110]
    assert [bool(x) for x in a + b] == [bool(ref.send(t).arrivals) for t in times]


def test_update_keeps_the_state() -> None:
    ch = Channel(
        _stack(
            {"name": "ge", "kind": "gilbert_elliott", "p_gb": 1.0, "p_bg": 0.0, "loss_bad": 1.0}
        ),
        0,
        0,
        1,
    )
    ch.send(0.0)
    ch.send(0.01)  # bad for ever now
    ch.update("ge", {"p_gb": 0.0, "p_bg": 0.0001})
    assert ch.impairments[0].bad is True
    walk = Channel(
        _stack({"name": "w", "kind": "random_walk", "min_s": 0.2, "max_s": 0.4}), 0, 0, 1
    )
    last = walk.send(1.0).arrivals[0] - 1.0
    walk.update("w", {"min_s": 0.0, "max_s": 1.0, "max_slope": 0.1})
    assert abs(walk.send(1.01).arrivals[0] - 1.01 - last) <= 0.1 * 0.01 + 1e-12


def test_a_failed_change_leaves_the_channel_unchanged(tmp_path: Path) -> None:
    ch = Channel(PAPER, 0, 0, 1, base_dir=tmp_path)
    bad = _stack({"name": "t", "kind": "trace", "path": "missing.csv"}).stack()[0]
    with pytest.raises(TraceFileError):
        ch.add(bad)
    assert ch.model is PAPER and [e.name for e in ch.entries] == ["down", "loss", "dup", "delay"]
