"""The agent process: one agent's plant, controller and CMM in wall-clock time over Zenoh.

``rpbc-dist agent SCENARIO --id N --connect ENDPOINT --run RUN_ID [-o DIR]``
(:func:`run_agent_process`).

A thin shell around :class:`rpbc_dist.agent_proc.core.AgentCore` (the same object the
in-process runner uses):

* Zenoh callback thread: validate every received packet (:func:`rpbc_dist.schemas.packet.decode`);
  an invalid one is counted by reason, logged and dropped; a valid one is queued.
* Control loop (main thread, absolute deadlines t_n = t_0 + n Δt): at every network tick it
  publishes one packet per edge, drains the queue into the CMM and takes the newest wave; every
  tick it runs the control law.  Lateness (start − deadline) is recorded per tick; a *miss* is a
  tick whose work ended after the next deadline.
* MCAP (``DIR/agent-N.mcap``) written by a background thread: every packet sent and received
  (raw bytes), what each network tick consumed, the state of every control tick, the energy
  ledger, loop timing and events.

Clocks: the run clock is this process's monotonic clock since the start command (plus an
optional fixed offset, for tests); packets carry it as the send time.  Nothing assumes that
clocks of different processes agree.
"""

from __future__ import annotations

import gc
import json
import os
import signal
import sys
import threading
import time
from collections import deque
from pathlib import Path

import numpy as np
import zenoh

from rpbc_dist.agent_proc.core import MAX_WAVE, AgentCore
from rpbc_dist.logs.agent_layout import AgentLogger, edge_record, scenario_metadata
from rpbc_dist.logs.writer import McapLog
from rpbc_dist.runtime.session import client_config, close_session, open_session
from rpbc_dist.schemas import keys
from rpbc_dist.schemas.packet import REASONS, PacketError, RejectCounter, decode, encode, run_tag
from rpbc_dist.schemas.scenario import Scenario

#: GIL switch interval [s]: the control thread must get the GIL back promptly after sleeping
#: while the MCAP writer and Zenoh callback threads run (Python's default is 5 ms).
SWITCH_INTERVAL_S = 2e-4
STATUS_EVERY_S = 0.5
TELEMETRY_EVERY = 2
"""Network ticks per telemetry message (50 Hz at the paper's 100 Hz network rate)."""


def proc_name(agent_id: int) -> str:
    """Process name of agent ``agent_id`` (:func:`rpbc_dist.schemas.keys.agent_name`)."""
    return f"agent-{agent_id}"


