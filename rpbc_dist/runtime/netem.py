"""The netem router process: impairs every agent → agent packet of a run (DESIGN §2).

``rpbc-dist netem SCENARIO --connect ENDPOINT --run RUN_ID [-o DIR]``
(also ``python -m rpbc_dist.runtime.netem SCENARIO …``)

Data path::

    agent src ─► rpbc/<run>/out/<src>/<dst> ─► [netem: channel model] ─► rpbc/<run>/in/<dst>/<src>

* A Zenoh client session subscribes to ``rpbc/<run>/out/*/*``.  The callback stamps the receive
  time ``t_in`` with the netem's **own** monotonic clock (seconds since the netem started; the
  clocks of different hosts are never compared), asks the directed channel's model — in
  *experiment* time, t_in − (netem time of the start command), so that down windows and delay
  traces count from the experiment start —
  (:class:`rpbc_dist.netem.channel.Channel`) for the arrival times and pushes each onto a heap.
  Packets are forwarded as opaque bytes: the netem never decodes them.  A malformed key or a
  channel that is not in the scenario is counted as *rejected*, logged and dropped.
* A scheduler thread publishes each heap item at its due time on ``rpbc/<run>/in/<dst>/<src>``
  (one publisher per channel, declared up front).  It sleeps on a condition variable that is
  notified only when a new item becomes the earliest, wakes ``SPIN_S`` early and finishes with
  short sleeps, so that ``actual − scheduled`` is a fraction of a millisecond (measured by
  ``bench/bench_netem.py``).  The heap key is (due time, push counter), so the items of one
  channel are published in the order of their scheduled times, ties in arrival order.
* ``rpbc/<run>/netem/set`` reconfigures channels at run time: JSON
  ``{"channel": "0-1" | "*", "model": <ChannelOverride>, "id": <optional str>}``.  The message is
  validated with pydantic; an invalid one is logged on ``/netem/rejected`` and ignored.  The
  result of every message (``id``, ok, error) is reported in the status, which is what
  ``rpbc-dist netem-set`` waits for.
* ``rpbc/<run>/status/netem`` answers a JSON status (per channel: in, out, dropped, duplicated,
  queued, current model, delay and delay-error statistics); ``rpbc/<run>/alive/netem`` is a
  liveliness token.
* ``{"cmd": "stop"}`` on ``rpbc/<run>/control``, SIGINT or SIGTERM stop the process within a
  few seconds: the scheduler stops (still queued packets are discarded and counted), entities are
  undeclared, the MCAP file is finished, the session closed with a watchdog.

MCAP log ``DIR/netem.mcap`` (log_time = netem-local clock in ns; the metadata record ``netem``
holds ``t0_unix_ns`` / ``t0_monotonic_ns`` to relate it to wall-clock time):

====================  ===========================================================================
``/netem/in``         every accepted packet: raw bytes (base64), src, dst, n (per-channel counter
                      of packets received by the netem, seq-agnostic), t_in
``/netem/out``        every published copy: src, dst, n, copy, t_in, scheduled_s, actual_s,
                      delay_s = actual − t_in, error_s = actual − scheduled
``/netem/drop``       src, dst, n, t_in, reason (``loss`` | ``down``)
``/netem/dup``        src, dst, n, t_in, scheduled_s of the copy
``/netem/config``     the initial model of each channel and every change (model as JSON text;
                      t_s: every packet with t_in > t_s was transmitted with the new model)
``/netem/rejected``   packets on malformed keys / unknown channels, invalid set / control messages
``/events``           lifecycle
====================  ===========================================================================
"""

from __future__ import annotations

import argparse
import bisect
import gc
import heapq
import itertools
import json
import logging
import math
import os
import signal
import sys
import threading
import time
import uuid
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from rpbc_dist.logs.writer import McapLog
from rpbc_dist.netem.channel import Channel, ChannelSet
from rpbc_dist.runtime.session import SessionOpenError, client_config, close_session, open_session
from rpbc_dist.schemas import keys
from rpbc_dist.schemas.network import ChannelModel, ChannelOverride
from rpbc_dist.schemas.scenario import Scenario, ScenarioError, load_scenario

__all__ = [
    "PROC_NAME",
    "NetemRouter",
    "NetemSetMessage",
    "add_netem_parser",
    "add_netem_set_parser",
    "build_override",
    "cmd_netem",
    "cmd_netem_set",
    "main",
    "netem_set",
    "query_status",
]

PROC_NAME = "netem"
SPIN_S = 0.0005
"""The scheduler wakes from its condition wait this long before a due time [s]."""
FINE_SLACK_S = 0.00008
"""Kernel wake-up latency of a short ``time.sleep`` (timer slack ≈ 50 µs) [s]."""
HIST_BIN_S = 1e-5
"""Bin width of the delay-error histogram behind the status percentiles [s]."""
HIST_BINS = 2000
"""Number of histogram bins (0 … 20 ms; later errors fall in the last bin, ``max_s`` is exact).
A histogram keeps the status query O(bins): sorting raw samples would hold the GIL for
milliseconds and delay the scheduler."""
RECENT_SETS = 64
EXIT_OK, EXIT_FAIL, EXIT_INVALID = 0, 1, 2
_INV_BIN = 1.0 / HIST_BIN_S

