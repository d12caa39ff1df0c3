"""``rpbc-dist play RUN_DIR --live [PORT]``: a recorded run served as the live view, no Zenoh.

The run's MCAP files are read on one timeline (the host clock of
:mod:`rpbc_dist.analysis.clocks`, as ``play`` does) and paced in real time scaled by ``rate``;
what the processes logged is turned into what they publish live:

* every ``TELEMETRY_EVERY``-th ``/agent/tick`` of an agent (z, ż, the ledger, the loop timing)
  plus the newest ``q`` of its ``/agent/state`` blocks → one telemetry message
  (:data:`rpbc_dist.schemas.topics.TELEMETRY_SCHEMA`);
* the netem's ``/netem/out`` (originals: their delay) and ``/netem/drop`` → the counters of its
  status queryable, every :data:`NETEM_EVERY_NS` of log time;

both into the same :class:`~rpbc_dist.runtime.live.LiveServer` as ``rpbc-dist live``, so a
recorded and a running experiment show the same channels.  Log times on the Foxglove channels
are the recording's (shifted to start now), and the server advertises its clock (``Time``
capability), so plots show run seconds at any rate.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from rpbc_dist.analysis.clocks import CLOCK_HOST, timeline
from rpbc_dist.logs.agent_layout import decode_state_block
from rpbc_dist.logs.merge import Sources, merged_messages, open_sources
from rpbc_dist.runtime.agent import TELEMETRY_EVERY
from rpbc_dist.runtime.live import LiveServer
from rpbc_dist.runtime.play import PlayStats
from rpbc_dist.schemas import keys
from rpbc_dist.schemas.scenario import Scenario, parse_scenario
from rpbc_dist.schemas.topics import AGENT_STATE, AGENT_TICK, NETEM_DROP, NETEM_OUT

__all__ = ["NETEM_EVERY_NS", "RunReplay", "play_live", "scenario_of"]

NETEM_EVERY_NS = 500_000_000
"""Log time between two netem status snapshots (the live server polls twice a second)."""
LINGER_S = 0.5
"""How long the server stays up after the last message."""
TOPICS = (AGENT_TICK, AGENT_STATE, NETEM_OUT, NETEM_DROP)


def scenario_of(src: Sources) -> Scenario:
    """The scenario recorded in the sources' metadata (the first file that has one).

    Raises:
        ValueError: no file carries a scenario.
    """
    for sv in src.surveys:
        raw = sv.meta("scenario").get("json")
        if raw:
            return parse_scenario(json.loads(raw))
    raise ValueError("no scenario in the metadata of " + ", ".join(map(str, src.files)))


class RunReplay:
    """Turns a run's logged messages into telemetry messages and netem snapshots."""

    def __init__(self, live: LiveServer) -> None:
        self.live = live
        self.q: dict[str, list[float]] = {}
        self.netem: dict[str, dict[str, Any]] = {}
        self._next_netem: int | None = None

    def message(self, proc: str, topic: str, data: bytes, t: int, log_ns: int) -> bool:
        """Handle one logged message of process ``proc`` at timeline time ``t``; logs at
        ``log_ns``.  Returns whether something was published."""
        if topic == AGENT_STATE:
            obj = json.loads(data)
            _tick0, rows, layout = decode_state_block(obj)
            a, b = layout["q"]
            if len(rows):
                self.q[proc] = rows[-1, a:b].tolist()
            return False
        if topic == AGENT_TICK:
            obj = json.loads(data)
            k = int(obj.get("period", 0))
            if k % TELEMETRY_EVERY:
                return False
            self.live.telemetry(self._telemetry(proc, obj), log_ns)
            return True
        if topic in (NETEM_OUT, NETEM_DROP):
            self._count(topic, json.loads(data))
            if self._next_netem is None:
                self._next_netem = t + NETEM_EVERY_NS
            if t >= self._next_netem:
                self._next_netem = t + NETEM_EVERY_NS
                self.live.netem({"t_s": t * 1e-9, "channels": self.netem}, log_ns)
                return True
        return False

    def _telemetry(self, proc: str, tick: dict[str, Any]) -> dict[str, Any]:
        msg = {
            "proc": proc,
            "t": tick.get("t", 0.0),
            "period": tick.get("period", 0),
            "axes": [],
            "z": tick.get("z", []),
            "zdot": tick.get("zdot", []),
            "q": self.q.get(proc, []),
            "edges": tick.get("ledger", {}),
        }
        for k in ("lateness_us", "misses"):
            if k in tick:
                msg[k] = tick[k]
        return msg

    def _count(self, topic: str, rec: dict[str, Any]) -> None:
        try:
            name = f"{int(rec['src'])}-{int(rec['dst'])}"
        except (KeyError, TypeError, ValueError):
            return
        c = self.netem.setdefault(
            name, {"in": 0, "out": 0, "dropped": 0, "delay": {"mean_s": None, "max_s": None}}
        )
        if topic == NETEM_DROP:
            c["in"] += 1
            c["dropped"] += 1
            return
        c["out"] += 1
        if int(rec.get("copy", 0)) != 0:
            return
        c["in"] += 1  # a packet whose fate is known: delivered (its first copy) or dropped
        d = rec.get("delay_s")
        if isinstance(d, (int, float)) and math.isfinite(d):
            n = c["in"] - c["dropped"]
            mean = c["delay"]["mean_s"] or 0.0
            c["delay"]["mean_s"] = mean + (d - mean) / n
            c["delay"]["max_s"] = max(d, c["delay"]["max_s"] or d)


