"""Delay processes and random streams of the channel emulator (rpbc_dist.netem)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rpbc_dist.netem.delay import (
    ConstantDelayProcess,
    RandomWalkDelayProcess,
    TraceDelayProcess,
    TraceFileError,
    UniformDelayProcess,
    build_delay,
    delay_kinds,
    fold_into,
    load_trace,
)
from rpbc_dist.netem.rng import UniformSource, channel_rng, stable_hash
from rpbc_dist.schemas.network import ConstantDelay, RandomWalkDelay, TraceDelay, UniformDelay

TOL = 1e-12  # float tolerance on bounds and slope [s]


def _g() -> np.random.Generator:
    return np.random.default_rng(0)


# --------------------------------------------------------------------------- random streams
def test_stable_hash_is_pinned() -> None:
    # Must never change: it decides every run's packet fates (and Python's hash() is salted).
    assert stable_hash("delay") == stable_hash("delay")
    assert stable_hash("delay") != stable_hash("loss")
    assert stable_hash("delay") == 0x5AE28AD6953EB794
    assert channel_rng(7, 1, 2, "delay").random() == 0.546137060464443


def test_channel_rng_streams_differ() -> None:
    draws = {
        key: tuple(channel_rng(*key).random(3))
        for key in [(0, 1, 2, "delay"), (0, 2, 1, "delay"), (0, 1, 2, "loss"),
                    (1, 1, 2, "delay"), (0, 1, 3, "delay"), (-1, 1, 2, "delay")]
    }
    assert len(set(draws.values())) == len(draws)


def test_channel_rng_stable_across_processes() -> None:
    import subprocess
    import sys

    code = ("from rpbc_dist.netem.rng import channel_rng;"
            "print(repr(channel_rng(3, 0, 1, 'dup').random()))")
    outs = {
        subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                       env={"PYTHONHASHSEED": str(h)}).stdout
        for h in (1, 2)
    }
    assert outs == {repr(channel_rng(3, 0, 1, "dup").random()) + "\n"}


@given(block=st.integers(1, 50), n=st.integers(0, 200))
def test_uniform_source_matches_generator(block: int, n: int) -> None:
    src = UniformSource(np.random.default_rng(5), block=block)
    got = [src.next() for _ in range(n)]
    np.testing.assert_array_equal(got, np.random.default_rng(5).random(n))


# --------------------------------------------------------------------------- registry
def test_every_config_kind_has_an_implementation() -> None:
    kinds = delay_kinds()
    for cfg_type in (ConstantDelay, UniformDelay, RandomWalkDelay, TraceDelay):
        assert kinds[cfg_type.model_fields["kind"].default].config_type is cfg_type


def test_build_delay_types_and_errors() -> None:
    rng = np.random.default_rng(0)
    assert isinstance(build_delay(ConstantDelay(value_s=0.1), rng), ConstantDelayProcess)
    assert isinstance(build_delay(UniformDelay(min_s=0, max_s=1), rng), UniformDelayProcess)
    assert isinstance(build_delay(RandomWalkDelay(min_s=0, max_s=1), rng),
                      RandomWalkDelayProcess)
    with pytest.raises(ValueError, match="unknown delay kind"):
        build_delay(object(), rng)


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
    lo: float, w: float, slope: float, init: float | None, t0: float, gaps: list[float],
    seed: int,
) -> None:
    hi = lo + w
    initial = None if init is None else lo + init * w
    p = build_delay(RandomWalkDelay(min_s=lo, max_s=hi, max_slope=slope, initial_s=initial),
                    channel_rng(seed, 0, 1, "delay"))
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
    p = build_delay(RandomWalkDelay(min_s=0.2, max_s=0.4, max_slope=0.5),
                    channel_rng(0, 0, 1, "delay"))
    T = np.array([p.delay(0.01 * k) for k in range(100_000)])
    steps = np.abs(np.diff(T))
    assert steps.max() <= 0.005 + TOL and steps.mean() > 0.001  # E|ΔT| = 0.0025
    assert T.min() < 0.21 and T.max() > 0.39  # explores the whole band
    assert T[0] != T[1]


def test_random_walk_zero_slope_and_zero_width() -> None:
    p = build_delay(RandomWalkDelay(min_s=0.2, max_s=0.4, max_slope=0.0, initial_s=0.3),
                    np.random.default_rng(0))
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
    p.resume(1.0, 0.3)
    assert p.current_s == 0.5
    d = p.delay(1.01)
    assert 0.5 <= d <= 0.5 + 0.005


# --------------------------------------------------------------------------- trace replay
def _trace(tmp_path: Path, text: str, name: str = "trace.csv") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_trace_zero_order_hold(tmp_path: Path) -> None:
    _trace(tmp_path, "# recorded\nt_s,delay_s\n1.0, 0.10\n2.0,0.20  # spike\n\n4.0 0.05\n")
    p = build_delay(TraceDelay(path="trace.csv"), _g(), base_dir=tmp_path)
    assert isinstance(p, TraceDelayProcess)
    cases = {0.0: 0.10, 0.99: 0.10, 1.0: 0.10, 1.5: 0.10, 2.0: 0.20, 3.999: 0.20, 4.0: 0.05,
             100.0: 0.05}
    for t, d in cases.items():
        assert p.delay(t) == d, t


def test_trace_loop_and_scale(tmp_path: Path) -> None:
    # Evenly sampled: rows at 0, 1, 2 → period 3 s.
    path = _trace(tmp_path, "0,0.1\n1,0.2\n2,0.3\n")
    p = build_delay(TraceDelay(path=str(path), loop=True, scale=2.0), _g())
    assert isinstance(p, TraceDelayProcess) and p.period_s == 3.0
    for t, d in {0.5: 0.2, 1.5: 0.4, 2.5: 0.6, 3.0: 0.2, 3.5: 0.2, 4.2: 0.4, 5.9: 0.6,
                 302.5: 0.6}.items():
        assert p.delay(t) == pytest.approx(d), t
    q = build_delay(TraceDelay(path=str(path), loop=False), _g())
    assert q.delay(3.5) == 0.3


@given(t=st.floats(1.6, 1e4, exclude_min=True))
def test_trace_loop_is_periodic(t: float) -> None:
    p = TraceDelayProcess([0.5, 0.7, 1.0, 1.6], [1.0, 2.0, 3.0, 4.0], loop=True)
    assert p.period_s == pytest.approx(1.7)  # last spacing 0.6 s: the last row holds 0.6 s
    tau = 0.5 + (t - 0.5) % p.period_s  # the same time within the first period
    assert 0.5 <= tau < 0.5 + p.period_s + 1e-9
    expected = 1.0 if tau < 0.7 else 2.0 if tau < 1.0 else 3.0 if tau < 1.6 else 4.0
    assert p.delay(t) == expected


def test_trace_single_row(tmp_path: Path) -> None:
    _trace(tmp_path, "5,0.3\n")
    p = build_delay(TraceDelay(path="trace.csv", loop=True), _g(), tmp_path)
    assert p.delay(0.0) == p.delay(7.0) == p.delay(1e6) == 0.3


@pytest.mark.parametrize(
    ("text", "line", "what"),
    [
        ("0,0.1\n1,abc\n", 2, "not a number"),
        ("0,0.1\n# c\n1,0.2,7\n", 3, "expected two values"),
        ("0,0.1\n0,0.2\n", 2, "increase strictly"),
        ("0,0.1\n1,-0.2\n", 2, "must be >= 0"),
        ("0,nan\n", 1, "finite"),
        ("# nothing\n\n", None, "no data rows"),
        ("t_s,delay_s\n", None, "no data rows"),
        ("0,0.1\nt_s,delay_s\n", 2, "not a number"),
    ],
)
def test_trace_bad_content_names_file_and_line(
    tmp_path: Path, text: str, line: int | None, what: str
) -> None:
    path = _trace(tmp_path, text, "bad.csv")
    with pytest.raises(TraceFileError, match=what) as exc:
        build_delay(TraceDelay(path="bad.csv"), _g(), tmp_path)
    msg = str(exc.value)
    assert str(path) in msg
    if line is not None:
        assert f"{path}:{line}:" in msg


def test_trace_missing_file(tmp_path: Path) -> None:
    with pytest.raises(TraceFileError, match="cannot read") as exc:
        build_delay(TraceDelay(path="nope.csv"), _g(), tmp_path)
    assert str(tmp_path / "nope.csv") in str(exc.value)


def test_load_trace_values(tmp_path: Path) -> None:
    times, delays = load_trace(_trace(tmp_path, "0.0,0.1\n0.5,0.25\n"))
    assert times == [0.0, 0.5] and delays == [0.1, 0.25]
    assert all(math.isfinite(x) for x in times + delays)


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