_log = logging.getLogger("rpbc_dist.netem")


# --------------------------------------------------------------------------- messages
class NetemSetMessage(BaseModel):
    """Payload of ``rpbc/<run>/netem/set``."""

    model_config = ConfigDict(extra="forbid")

    channel: str = Field(description="directed channel 'src-dst', or '*' for every channel")
    model: ChannelOverride = Field(description="fields replacing the channel's current model")
    id: str | None = Field(None, max_length=128, description="request id echoed in the status")


# --------------------------------------------------------------------------- MCAP schemas
def _obj(title: str, **props: dict[str, Any]) -> dict[str, Any]:
    return {"title": title, "type": "object", "properties": props}


_I: dict[str, Any] = {"type": "integer"}
_N: dict[str, Any] = {"type": "number"}
_S: dict[str, Any] = {"type": "string"}
_B64: dict[str, Any] = {"type": "string", "contentEncoding": "base64"}

SCHEMAS: dict[str, dict[str, Any]] = {
    "/netem/in": _obj("rpbc.netem.In", data=_B64, len=_I, src=_I, dst=_I, n=_I, t_in=_N),
    "/netem/out": _obj(
        "rpbc.netem.Out", src=_I, dst=_I, n=_I, copy=_I, t_in=_N, scheduled_s=_N,
        actual_s=_N, delay_s=_N, error_s=_N,
    ),
    "/netem/drop": _obj("rpbc.netem.Drop", src=_I, dst=_I, n=_I, t_in=_N, reason=_S),
    "/netem/dup": _obj("rpbc.netem.Dup", src=_I, dst=_I, n=_I, t_in=_N, scheduled_s=_N),
    "/netem/config": _obj(
        "rpbc.netem.Config", channel=_S, src=_I, dst=_I, source=_S, id=_S, t_s=_N,
        override_json=_S, model_json=_S,
    ),
    "/netem/rejected": _obj(
        "rpbc.netem.Rejected", kind=_S, key=_S, reason=_S, t_s=_N, data=_B64, len=_I,
    ),
    "/events": _obj("rpbc.Event", event=_S, detail=_S, t_s=_N),
}


# --------------------------------------------------------------------------- channel state
@dataclass(eq=False)
class _Chan:
    """Run-time state of one directed channel (counters guarded by the router's lock)."""

    src: int
    dst: int
    name: str
    channel: Channel
    out_key: str
    in_key: str
    publisher: Any = None
    n_in: int = 0
    n_out: int = 0
    queued: int = 0
    discarded: int = 0
    err_n: int = 0
    err_sum: float = 0.0
    err_max: float = 0.0
    err_min: float = math.inf
    hist: list[int] = field(default_factory=lambda: [0] * HIST_BINS)


def _hist_quantile(cum: list[int], q: float, vmax: float) -> float | None:
    """Upper edge of the bin where the cumulative count reaches ``q·n`` (≤ the exact max)."""
    n = cum[-1] if cum else 0
    if n == 0:
        return None
    k = bisect.bisect_left(cum, max(1, math.ceil(q * n)))
    return min((k + 1) * HIST_BIN_S, vmax)


def _error_stats(n: int, total: float, vmin: float, vmax: float, hist: list[int],
                 ) -> dict[str, Any]:
    """Summary of scheduling errors (actual − scheduled) [s]; p50/p99 to ±HIST_BIN_S."""
    cum = list(itertools.accumulate(hist))
    return {
        "n": n,
        "mean_s": total / n if n else None,
        "min_s": vmin if n else None,
        "max_s": vmax if n else None,
        "p50_s": _hist_quantile(cum, 0.50, vmax),
        "p99_s": _hist_quantile(cum, 0.99, vmax),
        "bin_s": HIST_BIN_S,
    }


