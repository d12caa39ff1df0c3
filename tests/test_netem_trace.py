"""The trace delay impairment (rpbc_dist.netem.trace): file format, hold, loop, errors."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rpbc_dist.netem.registry import build_impairment as build_delay
from rpbc_dist.netem.trace import TraceDelayProcess, TraceFileError, load_trace
from rpbc_dist.schemas.network import TraceDelay


def _g() -> np.random.Generator:
    return np.random.default_rng(0)


# --------------------------------------------------------------------------- trace replay
def _trace(tmp_path: Path, text: str, name: str = "trace.csv") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_trace_zero_order_hold(tmp_path: Path) -> None:
    _trace(tmp_path, "# recorded\nt_s,delay_s\n1.0, 0.10\n2.0,0.20  # spike\n\n4.0 0.05\n")
    p = build_delay(TraceDelay(path="trace.csv"), _g(), base_dir=tmp_path)
    assert isinstance(p, TraceDelayProcess)
    cases = {
        0.0: 0.10,
        0.99: 0.10,
        1.0: 0.10,
        1.5: 0.10,
        2.0: 0.20,
        3.999: 0.20,
        4.0: 0.05,
        100.0: 0.05,
    }
    for t, d in cases.items():
        assert p.delay(t) == d, t


def test_trace_loop_and_scale(tmp_path: Path) -> None:
    # Evenly sampled: rows at 0, 1, 2 → period 3 s.
    path = _trace(tmp_path, "0,0.1\n1,0.2\n2,0.3\n")
    p = build_delay(TraceDelay(path=str(path), loop=True, scale=2.0), _g())
    assert isinstance(p, TraceDelayProcess) and p.period_s == 3.0
    for t, d in {
        0.5: 0.2,
        1.5: 0.4,
        2.5: 0.6,
        3.0: 0.2,
        3.5: 0.2,
        4.2: 0.4,
        5.9: 0.6,
        302.5: 0.6,
    }.items():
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


def test_trace_delay_bound(tmp_path: Path) -> None:
    _trace(tmp_path, "0,0.1\n1,0.4\n2,0.2\n")
    p = build_delay(TraceDelay(path="trace.csv", scale=2.0), _g(), tmp_path)
    assert p.max_delay_s == pytest.approx(0.8)
