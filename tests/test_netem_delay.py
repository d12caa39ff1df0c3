"""Delay processes and random streams of the channel emulator (rpbc_dist.netem)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rpbc_dist.netem.delay import (
    ConstantDelayProcess,
    RandomWalkDelayProcess,
    UniformDelayProcess,
    fold_into,
)
from rpbc_dist.netem.registry import build_impairment as build_delay
from rpbc_dist.netem.registry import impairment_kinds
from rpbc_dist.netem.rng import UniformSource, channel_rng
from rpbc_dist.schemas.network import ConstantDelay, RandomWalkDelay, TraceDelay, UniformDelay

TOL = 1e-12  # float tolerance on bounds and slope [s]


def _g() -> np.random.Generator:
    return np.random.default_rng(0)


# --------------------------------------------------------------------------- registry
def test_every_config_kind_has_an_implementation() -> None:
    kinds = impairment_kinds("delay")
    for cfg_type in (ConstantDelay, UniformDelay, RandomWalkDelay, TraceDelay):
        assert kinds[cfg_type.model_fields["kind"].default].params_type is cfg_type


def test_build_delay_types_and_errors() -> None:
    rng = np.random.default_rng(0)
    assert isinstance(build_delay(ConstantDelay(value_s=0.1), rng), ConstantDelayProcess)
    assert isinstance(build_delay(UniformDelay(min_s=0, max_s=1), rng), UniformDelayProcess)
    assert isinstance(build_delay(RandomWalkDelay(min_s=0, max_s=1), rng), RandomWalkDelayProcess)
    with pytest.raises(ValueError, match="unknown impairment kind"):
        build_delay(object(), rng)
    # the builder names it after the family unless told otherwise
    assert build_delay(ConstantDelay(), rng).name == "delay"
    assert build_delay(ConstantDelay(), rng, name="lag").name == "lag"


def test_constant_and_uniform() -> None:
    assert build_delay(ConstantDelay(value_s=0.25), _g()).delay(3.0) == 0.25
    p = build_delay(UniformDelay(min_s=0.1, max_s=0.3), np.random.default_rng(1))
    d = np.array([p.delay(0.01 * k) for k in range(20000)])
    assert d.min() >= 0.1 and d.max() <= 0.3
    assert abs(d.mean() - 0.2) < 0.005  # σ of the mean ≈ 0.0004


# --------------------------------------------------------------------------- random walk
@given(
    lo=st.floats(-5.0, 5.0),
    w=st.floats(0.0, 2.0),
    x=st.floats(-50.0, 50.0),
    d=st.floats(-50.0, 50.0),
)
def test_fold_into_bounds_and_lipschitz(lo: float, w: float, x: float, d: float) -> None:
    hi = lo + w
    y = fold_into(x, lo, hi)
    assert lo <= y <= hi
    if lo <= x <= hi:
        assert y == x
        assert abs(fold_into(x + d, lo, hi) - x) <= abs(d) + 1e-9


gaps = st.lists(
    st.one_of(
        st.just(0.01),  # the nominal 100 Hz network period
        st.floats(0.0, 0.05),  # jitter, including equal send times
        st.floats(0.05, 5.0),  # long silences (several reflections)
        st.floats(1e-9, 1e-6),  # bursts
    ),
    min_size=1,
    max_size=300,
)


@settings(max_examples=150, deadline=None)
@given(
    lo=st.floats(0.0, 1.0),
    w=st.floats(0.0, 1.0),
    slope=st.floats(0.0, 0.999),
    init=st.one_of(st.none(), st.floats(0.0, 1.0)),
    t0=st.floats(0.0, 1000.0),
    gaps=gaps,
    seed=st.integers(0, 2**32),
)
def test_random_walk_bounds_slope_order(
    lo: float,
    w: float,
    slope: float,
    init: float | None,
    t0: float,
    gaps: list[float],
    seed: int,
) -> None:
    hi = lo + w
    initial = None if init is None else lo + init * w
    p = build_delay(
        RandomWalkDelay(min_s=lo, max_s=hi, max_slope=slope, initial_s=initial),
        channel_rng(seed, 0, 1, "delay"),
    )
    t = [t0]
    for g in gaps:
        t.append(t[-1] + g)
    T = [p.delay(tk) for tk in t]
    if initial is not None:
        assert T[0] == initial
    for k, (tk, Tk) in enumerate(zip(t, T, strict=True)):
        assert lo - TOL <= Tk <= hi + TOL
        if k:
            dt = tk - t[k - 1]
            assert abs(Tk - T[k - 1]) <= slope * dt + TOL
            assert tk + Tk >= t[k - 1] + T[k - 1]  # never overtakes, exactly in floats


def test_random_walk_is_not_degenerate() -> None:
    p = build_delay(
        RandomWalkDelay(min_s=0.2, max_s=0.4, max_slope=0.5), channel_rng(0, 0, 1, "delay")
    )
    T = np.array([p.delay(0.01 * k) for k in range(100_000)])
    steps = np.abs(np.diff(T))
    assert steps.max() <= 0.005 + TOL and steps.mean() > 0.001  # E|ΔT| = 0.0025
    assert T.min() < 0.21 and T.max() > 0.39  # explores the whole band
    assert T[0] != T[1]


def test_random_walk_zero_slope_and_zero_width() -> None:
    p = build_delay(
        RandomWalkDelay(min_s=0.2, max_s=0.4, max_slope=0.0, initial_s=0.3),
        np.random.default_rng(0),
    )
    assert {p.delay(0.01 * k) for k in range(100)} == {0.3}
    q = build_delay(RandomWalkDelay(min_s=0.2, max_s=0.2), np.random.default_rng(0))
    assert {q.delay(0.01 * k) for k in range(100)} == {0.2}


def test_random_walk_earlier_send_time_is_zero_gap() -> None:
    p = RandomWalkDelayProcess(0.0, 1.0, 0.5, UniformSource(np.random.default_rng(0)), 0.5)
    assert p.delay(10.0) == 0.5
    assert p.delay(9.0) == 0.5  # Δt clamped to 0


def test_random_walk_resume_clips_into_new_bounds() -> None:
    src = UniformSource(np.random.default_rng(0))
    p = RandomWalkDelayProcess(0.5, 0.7, 0.5, src)
    p.continue_from(1.0, 0.3)
    assert p.current_s == 0.5
    d = p.delay(1.01)
    assert 0.5 <= d <= 0.5 + 0.005


@pytest.mark.parametrize(("slope", "gap"), [(0.999, 1e-16), (0.99, 3e-17)])
def test_random_walk_fifo_survives_rounding(slope: float, gap: float) -> None:
    # Gaps below the delay's ulp: the exact walk cannot overtake, but rounding of T_k could
    # make t_k + T_k < t_{k-1} + T_{k-1} in floats; the process nudges T_k by an ulp instead.
    p = RandomWalkDelayProcess(0.0, 1.0, slope, UniformSource(np.random.default_rng(0)), 0.5)
    t, prev = 1e-3, -math.inf
    for _ in range(20_000):
        t += gap
        d = p.delay(t)
        assert t + d >= prev
        assert 0.0 <= d <= 1.0 + TOL
        prev = t + d


# --------------------------------------------------------------------------- as impairments
def test_apply_is_the_delay_and_remembers_it() -> None:
    p = build_delay(UniformDelay(min_s=0.1, max_s=0.3), np.random.default_rng(1))
    q = build_delay(UniformDelay(min_s=0.1, max_s=0.3), np.random.default_rng(1))
    assert p.last_s is None
    for k in range(100):
        drop, d, lag = p.apply(0.01 * k)
        assert (drop, lag) == (False, None) and d == q.delay(0.01 * k) == p.last_s
    assert p.max_delay_s == pytest.approx(0.3)
    c = build_delay(ConstantDelay(value_s=0.2), _g())
    assert c.last_s is None
    assert c.apply(5.0) == (False, 0.2, None) and c.last_s == 0.2 and not c.passive


def test_walk_resume_continues_from_any_delay_kind() -> None:
    const = build_delay(ConstantDelay(value_s=0.3), _g())
    const.apply(1.99)
    walk = build_delay(RandomWalkDelay(min_s=0.2, max_s=0.4, max_slope=0.5), _g())
    walk.resume(const, t_last=None)  # before the channel's first packet: nothing to continue
    assert walk.current_s is None
    walk.resume(const, t_last=2.0)
    assert walk.current_s == 0.3
    assert abs(walk.delay(2.01) - 0.3) <= 0.5 * 0.01 + TOL


def test_last_delay_survives_replacements_without_packets() -> None:
    walk = build_delay(RandomWalkDelay(min_s=0.2, max_s=0.4), _g())
    last = walk.apply(1.0)[1]
    uniform = build_delay(UniformDelay(min_s=0.0, max_s=1.0), _g())
    uniform.resume(walk, 1.0)
    again = build_delay(RandomWalkDelay(min_s=0.0, max_s=1.0, max_slope=0.1), _g())
    again.resume(uniform, 1.0)  # no packet went through the uniform delay
    assert again.current_s == last