# --------------------------------------------------------------------------- the router
class NetemRouter:
    """The netem of one run: channel models between ``out`` and ``in`` keys.

    Args:
        scenario: the run's scenario (its directed channels and their models).
        run: run id.
        connect: Zenoh endpoint(s) of the router.
        out_dir: folder of ``netem.mcap`` (``None``: no log).
        open_deadline_s: how long to retry opening the session.
        express: publish forwarded packets with Zenoh's ``express`` flag (no batching).
        lease_ms: announced Zenoh lease.

    Use :meth:`start`, then :meth:`wait` / :meth:`request_stop`, then :meth:`close` (or just
    :meth:`run`).  Thread-safety: the Zenoh callbacks, the scheduler thread and the status
    queryable share ``_lock``; the channel models are only touched under it.
    """

    def __init__(
        self,
        scenario: Scenario,
        run: str,
        connect: str | list[str],
        out_dir: Path | None,
        *,
        open_deadline_s: float = 10.0,
        express: bool = False,
        congestion: str = "drop",
        lease_ms: int | None = None,
    ) -> None:
        self.scenario = scenario
        self.run_id = keys.check_run_id(run)
        self.connect = connect
        self.out_dir = out_dir
        self.open_deadline_s = open_deadline_s
        self.express = express
        if congestion not in ("drop", "block"):
            raise ValueError(f"congestion must be 'drop' or 'block', got {congestion!r}")
        self.congestion = congestion
        self.lease_ms = lease_ms
        self.t0_ns = time.monotonic_ns()
        self.t0_unix_ns = time.time_ns()
        #: netem-clock time of the experiment's start command [s] (0 until it arrives)
        self.model_t0_s = 0.0
        self.stop_event = threading.Event()
        self._lock = threading.Lock()
        self._cv = threading.Condition(self._lock)
        self._heap: list[tuple[float, int, _Chan, bytes, int, int, float]] = []
        self._push_counter = 0
        self._sched_stop = False
        self._stats_lock = threading.Lock()
        self.rejected: dict[str, int] = {}
        self._recent_sets: deque[dict[str, Any]] = deque(maxlen=RECENT_SETS)
        self.sets_applied = 0
        self.stop_reason = ""

        channels = ChannelSet.from_scenario(scenario)
        self.chans: dict[tuple[int, int], _Chan] = {}
        for (s, d), ch in channels.items():
            self.chans[(s, d)] = _Chan(
                src=s, dst=d, name=f"{s}-{d}", channel=ch,
                out_key=keys.out_key(self.run_id, s, d), in_key=keys.in_key(self.run_id, d, s),
            )
        self._by_out_key = {c.out_key: c for c in self.chans.values()}
        self._by_name = {c.name: c for c in self.chans.values()}

        self.session: zenoh.Session | None = None
        self._entities: list[Any] = []
        self._thread: threading.Thread | None = None
        self.mlog: McapLog | None = None

    # ------------------------------------------------------------------ clock
    def now(self) -> float:
        """Netem-local time [s] (monotonic, since construction)."""
        return (time.monotonic_ns() - self.t0_ns) * 1e-9

    def _now_ns(self) -> int:
        return time.monotonic_ns() - self.t0_ns

    # ------------------------------------------------------------------ logging helpers
    def _event(self, event: str, detail: str = "") -> None:
        if self.mlog is not None:
            t = self._now_ns()
            self.mlog.log("/events", {"event": event, "detail": detail, "t_s": t * 1e-9}, t)

    def _reject(self, kind: str, reason: str, key: str, data: bytes, t_ns: int,
                category: str | None = None) -> None:
        """Count (under ``kind:category``; default category = reason) and log a rejection."""
        with self._lock:
            tag = f"{kind}:{category or reason}"
            n = self.rejected.get(tag, 0) + 1
            self.rejected[tag] = n
        if n <= 5 or n % 1000 == 0:
            _log.warning("rejected %s (%s) on %r [%d so far]", kind, reason, key, n)
        if self.mlog is not None:
            self.mlog.log(
                "/netem/rejected",
                {"kind": kind, "key": key, "reason": reason, "t_s": t_ns * 1e-9,
                 "data": data[:1024], "len": len(data)},
                t_ns,
            )

    def _log_model(self, c: _Chan, source: str, req_id: str, override: str, t_ns: int,
                   model_json: str) -> None:
        if self.mlog is not None:
            self.mlog.log(
                "/netem/config",
                {"channel": c.name, "src": c.src, "dst": c.dst, "source": source, "id": req_id,
                 "t_s": t_ns * 1e-9, "override_json": override,
                 "model_json": model_json},
                t_ns,
            )

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> None:
        """Open the MCAP log and the session, declare everything, start the scheduler.

        Raises:
            SessionOpenError: the router could not be reached before the deadline.
        """
        if self.out_dir is not None:
            self.mlog = McapLog(
                Path(self.out_dir) / "netem.mcap",
                metadata={
                    "scenario": {
                        "name": self.scenario.name,
                        "seed": str(self.scenario.seed),
                        "json": self.scenario.model_dump_json(by_alias=True),
                    },
                    "run": {"run_id": self.run_id, "process": PROC_NAME, "pid": str(os.getpid())},
                    "netem": {
                        "t0_unix_ns": str(self.t0_unix_ns),
                        "t0_monotonic_ns": str(self.t0_ns),
                        "clock": "log_time and t_* are netem-local monotonic time since t0",
                        "channels": ",".join(c.name for c in self.chans.values()),
                        "express": str(self.express),
                        "congestion": self.congestion,
                    },
                },
            )
            for topic, schema in SCHEMAS.items():
                self.mlog.register(topic, schema)
        self._event("starting", f"channels={len(self.chans)}")
        t = self._now_ns()
        for c in self.chans.values():
            self._log_model(c, "scenario", "", "", t, c.channel.model.model_dump_json())

        config = client_config(self.connect) if self.lease_ms is None else client_config(
            self.connect, lease_ms=self.lease_ms)
        self.session = open_session(config, deadline_s=self.open_deadline_s)
        z = self.session
        for c in self.chans.values():
            c.publisher = z.declare_publisher(
                c.in_key, express=self.express,
                congestion_control=(zenoh.CongestionControl.BLOCK if self.congestion == "block"
                                    else zenoh.CongestionControl.DROP),
            )
            self._entities.append(c.publisher)
        self._thread = threading.Thread(target=self._scheduler, name="netem-sched", daemon=True)
        self._thread.start()
        self._entities.append(
            z.declare_subscriber(keys.out_wildcard(self.run_id), self._on_packet))
        self._entities.append(z.declare_subscriber(keys.netem_set_key(self.run_id), self._on_set))
        self._entities.append(z.declare_subscriber(keys.control_key(self.run_id),
                                                   self._on_control))
        self._entities.append(
            z.declare_queryable(keys.status_key(self.run_id, PROC_NAME), self._on_query))
        self._entities.append(z.liveliness().declare_token(keys.alive_key(self.run_id, PROC_NAME)))
        self._event("ready", f"channels={len(self.chans)}")

    def request_stop(self, reason: str = "") -> None:
        """Ask :meth:`wait` to return (signal-handler and callback safe)."""
        if not self.stop_reason:
            self.stop_reason = reason
        self.stop_event.set()

    def wait(self, timeout_s: float | None = None) -> bool:
        """Block until a stop is requested (or the timeout); returns whether it was."""
        t_end = None if timeout_s is None else time.monotonic() + timeout_s
        while not self.stop_event.is_set():
            left = 0.2 if t_end is None else min(0.2, t_end - time.monotonic())
            if left <= 0:
                break
            self.stop_event.wait(left)
        return self.stop_event.is_set()

    def close(self, session_timeout_s: float = 1.0) -> bool:
        """Stop the scheduler, undeclare, finish the MCAP file, close the session.

        Bounded: ≤ 1 s scheduler join + 0.5 s undeclare + 2.5 s MCAP + ``session_timeout_s``
        (typically a few tens of ms in all).

        Returns ``True`` if the Zenoh session closed cleanly; after ``False`` the caller should
        leave with ``os._exit`` (the MCAP file is already finished then).
        """
        self._event("stopping", self.stop_reason)
        with self._cv:
            self._sched_stop = True
            discarded = len(self._heap)
            for item in self._heap:
                item[2].discarded += 1
                item[2].queued -= 1
            self._heap.clear()
            self._cv.notify_all()
        if self._thread is not None:
            self._thread.join(1.0)
        entities, self._entities = self._entities, []

        def _undeclare() -> None:
            for ent in reversed(entities):
                try:
                    ent.undeclare()
                except Exception:  # best effort: the session is closed next anyway
                    pass

        th = threading.Thread(target=_undeclare, name="netem-undeclare", daemon=True)
        th.start()
        th.join(0.5)
        self._event("stopped", f"discarded_queued={discarded} reason={self.stop_reason}")
        if self.mlog is not None:
            self.mlog.close(timeout_s=2.5)
        clean = True
        if self.session is not None:
            clean = close_session(self.session, timeout_s=session_timeout_s)
            self.session = None
        return clean

    def run(self, on_ready: Callable[[], None] | None = None) -> bool:
        """:meth:`start`, call ``on_ready``, wait for a stop request, :meth:`close`."""
        try:
            self.start()
            if on_ready is not None:
                on_ready()
            self.wait()
        finally:
            clean = self.close()
        return clean

    # ------------------------------------------------------------------ packets in
    def _on_packet(self, sample: zenoh.Sample) -> None:
        t_ns = time.monotonic_ns() - self.t0_ns
        try:
            key = str(sample.key_expr)
            data = sample.payload.to_bytes()
        except Exception as exc:  # pragma: no cover - defensive
            self._reject("packet", f"unreadable sample: {exc}", "?", b"", t_ns, "unreadable")
            return
        c = self._by_out_key.get(key)
        if c is None:
            parsed = keys.parse_out_key(key)
            if parsed is None:
                reason = "malformed_key"
            elif parsed[0] != self.run_id:  # pragma: no cover - the wildcard excludes it
                reason = "wrong_run"
            else:
                reason = "unknown_channel"
            self._reject("packet", reason, key, data, t_ns)
            return
        if sample.kind != zenoh.SampleKind.PUT:
            self._reject("packet", "delete", key, b"", t_ns)
            return
        ch = c.channel
        with self._cv:
            # t_in is stamped under the lock, so the channel model sees non-decreasing send
            # times in exactly the order it is called (even with concurrent callbacks).
            t_ns = time.monotonic_ns() - self.t0_ns
            t_in = t_ns * 1e-9
            n = c.n_in
            c.n_in = n + 1
            down_before = ch.dropped_down
            # the models' time is experiment time (down windows, traces start at the start
            # command); arrivals are mapped back to the netem clock
            t0m = self.model_t0_s
            arrivals = [ta + t0m for ta in ch.transmit(t_in - t0m)]
            down = ch.dropped_down != down_before
            if arrivals and not self._sched_stop:
                heap = self._heap
                earliest = heap[0][0] if heap else None
                for k, t_due in enumerate(arrivals):
                    self._push_counter += 1
                    heapq.heappush(heap, (t_due, self._push_counter, c, data, n, k, t_in))
                c.queued += len(arrivals)
                if earliest is None or arrivals[0] < earliest:
                    self._cv.notify()
        mlog = self.mlog
        if mlog is None:
            return
        mlog.log("/netem/in", {"data": data, "len": len(data), "src": c.src, "dst": c.dst,
                               "n": n, "t_in": t_in}, t_ns)
        if not arrivals:
            mlog.log("/netem/drop", {"src": c.src, "dst": c.dst, "n": n, "t_in": t_in,
                                     "reason": "down" if down else "loss"}, t_ns)
        elif len(arrivals) > 1:
            mlog.log("/netem/dup", {"src": c.src, "dst": c.dst, "n": n, "t_in": t_in,
                                    "scheduled_s": arrivals[1]}, t_ns)

    # ------------------------------------------------------------------ scheduler
    def _scheduler(self) -> None:
        """Publish heap items at their due times (runs in its own thread)."""
        cv = self._cv
        heap = self._heap
        t0_ns = self.t0_ns
        mono = time.monotonic_ns
        sleep = time.sleep
        while True:
            batch: list[tuple[float, int, _Chan, bytes, int, int, float]] = []
            with cv:
                while not self._sched_stop:
                    if not heap:
                        cv.wait(0.5)
                        continue
                    wait = heap[0][0] - (mono() - t0_ns) * 1e-9 - SPIN_S
                    if wait <= 0:
                        break
                    cv.wait(wait)
                if self._sched_stop:
                    return
                due = heap[0][0]
                now = (mono() - t0_ns) * 1e-9
                while heap and heap[0][0] <= now:
                    item = heapq.heappop(heap)
                    item[2].queued -= 1
                    batch.append(item)
            if not batch:
                # Fine wait for the last < SPIN_S with the lock released (an earlier item
                # may be pushed meanwhile; the loop then simply takes it first): a short
                # sleep down to FINE_SLACK_S before the due time, then a busy spin that keeps
                # the GIL (giving it away this close to the deadline may cost a switch
                # interval to get it back).
                due_ns = t0_ns + int(due * 1e9)
                rem = (due_ns - mono()) * 1e-9
                if rem > FINE_SLACK_S:
                    sleep(rem - FINE_SLACK_S)
                while mono() < due_ns:
                    pass
                continue
            for item in batch:
                try:
                    self._publish(item)
                except Exception:  # pragma: no cover - never let the scheduler die
                    _log.exception("netem scheduler: cannot forward a packet")

    def _publish(self, item: tuple[float, int, _Chan, bytes, int, int, float]) -> None:
        t_due, _, c, data, n, copy, t_in = item
        t_ns = time.monotonic_ns() - self.t0_ns
        actual = t_ns * 1e-9
        try:
            c.publisher.put(data)
        except Exception as exc:  # a closing session; never kill the scheduler
            _log.warning("publish on %s failed: %s", c.in_key, exc)
        err = actual - t_due
        with self._stats_lock:
            c.n_out += 1
            c.err_n += 1
            c.err_sum += err
            if err > c.err_max:
                c.err_max = err
            if err < c.err_min:
                c.err_min = err
            b = int(err * _INV_BIN)
            c.hist[b if 0 <= b < HIST_BINS else (0 if b < 0 else HIST_BINS - 1)] += 1
        if self.mlog is not None:
            self.mlog.log(
                "/netem/out",
                {"src": c.src, "dst": c.dst, "n": n, "copy": copy, "t_in": t_in,
                 "scheduled_s": t_due, "actual_s": actual, "delay_s": actual - t_in,
                 "error_s": err},
                t_ns,
            )

    # ------------------------------------------------------------------ reconfiguration
    def apply_set(self, raw: bytes, t_ns: int | None = None) -> dict[str, Any]:
        """Validate and apply one ``netem/set`` payload; returns the result record.

        Never raises: an invalid message is logged on ``/netem/rejected`` and reported with
        ``ok = False``.
        """
        t_ns = self._now_ns() if t_ns is None else t_ns
        req_id: str | None = None
        try:
            doc = json.loads(raw)
            if isinstance(doc, dict) and isinstance(doc.get("id"), str):
                req_id = doc["id"]
            msg = NetemSetMessage.model_validate(doc)
        except Exception as exc:  # ValueError, ValidationError, RecursionError (deep JSON), …
            reason = f"invalid set message: {exc}".replace("\n", "; ")[:2000]
            return self._set_result(req_id, "?", False, reason, raw, t_ns, "invalid")
        if msg.channel == "*":
            targets = list(self.chans.values())
        elif msg.channel in self._by_name:
            targets = [self._by_name[msg.channel]]
        else:
            return self._set_result(
                msg.id, msg.channel, False,
                f"unknown channel {msg.channel!r} (channels: "
                f"{', '.join(self._by_name) or 'none'}, or '*')", raw, t_ns, "unknown_channel")
        override = msg.model.model_dump_json(exclude_none=True)
        errors: list[str] = []
        changed: list[tuple[_Chan, str]] = []
        with self._lock:
            for c in targets:
                try:
                    new = msg.model.apply(c.channel.model)
                    ChannelModel.model_validate(new.model_dump())
                    c.channel.set_model(new)
                    changed.append((c, new.model_dump_json()))
                except Exception as exc:  # e.g. a trace file missing on this host
                    errors.append(f"{c.name}: {exc}")
            self.sets_applied += bool(changed)
            # Every packet stamped after this instant is transmitted with the new model.
            t_applied = self._now_ns()
        for c, model_json in changed:
            self._log_model(c, "set", msg.id or "", override, t_applied, model_json)
            _log.info("channel %s reconfigured: %s", c.name, override)
        return self._set_result(msg.id, msg.channel, not errors, "; ".join(errors),
                                raw if errors else b"", t_ns, "apply_failed")

    def _set_result(self, req_id: str | None, channel: str, ok: bool, error: str, raw: bytes,
                    t_ns: int, category: str) -> dict[str, Any]:
        res = {"id": req_id, "channel": channel, "ok": ok, "error": error, "t_s": t_ns * 1e-9}
        with self._lock:
            self._recent_sets.append(res)
        if not ok:
            self._reject("set", error, keys.netem_set_key(self.run_id), raw, t_ns, category)
        return res

    def _on_set(self, sample: zenoh.Sample) -> None:
        t_ns = self._now_ns()
        try:
            raw = sample.payload.to_bytes()
        except Exception:  # pragma: no cover - defensive
            raw = b""
        self.apply_set(raw, t_ns)

    def _on_control(self, sample: zenoh.Sample) -> None:
        t_ns = self._now_ns()
        raw = b""
        try:
            raw = sample.payload.to_bytes()
            msg = json.loads(raw)
            cmd = msg.get("cmd") if isinstance(msg, dict) else None
            if not isinstance(cmd, str):
                raise ValueError("expected an object with a string 'cmd'")
        except Exception as exc:
            self._reject("control", f"invalid control message: {exc}",
                         keys.control_key(self.run_id), raw, t_ns, "invalid")
            return
        self._event(f"control:{cmd}", raw.decode("utf-8", "replace")[:500])
        if cmd == "start":
            self.model_t0_s = t_ns * 1e-9
        if cmd == "stop":
            self.request_stop("control stop")

    # ------------------------------------------------------------------ status
    def status(self) -> dict[str, Any]:
        """JSON-safe status snapshot."""
        with self._lock:
            chans = {}
            for c in self.chans.values():
                ch = c.channel
                st = ch.stats()
                chans[c.name] = {
                    "src": c.src, "dst": c.dst,
                    "in": c.n_in,
                    "dropped": st.dropped, "dropped_loss": st.dropped_loss,
                    "dropped_down": st.dropped_down, "duplicated": st.duplicated,
                    "queued": c.queued, "discarded": c.discarded,
                    "model": ch.model.model_dump(mode="json"),
                    "delay": {"min_s": st.delay_min_s, "mean_s": st.delay_mean_s,
                              "max_s": st.delay_max_s},
                }
            sets = list(self._recent_sets)
            rejected = dict(self.rejected)
            queued_total = len(self._heap)
        tot_hist = [0] * HIST_BINS
        tot_n, tot_sum, tot_min, tot_max = 0, 0.0, math.inf, 0.0
        with self._stats_lock:
            snap = [(c, c.n_out, c.err_n, c.err_sum, c.err_min, c.err_max, list(c.hist))
                    for c in self.chans.values()]
        for c, n_out, n, total, vmin, vmax, hist in snap:
            chans[c.name]["out"] = n_out
            chans[c.name]["delay_error"] = _error_stats(n, total, vmin, vmax, hist)
            tot_n += n
            tot_sum += total
            tot_min = min(tot_min, vmin)
            tot_max = max(tot_max, vmax)
            tot_hist = [a + b for a, b in zip(tot_hist, hist)]
        return {
            "proc": PROC_NAME,
            "run": self.run_id,
            "pid": os.getpid(),
            "t_s": self.now(),
            "channels": chans,
            "queued": queued_total,
            "delay_error": _error_stats(tot_n, tot_sum, tot_min, tot_max, tot_hist),
            "rejected": rejected,
            "sets": sets,
            "sets_applied": self.sets_applied,
            "log": self.mlog.stats() if self.mlog is not None else None,
        }

    def _on_query(self, query: zenoh.Query) -> None:
        try:
            body = json.dumps(self.status(), allow_nan=False)
            query.reply(keys.status_key(self.run_id, PROC_NAME), body)
        except Exception as exc:  # never let a status query kill the callback thread
            _log.warning("status query failed: %s", exc)


