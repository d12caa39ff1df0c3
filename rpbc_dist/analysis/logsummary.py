"""Recompute ``summary.json`` from a run folder's MCAP files alone.

Inputs (any subset may be missing; what is missing is reported, not skipped):
``agent-<id>.mcap`` (topics ``/agent/tick``, ``/net/tx``, ``/net/rx``, ``/loop/summary``) and
``netem.mcap`` (``/netem/out``, ``/netem/drop``, ``/netem/dup``).

Time base: the network period index k.  Every agent samples its state at its own network ticks,
so agents are aligned by k without assuming synchronised clocks.

Cross-process passivity audit (:mod:`rpbc_dist.runner.passivity`, docs/design.md §1.7), per
directed channel j→i and receiver tick k: margin(k) = E_sent_j(through seq h_i(k)) − E_used_i(k),
where h_i(k) is the highest sequence number receiver i had accepted by tick k and
E_sent_j(through h) is the sender's E_cum of packet h (from j's ``/net/tx`` log).  Every packet
whose energy i could have used has a sequence number ≤ h_i(k), so margin ≥ −β is exactly the
criterion E_used_i ≤ E_sent_j + β, evaluated causally, with no clock alignment.  The start-up
energy comes from j's ``/net/tx`` (``e_startup``), the port identity from each side's own
``/agent/tick`` ledger (``period``).
"""

from __future__ import annotations

import bisect
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rpbc_dist.logs.scan import read_metadata, read_records
from rpbc_dist.runner.passivity import ChannelAudit, PortAudit, passivity_section
from rpbc_dist.runner.summary import ChannelFigures, build_summary
from rpbc_dist.schemas import keys
from rpbc_dist.schemas.scenario import Scenario, ScenarioError, parse_scenario

AGENT_FILE = re.compile(r"^agent-(\d+)\.mcap$")


@dataclass
class AgentLog:
    """What the summary and the audit need from one agent's MCAP file."""

    id: int
    periods: list[int] = field(default_factory=list)
    z: list[list[float]] = field(default_factory=list)
    zdot: list[list[float]] = field(default_factory=list)
    #: per neighbour: (period, used, highest_seq)
    used: dict[int, list[tuple[int, float, int]]] = field(default_factory=dict)
    last_ledger: dict[int, dict] = field(default_factory=dict)
    #: per destination: sorted seqs, cumulative sent energy and start-up energy [J]
    tx_seq: dict[int, list[int]] = field(default_factory=dict)
    tx_e: dict[int, list[float]] = field(default_factory=dict)
    tx_startup: dict[int, list[float]] = field(default_factory=dict)
    #: per neighbour: the closed periods' energy flows (e_send, e_in, port, startup)
    ports: dict[int, list[tuple[float, float, float, bool, bool]]] = field(default_factory=dict)
    rx_count: dict[int, int] = field(default_factory=dict)
    loop: dict | None = None
    events: dict[str, int] = field(default_factory=dict)


def scenario_from_run(run_dir: Path) -> Scenario:
    """The scenario recorded in the run's MCAP metadata (first file that has it)."""
    import json

    for f in sorted(run_dir.glob("*.mcap")):
        try:
            meta = read_metadata(f)
        except Exception:
            continue
        if "scenario" in meta and "json" in meta["scenario"]:
            return parse_scenario(json.loads(meta["scenario"]["json"]))
    raise FileNotFoundError(f"{run_dir}: no MCAP file with scenario metadata")


def read_agent_log(path: Path, agent_id: int) -> AgentLog:
    """Read the ticks, ledgers, sent packets and loop summary of agent ``agent_id``'s file."""
    a = AgentLog(agent_id)
    for topic, _lt, _pt, _seq, obj in read_records(
        path, topics={"/agent/tick", "/net/tx", "/net/rx", "/loop/summary"}
    ):
        if topic == "/agent/tick":
            a.periods.append(int(obj["period"]))
            a.z.append(obj["z"])
            a.zdot.append(obj["zdot"])
            for js, led in obj["ledger"].items():
                j = int(js)
                a.used.setdefault(j, []).append(
                    (int(obj["period"]), float(led["used"]), int(led["highest_seq"]))
                )
                a.last_ledger[j] = led
                pr = led.get("period")
                if pr is not None:
                    a.ports.setdefault(j, []).append(
                        (
                            pr["e_send"],
                            pr["e_in"],
                            pr["port"],
                            bool(pr["startup"]),
                            bool(pr.get("partial", False)),
                        )
                    )
            a.events = obj.get("events", a.events)
        elif topic == "/net/tx":
            j = int(obj["dst"])
            a.tx_seq.setdefault(j, []).append(int(obj["seq"]))
            a.tx_e.setdefault(j, []).append(float(obj["e_cum"]))
            a.tx_startup.setdefault(j, []).append(float(obj.get("e_startup", 0.0)))
        elif topic == "/net/rx":
            s = int(obj["src"])
            a.rx_count[s] = a.rx_count.get(s, 0) + 1
        elif topic == "/loop/summary":
            a.loop = obj
    return a