class AgentProcess:
    """One agent in wall-clock time over Zenoh: the :class:`AgentCore` plus its I/O shell."""

    def __init__(
        self,
        scenario: Scenario,
        agent_id: int,
        connect: str,
        run: str,
        out_dir: Path,
        clock_offset_s: float = 0.0,
        duration_s: float | None = None,
        log_states: bool = True,
        rt_priority: int = 0,
        clock_rate_ppm: float = 0.0,
    ) -> None:
        self.s = scenario
        self.rt_priority = rt_priority
        self.id = agent_id
        self.run = keys.check_run_id(run)
        self.name = proc_name(agent_id)
        self.tag = run_tag(run)
        self.core = AgentCore(scenario, agent_id, run_tag=self.tag)
        self.duration = scenario.duration_s if duration_s is None else duration_s
        self.offset_ns = int(round(clock_offset_s * 1e9))
        self.rate = float(clock_rate_ppm) * 1e-6
        self.period_s = self.core.period_s
        self.dims = {j: e.dim for j, e in self.core.edges.items()}
        self.inbox: deque = deque()
        self.rejects = RejectCounter()
        self.stop_event = threading.Event()
        self.start_event = threading.Event()
        self.t0_ns = 0
        self.log_states = log_states
        self.log = McapLog(
            out_dir / f"{self.name}.mcap",
            metadata=scenario_metadata(
                scenario,
                run,
                self.name,
                {
                    "agent_id": str(agent_id),
                    "clock_offset_s": str(clock_offset_s),
                    "clock_rate_ppm": str(clock_rate_ppm),
                },
            ),
        )
        self.alog = AgentLogger(self.log, self.core, states=log_states)
        self.lateness_ns: list[int] = []
        self.misses = 0
        self.status: dict = {"state": "starting"}
        self.session = open_session(client_config(connect), deadline_s=30.0)
        self._declare()

    # ------------------------------------------------------------------ clock
    def now_ns(self) -> int:
        """Run clock [ns]: local monotonic time since the start, running ``clock_rate_ppm``
        fast (tests: emulate a host whose oscillator differs), plus the configured offset."""
        e = time.monotonic_ns() - self.t0_ns
        if self.rate:
            e += int(e * self.rate)
        return e + self.offset_ns

    # ------------------------------------------------------------------ zenoh
    def _declare(self) -> None:
        z = self.session
        emulate = self.s.network.emulate
        self.pubs = {
            j: z.declare_publisher(
                keys.out_key(self.run, self.id, j) if emulate else keys.in_key(self.run, j, self.id)
            )
            for j in self.core.edges
        }
        self.sub = z.declare_subscriber(keys.in_wildcard(self.run, self.id), self._on_packet)
        self.ctrl = z.declare_subscriber(keys.control_key(self.run), self._on_control)
        self.queryable = z.declare_queryable(keys.status_key(self.run, self.name), self._on_query)
        self.token = z.liveliness().declare_token(keys.alive_key(self.run, self.name))
        # live telemetry: best effort, never blocks the loop (dropped under congestion)
        self.telemetry = z.declare_publisher(
            keys.telemetry_key(self.run, self.name),
            congestion_control=zenoh.CongestionControl.DROP,
            priority=zenoh.Priority.BACKGROUND,
        )

    def _on_packet(self, sample) -> None:
        t_recv = self.now_ns()
        try:
            raw = sample.payload.to_bytes()
        except Exception:  # pragma: no cover - zenoh always gives bytes
            raw = b""
        parsed = keys.parse_in_key(str(sample.key_expr))
        try:
            if parsed is None or parsed[0] != self.run or parsed[1] != self.id:
                raise PacketError("key", f"unexpected key {sample.key_expr}")
            src = parsed[2]
            if src not in self.dims:
                raise PacketError("src", f"agent {src} is not a neighbour of {self.id}")
            pkt = decode(
                raw,
                run_tag=self.tag,
                src=src,
                dst=self.id,
                dim=self.dims[src],
                max_abs=MAX_WAVE,
                period_s=self.period_s,
            )
        except PacketError as err:
            self.rejects.add(err)
            self.log.log_bytes(
                "/net/rejected",
                raw,
                t_recv,
                fields={
                    "key": str(sample.key_expr),
                    "reason": err.reason,
                    "detail": err.detail[:200],
                },
            )
            return
        self.rejects.accept()
        self.inbox.append((t_recv, pkt, raw))

    def _on_control(self, sample) -> None:
        try:
            msg = json.loads(sample.payload.to_bytes())
            cmd = msg.get("cmd")
        except Exception:
            return
        if cmd == "start":
            self.start_event.set()
        elif cmd == "stop":
            self.stop_event.set()
            self.start_event.set()

    def _on_query(self, query) -> None:
        try:
            # reply on our own key: replies on the query's wildcard would be consolidated
            query.reply(keys.status_key(self.run, self.name), json.dumps(self.status))
        except Exception:  # pragma: no cover - a vanished querier
            pass

    # ------------------------------------------------------------------ loop
    def _realtime(self) -> str:
        """Put the control thread (only) in SCHED_FIFO if allowed; returns what happened.

        The loop sleeps most of each period, so a real-time class costs the rest of the machine
        little but lets the 1 kHz loop run as soon as its deadline comes, even when the cores
        are busy.  Threads created earlier (MCAP writer, Zenoh) keep the normal class.
        """
        if self.rt_priority <= 0 or not hasattr(os, "sched_setscheduler"):
            return "off"
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.rt_priority))
        except (PermissionError, OSError) as err:
            return f"normal (SCHED_FIFO refused: {err.strerror})"
        # The process's other threads (MCAP writer, Zenoh) one level lower: a thread holding
        # the GIL must not be preempted by ordinary processes while the loop waits for it
        # (priority inversion).  They all block between bursts of work.
        me = threading.get_native_id()
        others = 0
        for tid in os.listdir("/proc/self/task") if os.path.isdir("/proc/self/task") else []:
            if int(tid) == me:
                continue
            try:
                os.sched_setscheduler(
                    int(tid), os.SCHED_FIFO, os.sched_param(max(1, self.rt_priority - 1))
                )
                others += 1
            except (PermissionError, OSError, ValueError):
                pass
        return f"SCHED_FIFO {self.rt_priority} (+{others} threads at {self.rt_priority - 1})"

    def run_loop(self, start_timeout_s: float = 120.0) -> int:
        """Wait for the start command, then run the control loop to the end of the run; returns 0
        (finished or stopped) or 1 (no start command)."""
        self.status = {"state": "waiting", "id": self.id}
        # every record of an agent file is on its run clock (0 until the start command)
        self.log.log("/events", {"event": "ready"}, 0)
        if not self.start_event.wait(start_timeout_s):
            self.log.log("/events", {"event": "no_start"}, 0)
            return 1
        if self.stop_event.is_set():
            return 0
        sched = self._realtime()
        # move everything allocated at start-up out of the collector's view: collections
        # during the run then only walk the few objects the loop creates
        gc.collect()
        gc.freeze()
        self.t0_ns = time.monotonic_ns()
        core = self.core
        dt_ns = int(round(core.dt * 1e9))
        n_total = int(round(self.duration / core.dt))
        M = core.M
        self.log.log(
            "/events",
            {
                "event": "started",
                "t0_monotonic_ns": self.t0_ns,
                "t0_unix_ns": time.time_ns(),
                "scheduling": sched,
            },
            self.now_ns(),
        )
        last_status = 0.0
        n = 0
        while n <= n_total and not self.stop_event.is_set():
            deadline = n * dt_ns
            now = self.now_ns() - self.offset_ns
            if deadline > now:
                time.sleep((deadline - now) * 1e-9)
                now = self.now_ns() - self.offset_ns
            late = now - deadline
            self.lateness_ns.append(late)
            t_run = self.now_ns()
            if n % M == 0:
                self._network_tick(t_run)
            if n == n_total:
                break
            rec = core.control_tick()
            self.alog.state(t_run, n, rec)
            n += 1
            end = self.now_ns() - self.offset_ns
            if end > deadline + dt_ns:
                self.misses += 1
            if t_run * 1e-9 - last_status > STATUS_EVERY_S:
                last_status = t_run * 1e-9
                self._update_status(n, t_run)
        self._update_status(n, self.now_ns(), state="finished")
        return 0

    def _network_tick(self, t_run_ns: int) -> None:
        """Send the closed period's packets, hand the received ones to the CMM, take the due
        slot (the same sequence as the in-process runner and replay)."""
        core, alog = self.core, self.alog
        k = core.period
        for j, pkt in core.finish_period(t_run_ns).items():
            raw = encode(pkt)
            self.pubs[j].put(raw)
            alog.tx(t_run_ns, j, pkt, raw, k)
        drained = []
        while self.inbox:
            t_recv, pkt, raw = self.inbox.popleft()
            status = core.receive(pkt.src, pkt, t_recv)
            if status in REASONS:  # failed the channel-history checks
                self.rejects.add(status)
            drained.append({"src": pkt.src, "seq": pkt.seq})
            alog.rx(t_recv, pkt, raw, k, status)
        consumed = core.consume(t_run_ns)
        lat = self.lateness_ns[-1] if self.lateness_ns else 0
        alog.tick(
            t_run_ns,
            k,
            t_run_ns,
            consumed,
            drained,
            loop={"lateness_us": lat / 1e3, "misses": self.misses},
        )
        if k % TELEMETRY_EVERY == 0:
            self._publish_telemetry(t_run_ns, k, lat)

    def _publish_telemetry(self, t_run_ns: int, k: int, lateness_ns: int) -> None:
        """One live-telemetry message (JSON, :data:`rpbc_dist.schemas.topics.TELEMETRY_SCHEMA`):
        run time [s], period, z [m], ż [m/s], the plant's q (joint angles of an arm, pose of
        a diff drive), each edge's energies [J] and playout counters, loop timing."""
        core = self.core
        ts = core.task_state()
        msg = {
            "proc": self.name,
            "t": t_run_ns * 1e-9,
            "period": k,
            "axes": list(core.axes),
            "z": ts.z.tolist(),
            "zdot": ts.zdot.tolist(),
            "q": core.plant.true_state().q.tolist(),
            "edges": {str(j): edge_record(e) for j, e in core.edges.items()},
            "lateness_us": lateness_ns / 1e3,
            "misses": self.misses,
        }
        try:
            self.telemetry.put(json.dumps(msg))
        except Exception:  # pragma: no cover - a closing session
            pass

    def _update_status(self, n: int, t_run_ns: int, state: str = "running") -> None:
        lat = np.asarray(self.lateness_ns[-2000:], dtype=float)
        ts = self.core.task_state()
        self.status = {
            "state": state,
            "id": self.id,
            "t": t_run_ns * 1e-9,
            "ticks": n,
            "rate_hz": n / max(t_run_ns * 1e-9, 1e-9) if state == "running" else None,
            "misses": self.misses,
            "lateness_p99_us": float(np.percentile(lat, 99)) / 1e3 if lat.size else None,
            "z": ts.z.tolist(),
            "edges_active": sum(1 for e in self.core.edges.values() if e.started),
            "packets_rejected": self.rejects.snapshot(),
            "events": self.core.events(),
        }

    # ------------------------------------------------------------------ shutdown
    def finish(self) -> bool:
        """Log the loop summary, close the log and the session; False if closing timed out."""
        lat = np.asarray(self.lateness_ns, dtype=float)
        ticks = len(self.lateness_ns)
        summary = {
            "event": "finished",
            "ticks": ticks,
            "misses": self.misses,
            "miss_fraction": self.misses / ticks if ticks else 0.0,
            "lateness_p50_us": float(np.percentile(lat, 50)) / 1e3 if ticks else None,
            "lateness_p99_us": float(np.percentile(lat, 99)) / 1e3 if ticks else None,
            "lateness_max_us": float(lat.max()) / 1e3 if ticks else None,
            "packets_rejected": self.rejects.snapshot(),
            "ledger": {str(j): e.ledger.as_dict() for j, e in self.core.edges.items()},
            "events": self.core.events(),
        }
        self.alog.flush_states()
        self.log.log("/loop/summary", summary, self.now_ns() if self.t0_ns else 0)
        for obj in (self.token,):
            try:
                obj.undeclare()
            except Exception:
                pass
        self.log.close()
        return close_session(self.session, timeout_s=2.0)