# --------------------------------------------------------------------------- netem CLI
def _add_netem_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="scenario YAML file")
    p.add_argument("--connect", required=True, action="append",
                   help="Zenoh endpoint of the router (repeatable)")
    p.add_argument("--run", required=True, help="run id")
    p.add_argument("-o", "--out", type=Path, default=None,
                   help="output folder for netem.mcap (default runs/<run>)")
    p.add_argument("--open-deadline", type=float, default=10.0,
                   help="seconds to retry reaching the router (default 10)")
    p.add_argument("--express", action="store_true",
                   help="publish forwarded packets with Zenoh's express flag (no batching; "
                        "each put is a socket write, ~40 µs instead of ~1 µs)")
    p.add_argument("--congestion", choices=("drop", "block"), default="drop",
                   help="Zenoh congestion control of the forwarded packets (default drop)")
    p.add_argument("--switch-interval-ms", type=float, default=0.5,
                   help="Python GIL switch interval in ms (default 0.5; Python's own is 5)")
    p.add_argument("-v", "--verbose", action="store_true", help="info logging on stderr")
    p.set_defaults(func=cmd_netem)


def cmd_netem(args: argparse.Namespace) -> int:
    """Run the netem router process (the ``netem`` subcommand)."""
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(asctime)s netem %(levelname)s %(message)s", stream=sys.stderr,
    )
    try:
        run = keys.check_run_id(args.run)
        scenario = load_scenario(args.scenario)
    except ValueError as exc:
        print(f"rpbc-dist netem: {exc}", file=sys.stderr)
        return EXIT_INVALID
    except ScenarioError as err:
        for line in err.problems:
            print(f"{args.scenario}: {line}", file=sys.stderr)
        return EXIT_INVALID
    if not scenario.network.emulate:
        print("rpbc-dist netem: warning: the scenario has network.emulate = false; agents will "
              "not route through the netem", file=sys.stderr)
    if args.switch_interval_ms > 0:
        sys.setswitchinterval(args.switch_interval_ms * 1e-3)
    out = args.out if args.out is not None else Path("runs") / run
    try:
        router = NetemRouter(scenario, run, args.connect, out,
                             open_deadline_s=args.open_deadline, express=args.express,
                             congestion=args.congestion)
    except ValueError as exc:  # e.g. a delay trace file that cannot be read
        print(f"rpbc-dist netem: {args.scenario}: {exc}", file=sys.stderr)
        return EXIT_INVALID

    def _on_signal(signum: int, _frame: Any) -> None:
        router.request_stop(signal.Signals(signum).name)

    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)

    def _ready() -> None:
        # Move everything allocated at start-up (modules, pydantic, the scenario) out of the
        # cyclic GC's reach: a full collection then scans only run-time objects.
        gc.collect()
        gc.freeze()
        sys.stdout.write(f"netem ready run={run} channels={len(router.chans)}\n")
        sys.stdout.flush()

    try:
        clean = router.run(on_ready=_ready)
    except SessionOpenError as exc:
        print(f"rpbc-dist netem: {exc}", file=sys.stderr)
        return EXIT_FAIL
    if not clean:
        _log.warning("Zenoh session close timed out; exiting hard (netem.mcap is finished)")
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)
    return EXIT_OK