@dataclass
class NetemLog:
    """Realised delays [s], scheduling errors [s], drops and duplicates per channel."""

    delays: dict[str, list[float]] = field(default_factory=dict)
    errors: list[float] = field(default_factory=list)
    dropped: dict[str, int] = field(default_factory=dict)
    duplicated: dict[str, int] = field(default_factory=dict)
    received: dict[str, int] = field(default_factory=dict)


def read_netem_log(path: Path) -> NetemLog:
    """Read the netem's ``/netem/out``, ``/netem/drop`` and ``/netem/dup`` records."""
    n = NetemLog()
    for topic, _lt, _pt, _seq, obj in read_records(
        path, topics={"/netem/out", "/netem/drop", "/netem/dup"}
    ):
        if "src" not in obj or "dst" not in obj:
            continue
        ch = f"{obj['src']}-{obj['dst']}"
        if topic == "/netem/out":
            n.delays.setdefault(ch, []).append(float(obj["delay_s"]))
            if obj.get("error_s") is not None:
                n.errors.append(float(obj["error_s"]))
        elif topic == "/netem/drop":
            n.dropped[ch] = n.dropped.get(ch, 0) + 1
        elif topic == "/netem/dup":
            n.duplicated[ch] = n.duplicated.get(ch, 0) + 1
    return n


def _audit_channel(
    key: str, snd: AgentLog | None, rcv: AgentLog | None, s_: int, d_: int, problems: list[str]
) -> ChannelAudit | None:
    """The causal audit of channel s_ → d_ from the sender's /net/tx and the receiver's
    ledger (None when a log is missing; the problem is reported)."""
    if rcv is None:
        if snd is not None and snd.tx_seq.get(d_):
            problems.append(
                f"channel {key}: {len(snd.tx_seq[d_])} packets sent but no log of receiver {d_}"
            )
        return None
    if snd is None:
        if any(h >= 1 for _, _, h in rcv.used.get(s_, [])):
            problems.append(
                f"channel {key}: receiver {d_} accepted packets but there is no log of sender {s_}"
            )
        return None
    seqs, cum = snd.tx_seq.get(d_, []), snd.tx_e.get(d_, [])
    startup = snd.tx_startup.get(d_, [])
    last_logged = seqs[-1] if seqs else 0
    audit = ChannelAudit(startup_j=startup[-1] if startup else 0.0)
    unlogged = 0
    for _k, used, h in rcv.used.get(s_, []):
        if h > last_logged:
            # the sender's log ends before packets the receiver had: a torn log (killed
            # sender) — missing data, reported below, not a violation
            unlogged += 1
            continue
        pos = bisect.bisect_right(seqs, h)
        audit.tick(used, cum[pos - 1] if pos else 0.0, startup[pos - 1] if pos else 0.0)
    if unlogged:
        problems.append(
            f"channel {key}: {unlogged} receiver ticks saw packets beyond the sender's "
            f"log (last logged seq {last_logged}); those ticks are not audited"
        )
    return audit


def _audit(
    scenario: Scenario, logs: dict[int, AgentLog], problems: list[str]
) -> tuple[dict[str, ChannelAudit], dict[str, PortAudit]]:
    channels: dict[str, ChannelAudit] = {}
    ports: dict[str, PortAudit] = {}
    for s_, d_ in scenario.directed_channels():
        key = f"{s_}-{d_}"
        a = _audit_channel(key, logs.get(s_), logs.get(d_), s_, d_, problems)
        if a is not None:
            channels[key] = a
        if s_ in logs:
            port = PortAudit()
            for rec in logs[s_].ports.get(d_, []):
                port.period(*rec)
            ports[f"{s_}:{d_}"] = port
    return channels, ports