def run_agent_process(
    scenario: Scenario,
    agent_id: int,
    connect: str,
    run: str,
    out_dir: Path,
    *,
    clock_offset_s: float = 0.0,
    duration_s: float | None = None,
    log_states: bool = True,
    rt_priority: int = 0,
    start_timeout_s: float = 120.0,
    clock_rate_ppm: float = 0.0,
) -> int:
    """The agent process (``rpbc-dist agent``): wait for the start command, run, finish the log.

    SIGTERM / SIGINT stop the loop; prints ``agent-N ready run=RUN`` once the Zenoh entities are
    declared.  Returns 0 (finished or stopped) or 1 (no start command within
    ``start_timeout_s``); if the session close timed out the process leaves with ``os._exit``.
    """
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    proc = AgentProcess(
        scenario,
        agent_id,
        connect,
        run,
        out_dir,
        clock_offset_s=clock_offset_s,
        duration_s=duration_s,
        log_states=log_states,
        rt_priority=rt_priority,
        clock_rate_ppm=clock_rate_ppm,
    )

    def _stop(signum, frame):  # noqa: ARG001
        proc.stop_event.set()
        proc.start_event.set()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    print(f"{proc.name} ready run={run}", flush=True)
    rc = 1
    try:
        rc = proc.run_loop(start_timeout_s=start_timeout_s)
    finally:
        clean = proc.finish()
    if not clean:
        os._exit(rc)
    return rc