def add_netem_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register the ``netem`` subcommand (``func`` = :func:`cmd_netem`)."""
    p = subparsers.add_parser(
        "netem", help="run the network-emulation router of a run",
        description="Forward rpbc/<run>/out/<src>/<dst> to rpbc/<run>/in/<dst>/<src> through "
                    "the scenario's channel models (delay, loss, duplication, down windows).")
    _add_netem_args(p)
    return p


# --------------------------------------------------------------------------- netem-set
def build_override(
    *,
    delay_min: float | None = None,
    delay_max: float | None = None,
    slope: float | None = None,
    delay_constant: float | None = None,
    loss: float | None = None,
    json_text: str | None = None,
) -> ChannelOverride:
    """The :class:`ChannelOverride` described by the ``netem-set`` options.

    ``json_text`` is a ChannelOverride document; the explicit options replace its fields.

    Raises:
        ValueError: contradictory / incomplete options or an invalid model (clear message).
    """
    doc: dict[str, Any] = {}
    if json_text is not None:
        try:
            loaded = json.loads(json_text)
        except ValueError as exc:
            raise ValueError(f"--json is not valid JSON: {exc}") from None
        if not isinstance(loaded, dict):
            raise ValueError("--json must be a JSON object (a ChannelOverride)")
        doc.update(loaded)
    walk = (delay_min, delay_max, slope)
    if delay_constant is not None and any(v is not None for v in walk):
        raise ValueError("--delay-constant cannot be combined with --delay-min/--delay-max/"
                         "--slope")
    if delay_constant is not None:
        doc["delay"] = {"kind": "constant", "value_s": delay_constant}
    elif any(v is not None for v in walk):
        if delay_min is None or delay_max is None:
            raise ValueError("a random-walk delay needs both --delay-min and --delay-max")
        d: dict[str, Any] = {"kind": "random_walk", "min_s": delay_min, "max_s": delay_max}
        if slope is not None:
            d["max_slope"] = slope
        doc["delay"] = d
    if loss is not None:
        doc["loss"] = {"kind": "bernoulli", "p": loss}
    if not doc:
        raise ValueError("nothing to set: give --delay-*, --loss or --json")
    try:
        return ChannelOverride.model_validate(doc)
    except ValidationError as exc:
        lines = [f"{'.'.join(str(x) for x in e['loc']) or '(top level)'}: {e['msg']}"
                 for e in exc.errors()]
        raise ValueError("invalid channel model: " + "; ".join(lines)) from None


def query_status(session: zenoh.Session, run: str, timeout_s: float = 1.0) -> dict[str, Any] | None:
    """The netem's status (``None`` if nobody answered in time or the reply is not JSON)."""
    try:
        for reply in session.get(keys.status_key(run, PROC_NAME), timeout=timeout_s):
            if reply.ok is not None:
                doc = json.loads(reply.ok.payload.to_string())
                if isinstance(doc, dict):
                    return doc
    except Exception:
        return None
    return None


