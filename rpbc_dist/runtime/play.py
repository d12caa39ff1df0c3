"""Republish logged MCAP messages on Zenoh with their logged timing (like ``rosbag play``).

:func:`play` reads the sources with :func:`rpbc_dist.logs.merge.merged_messages` (all files on
one timeline, by default the host clock of :mod:`rpbc_dist.analysis.clocks`) and puts each JSON
payload, as logged, on ``<prefix>/<process>/<topic>`` (:func:`play_key`) with the logged
timing scaled by ``1/rate``.  :func:`start_router` / :func:`stop_router` run a private Zenoh
router for it (``rpbc-dist play`` without ``--connect``).
"""

from __future__ import annotations

import math
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from rpbc_dist.analysis.clocks import CLOCK_HOST, timeline
from rpbc_dist.logs.merge import Sources, Timeline, merged_messages, open_sources
from rpbc_dist.runtime.session import client_config, close_session, open_session

__all__ = ["PlayStats", "play", "play_key", "start_router", "stop_router", "topic_matcher"]


def start_router() -> tuple[subprocess.Popen[bytes], str]:
    """Start ``python -m rpbc_dist.cli router`` on a free loopback port; returns
    (process, endpoint).

    Raises:
        RuntimeError: the router did not announce its endpoint.
    """
    proc = subprocess.Popen(
        [sys.executable, "-m", "rpbc_dist.cli", "router", "--listen", "tcp/127.0.0.1:0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
    )
    assert proc.stdout is not None
    line = proc.stdout.readline().decode().strip()
    if not line:
        proc.wait(5)
        raise RuntimeError("the Zenoh router did not start")
    return proc, line


def stop_router(proc: subprocess.Popen[bytes]) -> None:
    """Stop a router of :func:`start_router` (SIGTERM, SIGKILL after 8 s)."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(8)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


def topic_matcher(patterns: Sequence[str] | None) -> Callable[[str, str], bool]:
    """``match(topic, prefixed_topic)``: whether a topic (``/agent/tick``) or its prefixed form
    (``/agent-0/agent/tick``) matches one of ``patterns`` (all match if none); ``*`` and ``**``
    globs are allowed (``*`` does not cross ``/``)."""
    if not patterns:
        return lambda topic, full: True
    regs = []
    for p in patterns:
        rx = re.escape(p).replace(r"\*\*", ".*").replace(r"\*", "[^/]*")
        regs.append(re.compile(rx + r"\Z"))
    return lambda topic, full: any(r.match(topic) or r.match(full) for r in regs)


def play_key(prefix: str, process: str, topic: str) -> str:
    """The Zenoh key of a replayed topic: ``<prefix>/<process>/<topic without leading '/'>``."""
    return "/".join(p for p in (prefix.strip("/"), process, topic.strip("/")) if p)


@dataclass
class PlayStats:
    """What :func:`play` did: messages published, loops, worst lateness [s]."""

    published: int = 0
    loops: int = 0
    max_late_s: float = 0.0
    interrupted: bool = False
    #: ``<process>:<topic>`` not played because their clock could not be aligned (host clock)
    skipped: list[str] = field(default_factory=list)

    def done_line(self) -> str:
        """The last line ``rpbc-dist play`` prints."""
        what = "interrupted" if self.interrupted else "done"
        return (
            f"{what}: {self.published} messages published, {self.loops} loop(s), "
            f"max lateness {self.max_late_s * 1e3:.1f} ms"
        )


def _choose(
    src: Sources, tl: Timeline, match: Callable[[str, str], bool], stats: PlayStats
) -> list[set[int] | None]:
    """The channel ids to play per source: JSON channels that match, minus those on a clock
    that cannot be aligned (listed in ``stats.skipped``)."""
    wanted: list[set[int] | None] = []
    for i, sv in enumerate(src.surveys):
        chosen = {
            c
            for c, ch in sv.channels.items()
            if ch.message_encoding == "json"
            and match(ch.topic, f"/{src.prefixes[i]}/{ch.topic.lstrip('/')}")
        }
        # a Unix-time log (router) with nothing to relate it to the host clock would start
        # decades after everything else: leave it out
        bad = {c for c in chosen if tl.label(i).get(c) == "unix?"}
        stats.skipped += [f"{src.prefixes[i]}:{sv.channels[c].topic}" for c in sorted(bad)]
        wanted.append(chosen - bad)
    return wanted


def _time_range(
    src: Sources, tl: Timeline, wanted: list[set[int] | None]
) -> tuple[int, int] | None:
    """(first, last) mapped log time [ns] of the wanted channels; ``None``: no message."""
    firsts, lasts = [], []
    for i, sv in enumerate(src.surveys):
        off = tl.offset(i)
        for c, st in sv.stats.items():
            if c in (wanted[i] or ()) and st.first is not None and st.last is not None:
                firsts.append(st.first + off.get(c, 0))
                lasts.append(st.last + off.get(c, 0))
    return (min(firsts), max(lasts)) if firsts else None


@dataclass
class _Pass:
    """One pass over the messages (a loop of :func:`play`)."""

    src: Sources
    tl: Timeline
    wanted: list[set[int] | None]
    pubs: dict[tuple[int, int], Any]
    rate: float
    t_first: int
    total_s: float
    start_offset_s: float
    progress: Callable[[str], None] | None
    stopped: Callable[[], bool]

    def _wait(self, due: float) -> bool:
        """Sleep until ``due`` (perf_counter s); ``False`` if stopped meanwhile."""
        while True:
            if self.stopped():
                return False
            rem = due - time.perf_counter()
            if rem <= 0:
                return True
            time.sleep(min(rem, 0.1))

    def _report(self, t: int, stats: PlayStats) -> None:
        pos = (t - self.t_first) * 1e-9
        total, off = self.total_s, self.start_offset_s
        assert self.progress is not None
        self.progress(
            f"play: {pos + off:9.3f} / {total + off:.3f}"
            f" s ({100 * pos / total if total else 100:5.1f} %), "
            f"{stats.published} msgs, loop {stats.loops + 1}"
        )

    def run(self, stats: PlayStats) -> bool:
        """Publish every message once; ``False`` if stopped."""
        wall0 = time.perf_counter()
        next_report = wall0
        offsets = [self.tl.offset(i) for i in range(len(self.src.surveys))]
        for t, i, _g, _k, m in merged_messages(self.src.surveys, offsets, self.wanted):
            if t < self.t_first:
                continue
            due = wall0 + (t - self.t_first) * 1e-9 / self.rate
            if not self._wait(due):
                return False
            stats.max_late_s = max(stats.max_late_s, time.perf_counter() - due)
            self.pubs[(i, m.channel_id)].put(m.data, attachment=str(m.log_time).encode())
            stats.published += 1
            now = time.perf_counter()
            if self.progress is not None and now >= next_report:
                next_report = now + 0.5
                self._report(t, stats)
        return True


def play(
    inputs: Sequence[str | Path],
    connect: str,
    *,
    rate: float = 1.0,
    topics: Sequence[str] | None = None,
    loop: bool = False,
    start_offset_s: float = 0.0,
    prefix: str = "rpbc/play",
    clock: str = CLOCK_HOST,
    progress: Callable[[str], None] | None = None,
    stop: Callable[[], bool] | None = None,
    settle_s: float = 0.2,
) -> PlayStats:
    """Republish logged messages on Zenoh with their logged timing scaled by ``1/rate``.

    ``topics``: patterns of :func:`topic_matcher`; ``start_offset_s``: log time [s] skipped at
    the start; ``clock``: the timeline (:func:`rpbc_dist.analysis.clocks.timeline`).
    ``stop()`` is polled between messages (and while waiting); ``progress(line)`` is called
    about twice a second.  Playback starts ``settle_s`` after the publishers are declared.
    Each sample carries the JSON payload as logged (encoding ``application/json``) and, as
    attachment, the original log time in ns (ASCII decimal).

    Raises:
        FileNotFoundError: no input files.
        ValueError: ``rate`` is not a positive number.
        rpbc_dist.runtime.session.SessionOpenError: the router at ``connect`` is not reachable.
    """
    if rate <= 0 or not math.isfinite(rate):
        raise ValueError("rate must be a positive number")
    src = open_sources(inputs)
    tl = timeline(src.surveys, clock)
    stats = PlayStats()
    wanted = _choose(src, tl, topic_matcher(topics), stats)
    span = _time_range(src, tl, wanted)
    if span is None:
        return stats
    t_first = span[0] + int(start_offset_s * 1e9)
    session = open_session(client_config(connect), deadline_s=10.0)
    try:
        enc = zenoh.Encoding.APPLICATION_JSON
        pubs = {
            (i, c): session.declare_publisher(
                play_key(prefix, src.prefixes[i], src.surveys[i].channels[c].topic), encoding=enc
            )
            for i in range(len(src.surveys))
            for c in sorted(wanted[i] or ())
        }
        one = _Pass(
            src,
            tl,
            wanted,
            pubs,
            rate,
            t_first,
            max(0.0, (span[1] - t_first) * 1e-9),
            start_offset_s,
            progress,
            stop or (lambda: False),
        )
        time.sleep(settle_s)  # let the router propagate subscriber interest to the new publishers
        while True:
            if not one.run(stats):
                stats.interrupted = True
                return stats
            stats.loops += 1
            if not loop:
                break
        for p in pubs.values():
            try:
                p.undeclare()
            except Exception:  # pragma: no cover - closing session
                pass
    finally:
        close_session(session, timeout_s=3.0)
    return stats
