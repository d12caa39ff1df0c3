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

from rpbc_dist.agent_proc.core import AgentCore
from rpbc_dist.netem.channel import Channel
from rpbc_dist.runner.progress import Progress
from rpbc_dist.runner.summary import ChannelStats, build_summary, write_json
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
) -> SimResult:
    """Run ``scenario`` for ``duration_s`` (default: the scenario's) of virtual time."""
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
    wall0 = time.perf_counter()
    order = sorted(agents)
    for k in range(n_periods + 1):
        t = k * T_N
        # 1. close the previous period: one packet per directed channel, through netem
        for i in order:
            for j, pkt in agents[i].finish_period().items():
                st = stats[f"{i}-{j}"]
                st.sent += 1
                arrivals = channels[(i, j)].transmit(t)
                if not arrivals:
                    st.dropped += 1
                st.duplicated += max(0, len(arrivals) - 1)
                for ta in arrivals:
                    st.delays.append(ta - t)
                    heapq.heappush(heap, (ta, counter, i, j, pkt.seq, pkt.wave, t, pkt.prev_wave))
                    counter += 1
        # 2. deliver everything that has arrived by now
        while heap and heap[0][0] <= t + 1e-12:
            ta, _, i, j, seq, wave, ts, prev = heapq.heappop(heap)
            stats[f"{i}-{j}"].delivered += 1
            agents[j].receive(i, seq, wave, ts, ta, prev)
        # 3. network tick: zero-order hold of the newest wave
        for i in order:
            agents[i].consume(t)
        # 4. sample
        t_s[k] = t
        for i in order:
            ts_ = agents[i].task_state()
            zs[i][k] = ts_.z
            zds[i][k] = ts_.zdot
        for s, d in channels:
            sent = agents[s].edges[d].ledger.sent_j
            used = agents[d].edges[s].ledger.used_j
            margins[f"{s}-{d}"][k] = sent - used
        if on_tick is not None:
            on_tick(k, t, agents)
        if k == n_periods:
            break
        # 5. control ticks of period k
        for i in order:
            ag = agents[i]
            for _ in range(ag.M):
                ag.control_tick()
        if progress and k % 50 == 0:
            bar.update(t, f"t={t:.1f}/{duration:g} s")
    bar.update(duration, f"t={duration:g}/{duration:g} s")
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
            progress: bool = True) -> SimResult:
    out_dir.mkdir(parents=True, exist_ok=True)
    res = simulate(scenario, duration_s, progress=progress)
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