def _reflects(status: dict[str, Any], channels: list[str], override: ChannelOverride) -> bool:
    want = override.model_dump(mode="json", exclude_none=True)
    for name in channels:
        model = status.get("channels", {}).get(name, {}).get("model", {})
        for fld, value in want.items():
            if model.get(fld) != value:
                return False
    return True


def netem_set(
    run: str,
    connect: str | list[str],
    channel: str,
    override: ChannelOverride,
    *,
    timeout_s: float = 5.0,
    out: Callable[[str], None] = print,
    err: Callable[[str], None] = lambda s: print(s, file=sys.stderr),
) -> int:
    """Publish one reconfiguration and wait until the netem's status reflects it.

    Returns an exit code: 0 applied, 1 no netem / rejected by the netem / timeout, 2 invalid
    input (unknown channel).
    """
    t_end = time.monotonic() + timeout_s
    req_id = uuid.uuid4().hex
    session = open_session(client_config(connect), deadline_s=timeout_s)
    try:
        status = None
        while status is None and time.monotonic() < t_end:
            status = query_status(session, run, timeout_s=max(0.1, min(1.0,
                                                                       t_end - time.monotonic())))
        if status is None:
            err(f"rpbc-dist netem-set: no netem answers on {keys.status_key(run, PROC_NAME)} "
                f"within {timeout_s:g} s")
            return EXIT_FAIL
        known = list(status.get("channels", {}))
        if channel != "*" and channel not in known:
            err(f"rpbc-dist netem-set: unknown channel {channel!r}; the netem of run {run!r} "
                f"has: {', '.join(known) or 'none'} (or '*')")
            return EXIT_INVALID
        targets = known if channel == "*" else [channel]
        msg = NetemSetMessage(channel=channel, model=override, id=req_id)
        session.put(keys.netem_set_key(run), msg.model_dump_json(exclude_none=True))
        while time.monotonic() < t_end:
            status = query_status(session, run, timeout_s=max(0.1, min(1.0,
                                                                       t_end - time.monotonic())))
            if status is not None:
                for res in status.get("sets", []):
                    if res.get("id") == req_id:
                        if not res.get("ok"):
                            err(f"rpbc-dist netem-set: the netem rejected the change: "
                                f"{res.get('error')}")
                            return EXIT_FAIL
                        if _reflects(status, targets, override):
                            out(f"netem-set: channel {channel} updated: "
                                f"{override.model_dump_json(exclude_none=True)}")
                            return EXIT_OK
            time.sleep(0.05)
        err(f"rpbc-dist netem-set: the netem status did not reflect the change within "
            f"{timeout_s:g} s")
        return EXIT_FAIL
    finally:
        if not close_session(session):
            err("rpbc-dist netem-set: warning: Zenoh session close timed out")


