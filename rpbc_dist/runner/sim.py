"""In-process runner: every agent in one process, in virtual time, deterministic.

Uses exactly the core objects of the distributed runtime (:class:`AgentCore`, the CMM and the
netem channel models); only the transport differs: a priority queue of arrival times.
"""

from __future__ import annotations

import heapq
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rpbc_dist.agent_proc.core import AgentCore, wave_packet
from rpbc_dist.logs.agent_layout import AgentLogger, scenario_metadata
from rpbc_dist.logs.writer import McapLog
from rpbc_dist.netem.channel import Channel
from rpbc_dist.runner.progress import Progress
from rpbc_dist.runner.summary import ChannelStats, build_summary, write_json
from rpbc_dist.schemas.packet import encode, run_tag
from rpbc_dist.schemas.scenario import Scenario, scenario_dir


@dataclass
class SimResult:
    summary: dict
    t: np.ndarray
    z: dict[int, np.ndarray]
    zdot: dict[int, np.ndarray]
    margins: dict[str, np.ndarray]
    wall_s: float
    agents: dict[int, AgentCore] = field(repr=False, default_factory=dict)


def simulate(
    scenario: Scenario,
    duration_s: float | None = None,
    progress: bool = False,
    on_tick=None,
    mcap_dir: Path | None = None,
) -> SimResult:
    """Run ``scenario`` for ``duration_s`` (default: the scenario's) of virtual time.

    With ``mcap_dir`` every agent writes ``agent-<id>.mcap`` and the channels ``netem.mcap``,
    with the topics of the distributed runtime (virtual time as log time).  Times handed to
    the CMM are integer nanoseconds converted to seconds, as in the agent process and in
    replay, so that a replay of a sim run is bit-exact.
    """
    duration = scenario.duration_s if duration_s is None else duration_s
    T_N = 1.0 / scenario.network.rate_hz
    n_periods = int(round(duration / T_N))
    agents = {a.id: AgentCore(scenario, a.id) for a in scenario.agents}
    axes = {i: ag.axes for i, ag in agents.items()}
    base = scenario_dir(scenario)
    channels = {
        (s, d): Channel(scenario.channel_model(s, d), scenario.seed, s, d, base_dir=base)
        for s, d in scenario.directed_channels()
    }
    stats = {f"{s}-{d}": ChannelStats() for s, d in channels}
    heap: list[tuple] = []
    counter = 0
    t_s = np.empty(n_periods + 1)
    zs = {i: np.empty((n_periods + 1, len(axes[i]))) for i in agents}
    zds = {i: np.empty((n_periods + 1, len(axes[i]))) for i in agents}
    margins = {k: np.empty(n_periods + 1) for k in stats}
    bar = Progress(duration, label=f"sim {scenario.name}", enabled=progress)
    run_id = f"sim-{scenario.name}"
    tag = run_tag(run_id)
    logs: list[McapLog] = []
    alogs: dict[int, AgentLogger] = {}
    nlog = None
    if mcap_dir is not None:
        for i, ag in agents.items():
            lg = McapLog(Path(mcap_dir) / f"agent-{i}.mcap",
                         metadata=scenario_metadata(scenario, run_id, f"agent-{i}",
                                                    {"agent_id": str(i), "runner": "sim"}))
            logs.append(lg)
            alogs[i] = AgentLogger(lg, ag)
        nlog = McapLog(Path(mcap_dir) / "netem.mcap",
                       metadata=scenario_metadata(scenario, run_id, "netem", {"runner": "sim"}))
        logs.append(nlog)
    wall0 = time.perf_counter()
    order = sorted(agents)
    n_pkt = 0
    # cumulative energy sent per channel, by sequence number (seq n at index n − 1)
    cum_sent: dict[tuple[int, int], list[float]] = {c: [] for c in channels}
    for k in range(n_periods + 1):
        t = k * T_N
        t_ns = int(round(t * 1e9))
        # 1. close the previous period: one packet per directed channel, through netem
        for i in order:
            for j, pkt in agents[i].finish_period().items():
                wp = wave_packet(tag, i, j, t_ns, pkt) if nlog is not None else None
                raw = encode(wp) if wp is not None else b""
                st = stats[f"{i}-{j}"]
                st.sent += 1
                n_pkt += 1
                cum_sent[(i, j)].append(agents[i].edges[j].ledger.sent_j)
                arrivals = channels[(i, j)].transmit(t)
                if nlog is not None:
                    alogs[i].tx(t_ns, j, wp, raw, k)
                    nlog.log("/netem/in", {"data": raw, "len": len(raw), "src": i, "dst": j,
                                           "n": n_pkt, "t_in": t}, t_ns)
                    if not arrivals:
                        nlog.log("/netem/drop", {"src": i, "dst": j, "n": n_pkt, "t_in": t,
                                                 "reason": "loss"}, t_ns)
                    elif len(arrivals) > 1:
                        nlog.log("/netem/dup", {"src": i, "dst": j, "n": n_pkt, "t_in": t,
                                                "scheduled_s": arrivals[1]}, t_ns)
                if not arrivals:
                    st.dropped += 1
                st.duplicated += max(0, len(arrivals) - 1)
                for c, ta in enumerate(arrivals):
                    heapq.heappush(heap, (ta, counter, i, j, pkt, wp, raw, n_pkt, c, t_ns))
                    counter += 1
        # 2. deliver everything that has arrived by now
        drained: dict[int, list] = {i: [] for i in order}
        while heap and heap[0][0] <= t + 1e-12:
            ta, _, i, j, pkt, wp, raw, n, c, ts_ns = heapq.heappop(heap)
            st = stats[f"{i}-{j}"]
            st.delivered += 1
            delay = ta - ts_ns * 1e-9
            st.delays.append(delay)
            t_recv_ns = int(round(ta * 1e9))
            # the same values the agent process hands over (receive_packet): seconds from ns
            status = agents[j].receive(i, pkt.seq, pkt.wave, ts_ns * 1e-9, t_recv_ns * 1e-9,
                                       pkt.prev_wave)
            drained[j].append({"src": i, "seq": pkt.seq})
            if nlog is not None:
                nlog.log("/netem/out", {"src": i, "dst": j, "n": n, "copy": c,
                                        "t_in": ts_ns * 1e-9, "scheduled_s": ta,
                                        "actual_s": ta, "delay_s": delay,
                                        "error_s": 0.0}, t_recv_ns)
                alogs[j].rx(t_recv_ns, wp, raw, k, status)
        # 3. network tick: zero-order hold of the newest wave
        for i in order:
            consumed = agents[i].consume(t_ns * 1e-9)
            if nlog is not None:
                alogs[i].tick(t_ns, k, t_ns, consumed, drained[i])
        # 4. sample
        t_s[k] = t
        for i in order:
            ts_ = agents[i].task_state()
            zs[i][k] = ts_.z
            zds[i][k] = ts_.zdot
        # passivity margin, causal form (as the cross-process audit): energy the sender had sent
        # up to the newest packet the receiver has seen, minus the energy the receiver used
        for s_, d in channels:
            rx = agents[d].edges[s_]
            h = rx.highest_seq
            sent = cum_sent[(s_, d)][h - 1] if h >= 1 else 0.0
            margins[f"{s_}-{d}"][k] = sent - rx.ledger.used_j
        if on_tick is not None:
            on_tick(k, t, agents)
        if k == n_periods:
            break
        # 5. control ticks of period k
        for i in order:
            ag = agents[i]
            al = alogs.get(i)
            if al is None:
                tick = ag.control_tick
                for _ in range(ag.M):
                    tick()
                continue
            for _ in range(ag.M):
                n = ag.tick
                rec = ag.control_tick()
                al.state(int(round(n * ag.dt * 1e9)), n, rec)
        if progress and k % 50 == 0:
            bar.update(t, f"t={t:.1f}/{duration:g} s")
    bar.update(duration, f"t={duration:g}/{duration:g} s")
    for al in alogs.values():
        al.flush_states()
    for lg in logs:
        lg.close()
    wall = time.perf_counter() - wall0
    for (s, d), _ in channels.items():
        lg = agents[d].edges[s].ledger
        stats[f"{s}-{d}"].stale = lg.stale
        stats[f"{s}-{d}"].reconstructed = lg.reconstructed
    summary = build_summary(
        scenario,
        t_s,
        zs,
        zds,
        axes,
        margins,
        stats,
        events={i: ag.events() for i, ag in agents.items()},
        extra={"runner": "sim"},
    )
    return SimResult(summary, t_s, zs, zds, margins, wall, agents)


def run_sim(scenario: Scenario, out_dir: Path, duration_s: float | None = None,
            progress: bool = True, mcap: bool = True) -> SimResult:
    out_dir.mkdir(parents=True, exist_ok=True)
    res = simulate(scenario, duration_s, progress=progress,
                   mcap_dir=out_dir if mcap else None)
    write_json(out_dir / "summary.json", res.summary)
    sim_s = res.summary["duration_s"]
    write_json(
        out_dir / "timing.json",
        {"wall_s": res.wall_s, "sim_s": sim_s, "speed_x_realtime": sim_s / max(res.wall_s, 1e-9)},
    )
    np.savez_compressed(
        out_dir / "trajectory.npz",
        t=res.t,
        **{f"z_{i}": v for i, v in res.z.items()},
        **{f"zdot_{i}": v for i, v in res.zdot.items()},
        **{f"margin_{k}": v for k, v in res.margins.items()},
    )
    return res