def _wanted(src: Sources) -> list[set[int]]:
    return [
        {c for c, ch in sv.channels.items() if ch.topic in TOPICS and ch.message_encoding == "json"}
        for sv in src.surveys
    ]


def play_live(
    inputs: Sequence[str | Path],
    port: int,
    host: str = "127.0.0.1",
    *,
    rate: float = 1.0,
    loop: bool = False,
    start_offset_s: float = 0.0,
    clock: str = CLOCK_HOST,
    progress: Callable[[str], None] | None = None,
    stop: Callable[[], bool] | None = None,
    ready: Callable[[LiveServer], None] | None = None,
    settle_s: float = 0.0,
) -> PlayStats:
    """Serve a recorded run as the live view (module docstring) until it ends (or, with
    ``loop``, until ``stop()``); ``ready(server)`` is called once the server listens, then
    playback starts ``settle_s`` later.

    Raises:
        FileNotFoundError: no input files.
        ValueError: ``rate`` is not a positive number, or no scenario in the files.
        RuntimeError: the port cannot be bound.
    """
    if rate <= 0 or not math.isfinite(rate):
        raise ValueError("rate must be a positive number")
    src = open_sources(inputs)
    scenario = scenario_of(src)
    tl = timeline(src.surveys, clock)
    offsets = [tl.offset(i) for i in range(len(src.surveys))]
    wanted = _wanted(src)
    has_netem = any(keys.NETEM == p for p in src.prefixes)
    live = LiveServer(
        scenario,
        port,
        host,
        name=f"rpbc-dist play {scenario.name}",
        network=has_netem,
        time_capability=True,
    )
    stats = PlayStats()
    stopped = stop or (lambda: False)
    try:
        if ready is not None:
            ready(live)
        time.sleep(settle_s)
        while not stopped():
            if stats.loops:
                live.reset()  # a new pass: fresh trails and netem windows
            replay = RunReplay(live)
            if not _one_pass(
                src, offsets, wanted, replay, rate, start_offset_s, stats, stopped, progress
            ):
                stats.interrupted = True
                break
            stats.loops += 1
            if not loop:
                break
        stats.published = live.published
        time.sleep(LINGER_S)  # let the clients' queues drain before the server stops
    finally:
        live.close()
    return stats


def _one_pass(
    src: Sources,
    offsets: list[dict[int, int]],
    wanted: list[set[int]],
    replay: RunReplay,
    rate: float,
    start_offset_s: float,
    stats: PlayStats,
    stopped: Callable[[], bool],
    progress: Callable[[str], None] | None,
) -> bool:
    """Every message once, paced; ``False`` if stopped."""
    live = replay.live
    wall0 = time.perf_counter()
    unix0 = time.time_ns()
    t_first: int | None = None
    log_ns = unix0
    next_report = wall0
    for t, i, _g, _k, m in merged_messages(src.surveys, offsets, wanted):
        if t_first is None:
            t_first = t + int(start_offset_s * 1e9)
        if t < t_first:
            continue
        due = wall0 + (t - t_first) * 1e-9 / rate
        while (left := due - time.perf_counter()) > 0:
            if stopped():
                return False
            time.sleep(min(left, 0.05))
        stats.max_late_s = max(stats.max_late_s, time.perf_counter() - due)
        log_ns = unix0 + (t - t_first)
        topic = src.surveys[i].channels[m.channel_id].topic
        replay.message(src.prefixes[i], topic, bytes(m.data), t, log_ns)
        live.tick(log_ns, time.monotonic_ns())
        now = time.perf_counter()
        if now >= next_report:
            next_report = now + 0.1
            live.broadcast_time(log_ns)
            if progress is not None:
                progress(f"play --live: {(t - t_first) * 1e-9:9.3f} s, {live.published} msgs")
        if stopped():
            return False
    if t_first is not None:
        live.flush(log_ns)
        live.broadcast_time(log_ns)
    return True