def _channel_arg(s: str) -> str:
    if s == "*":
        return s
    parts = s.split("-")
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(f"channel must be 'src-dst' or '*', got {s!r}")
    try:
        src, dst = (keys.check_agent_id(int(x)) for x in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"channel must be 'src-dst' with agent ids 0..65535, or '*', got {s!r}") from None
    return f"{src}-{dst}"


def _add_netem_set_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--run", required=True, help="run id")
    p.add_argument("--connect", required=True, action="append",
                   help="Zenoh endpoint of the router (repeatable)")
    p.add_argument("--channel", required=True, type=_channel_arg,
                   help="directed channel 'src-dst', or '*' for all")
    p.add_argument("--delay-min", type=float, default=None, help="random-walk lower bound [s]")
    p.add_argument("--delay-max", type=float, default=None, help="random-walk upper bound [s]")
    p.add_argument("--slope", type=float, default=None, help="random-walk max |dT/dt| (< 1)")
    p.add_argument("--delay-constant", type=float, default=None, help="constant delay [s]")
    p.add_argument("--loss", type=float, default=None, help="Bernoulli loss probability")
    p.add_argument("--json", dest="json_text", default=None,
                   help="a ChannelOverride as JSON, e.g. '{\"loss\": {\"kind\": \"none\"}}'")
    p.add_argument("--timeout", type=float, default=5.0,
                   help="seconds to wait for the netem's status to reflect the change")
    p.set_defaults(func=cmd_netem_set)