def _network_figures(
    scenario: Scenario, logs: dict[int, AgentLog], netem: NetemLog | None
) -> dict[str, ChannelFigures]:
    stats: dict[str, ChannelFigures] = {}
    for s_, d_ in scenario.directed_channels():
        key = f"{s_}-{d_}"
        st = ChannelFigures()
        if s_ in logs:
            st.sent = len(logs[s_].tx_seq.get(d_, []))
            st.startup_j = float(logs[s_].last_ledger.get(d_, {}).get("startup", 0.0))
        if d_ in logs:
            st.delivered = logs[d_].rx_count.get(s_, 0)
            led = logs[d_].last_ledger.get(s_, {})
            st.late = int(led.get("late", 0))
            st.reconstructed = int(led.get("lost", 0)) + int(led.get("gaps", 0))
        if netem is not None:
            st.dropped = netem.dropped.get(key, 0)
            st.duplicated = netem.duplicated.get(key, 0)
            st.delays = netem.delays.get(key, [])
        else:
            st.dropped = max(0, st.sent - st.delivered)
        stats[key] = st
    return stats


def _loop_figures(logs: dict[int, AgentLog], present: list[int]) -> dict:
    loop = {}
    for i in present:
        lp = logs[i].loop or {}
        loop[str(i)] = {
            "lateness_p50_us": lp.get("lateness_p50_us"),
            "lateness_p99_us": lp.get("lateness_p99_us"),
            "misses": lp.get("misses"),
            "miss_fraction": lp.get("miss_fraction"),
            "packets_rejected": lp.get("packets_rejected"),
        }
    return loop


def _present_subset(scenario: Scenario, present: list[int]) -> Scenario:
    """The scenario restricted to the agents that have logs (edges to missing ones drop)."""
    if len(present) == len(scenario.agents):
        return scenario
    data = scenario.model_dump(by_alias=True)
    data["agents"] = [a for a in data["agents"] if a["id"] in present]
    data["graph"] = {
        **data["graph"],
        "topology": "explicit",
        "edges": [list(e) for e in scenario.edges() if e[0] in present and e[1] in present],
    }
    try:
        return parse_scenario(data)
    except ScenarioError:
        return scenario


def _read_logs(
    run_dir: Path, scenario: Scenario, problems: list[str]
) -> tuple[dict[int, AgentLog], NetemLog | None]:
    logs: dict[int, AgentLog] = {}
    for a in scenario.agents:
        f = run_dir / keys.agent_file(a.id)
        if f.exists():
            logs[a.id] = read_agent_log(f, a.id)
        else:
            problems.append(f"agent {a.id}: no log {f.name}")
    netem = None
    if scenario.network.emulate:
        nf = run_dir / "netem.mcap"
        if nf.exists():
            netem = read_netem_log(nf)
        else:
            problems.append("netem: no log netem.mcap")
    return logs, netem


def summary_from_logs(
    run_dir: Path, scenario: Scenario | None = None, extra: dict | None = None
) -> tuple[dict, dict]:
    """(summary, audit) from the MCAP files of ``run_dir``.

    ``audit`` holds the per-channel passivity margins [J] (``margins``), the channel and port
    audits, the netem's scheduling errors and the list of problems (missing files, channels
    with packets sent but no receiver log, ...).
    """
    run_dir = Path(run_dir)
    scenario = scenario or scenario_from_run(run_dir)
    problems: list[str] = []
    logs, netem = _read_logs(run_dir, scenario, problems)
    present = [i for i in scenario.ids if i in logs and logs[i].periods]
    if not present:
        raise FileNotFoundError(f"{run_dir}: no agent log with state records")
    # common period range of the agents present
    n = min(len(logs[i].periods) for i in present)
    incomplete = [i for i in scenario.ids if i not in present]
    T_N = 1.0 / scenario.network.rate_hz
    t = np.array(logs[present[0]].periods[:n], dtype=float) * T_N
    z = {i: np.asarray(logs[i].z[:n], dtype=float) for i in present}
    zdot = {i: np.asarray(logs[i].zdot[:n], dtype=float) for i in present}
    axes = {i: scenario.agent(i).axes for i in present}
    channels, ports = _audit(scenario, logs, problems)
    passivity = passivity_section(scenario.cmm.credit_j, channels, ports)
    ex = {"runner": "run", "loop": _loop_figures(logs, present), "agents_missing": incomplete}
    ex.update(extra or {})
    summary = build_summary(
        _present_subset(scenario, present),
        t,
        z,
        zdot,
        axes,
        passivity,
        _network_figures(scenario, logs, netem),
        events={i: logs[i].events for i in present},
        extra=ex,
    )
    audit = {
        "margins": {k: np.asarray(a.margins, dtype=float) for k, a in channels.items()},
        "channels": channels,
        "ports": ports,
        "problems": problems,
        "netem_error_s": netem.errors if netem else [],
    }
    return summary, audit
