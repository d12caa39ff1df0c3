"""The netem's heap scheduler (rpbc_dist.runtime.netem.scheduler) without a network."""

from __future__ import annotations

import math
import threading
import time

import pytest

from rpbc_dist.netem.channel import Channel
from rpbc_dist.runtime.netem.scheduler import (
    HIST_BIN_S,
    ChanState,
    ErrorHistogram,
    Scheduler,
    precise_timers,
)
from rpbc_dist.schemas.network import ChannelModel


class _Pub:
    def __init__(self) -> None:
        self.sent: list[bytes] = []

    def put(self, data: bytes) -> None:
        self.sent.append(data)


def _chan(s: int = 0, d: int = 1) -> ChanState:
    return ChanState(
        src=s,
        dst=d,
        name=f"{s}-{d}",
        channel=Channel(ChannelModel(), 0, s, d),
        out_key="o",
        in_key="i",
        publisher=_Pub(),
    )


def test_error_histogram() -> None:
    h = ErrorHistogram()
    assert h.summary()["n"] == 0 and h.summary()["p50_s"] is None
    for e in [1e-5 * k for k in range(100)] + [1.0, -1e-6]:
        h.add(e)
    s = h.summary()
    assert s["n"] == 102 and s["max_s"] == 1.0 and s["min_s"] == -1e-6
    assert s["p50_s"] == pytest.approx(50 * HIST_BIN_S, abs=2 * HIST_BIN_S)
    assert s["p99_s"] <= 1.0
    total = ErrorHistogram()
    total.merge(h.copy())
    total.merge(h)
    assert total.summary()["n"] == 204 and total.vmax == 1.0


def test_order_ties_and_stop() -> None:
    cv = threading.Condition()
    sch = Scheduler(cv, time.monotonic_ns())
    a, b = _chan(0, 1), _chan(1, 0)
    with cv:
        sch.push(a, (2.0, 2.5), b"a0", 0, 1)
        sch.push(b, (1.0,), b"b0", 0, 2)
        sch.push(a, (2.0,), b"a1", 1, 3)  # tie with a0: arrival order
        assert a.queued == 3 and b.queued == 1
        due = sch.pop_due(2.0)
    assert [(it[3], it[5]) for it in due] == [(b"b0", 0), (b"a0", 0), (b"a1", 0)]
    for it in due:
        sch.publish(it, int(it[0] * 1e9) + 1000)
    assert a.publisher.sent == [b"a0", b"a1"] and a.n_out == 2
    assert a.errors.n == 2 and a.errors.vmax == pytest.approx(1e-6)
    assert sch.stop() == 1 and a.discarded == 1 and a.queued == 0
    with cv:
        sch.push(a, (3.0,), b"late", 2, 4)  # refused once stopped
        assert sch.pop_due(math.inf) == []


def test_thread_publishes_on_time() -> None:
    cv = threading.Condition()
    t0 = time.monotonic_ns()
    sch = Scheduler(cv, t0)
    c = _chan()
    sch.start()
    try:
        now = (time.monotonic_ns() - t0) * 1e-9
        with cv:
            for k in range(20):
                sch.push(c, (now + 0.05 + 0.002 * k,), bytes([k]), k, 0)
        t_end = time.monotonic() + 5
        while c.n_out < 20 and time.monotonic() < t_end:
            time.sleep(0.01)
    finally:
        sch.stop()
    assert c.publisher.sent == [bytes([k]) for k in range(20)]
    assert c.errors.vmin >= 0.0  # never early


def test_batch_is_put_before_it_is_logged_and_priorities_are_best_effort() -> None:
    """publish_batch puts every item (in order) and counts each at its own stamp; lowering the
    timer slack is best effort."""
    cv = threading.Condition()
    t0 = time.monotonic_ns()
    a, b = _chan(0, 1), _chan(1, 0)
    sch = Scheduler(cv, t0)
    with cv:
        sch.push(a, (0.0,), b"a", 0, 0)
        sch.push(b, (0.0,), b"b", 0, 0)
        batch = sch.pop_due(math.inf)
    sch.publish_batch(batch)
    assert a.publisher.sent == [b"a"] and b.publisher.sent == [b"b"]
    assert a.n_out == b.n_out == 1 and 0.0 <= a.errors.vmax <= b.errors.vmax
    assert precise_timers() in (True, False)