def cmd_netem_set(args: argparse.Namespace) -> int:
    """Reconfigure a running netem (the ``netem-set`` subcommand)."""
    try:
        keys.check_run_id(args.run)
        override = build_override(
            delay_min=args.delay_min, delay_max=args.delay_max, slope=args.slope,
            delay_constant=args.delay_constant, loss=args.loss, json_text=args.json_text)
    except ValueError as exc:
        print(f"rpbc-dist netem-set: {exc}", file=sys.stderr)
        return EXIT_INVALID
    try:
        return netem_set(args.run, args.connect, args.channel, override,
                         timeout_s=args.timeout)
    except SessionOpenError as exc:
        print(f"rpbc-dist netem-set: {exc}", file=sys.stderr)
        return EXIT_FAIL


def add_netem_set_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register the ``netem-set`` subcommand (``func`` = :func:`cmd_netem_set`)."""
    p = subparsers.add_parser(
        "netem-set", help="reconfigure a channel of a running netem",
        description="Publish a channel-model override on rpbc/<run>/netem/set and wait until "
                    "the netem's status reflects it (exit 0), or fail (1) / reject input (2).")
    _add_netem_set_args(p)
    return p


# --------------------------------------------------------------------------- entry point
def main(argv: list[str] | None = None) -> int:
    """``python -m rpbc_dist.runtime.netem [netem] SCENARIO …`` or ``… netem-set …``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["netem-set"]:
        p = argparse.ArgumentParser(prog="rpbc-dist netem-set",
                                    description=cmd_netem_set.__doc__)
        _add_netem_set_args(p)
        argv = argv[1:]
    else:
        if argv[:1] == ["netem"]:
            argv = argv[1:]
        p = argparse.ArgumentParser(prog="rpbc-dist netem", description=cmd_netem.__doc__)
        _add_netem_args(p)
    args = p.parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
