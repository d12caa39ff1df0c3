"""Host plan (scenario ``hosts:``) and the per-host launcher, on one machine (no root needed)."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from rpbc_dist.runtime.multihost import HostLauncher, launcher_name
from rpbc_dist.runtime.session import free_tcp_port
from rpbc_dist.schemas.hosts import HostPlan, endpoint_host
from rpbc_dist.schemas.scenario import ScenarioError, load_scenario, parse_scenario

ROOT = Path(__file__).resolve().parents[1]
PAPER_HOSTS = ROOT / "deploy" / "scenarios" / "paper_hosts.yaml"

RING3 = {
    "name": "ring3",
    "seed": 2,
    "duration_s": 3.0,
    "network": {"rate_hz": 100, "default": {"delay": {"kind": "constant", "value_s": 0.05}}},
    "graph": {"topology": "ring", "K": 1.5, "b": 1.0},
    "agents": [
        {"id": i, "kind": "point_mass", "control_rate_hz": 100, "eta": 1.0, "gamma": 1.0,
         "z0": z0} for i, z0 in enumerate(([0.1, 0.0], [-0.1, 0.05], [0.0, -0.1]))
    ],
}


def _doc(hosts: dict | None) -> dict:
    d = json.loads(json.dumps(RING3))
    if hosts is not None:
        d["hosts"] = hosts
    return d


PLAN = {
    "router": {"host": "hub", "endpoint": "tcp/10.77.0.1:7447", "listen": "tcp/0.0.0.0:7447"},
    "netem": "hub",
    "agent-0": "panda-pc",
    "agent-1": {"host": "robots-pc"},
    "agent-2": {"host": "robots-pc", "endpoint": "tcp/192.168.5.1:7447"},
}


def test_plan_queries() -> None:
    s = parse_scenario(_doc(PLAN))
    p = s.hosts
    assert isinstance(p, HostPlan)
    assert p.router_host == "hub" and p.router_listen == "tcp/0.0.0.0:7447"
    assert p.hosts() == ["hub", "panda-pc", "robots-pc"]
    assert p.processes_on("hub") == ["router", "netem"]
    assert p.processes_on("robots-pc") == ["agent-1", "agent-2"]
    assert p.host_of("agent-0") == "panda-pc"
    assert p.endpoint_for("agent-1") == "tcp/10.77.0.1:7447"
    assert p.endpoint_for("agent-2") == "tcp/192.168.5.1:7447"
    assert p.endpoints() == ["tcp/10.77.0.1:7447", "tcp/192.168.5.1:7447"]
    assert p.router_names() == ["10.77.0.1", "192.168.5.1"]
    assert p.problems(s) == []
    # survives the MCAP metadata round trip (scenario JSON)
    s2 = parse_scenario(json.loads(s.model_dump_json(by_alias=True)))
    assert s2.hosts == p


def test_endpoint_host() -> None:
    assert endpoint_host("tcp/10.0.0.1:7447") == "10.0.0.1"
    assert endpoint_host("tls/[::1]:7447") == "::1"
    assert endpoint_host("tls/robot.local:7447#iface=eth0") == "robot.local"


@pytest.mark.parametrize("hosts, needle", [
    ({"netem": "hub"}, "router: missing"),
    ({"router": {"host": "hub"}}, "router.endpoint: missing"),
    ({**PLAN, "agent-1": {"host": "robots-pc", "listen": "tcp/0.0.0.0:1"}}, "only the router"),
    ({**PLAN, "camera": "hub"}, "camera: unknown process"),
    ({**PLAN, "agent-1": "robots pc"}, "invalid host name"),
    ({**PLAN, "router": {"host": "hub", "endpoint": "10.0.0.1:7447"}}, "invalid Zenoh endpoint"),
    ({**PLAN, "agent-1": {"host": "x", "cpu": 2}}, "unknown field"),
])
def test_invalid_plans_are_reported_with_their_path(hosts: dict, needle: str) -> None:
    with pytest.raises(ScenarioError) as err:
        parse_scenario(_doc(hosts))
    text = "\n".join(err.value.problems)
    assert "hosts" in text and needle in text, text


def test_plan_problems_against_the_scenario() -> None:
    missing = {k: v for k, v in PLAN.items() if k != "agent-2"}
    s = parse_scenario(_doc({**missing, "agent-7": "hub"}))
    assert s.hosts.problems(s) == ["hosts.agent-2: not placed on any host",
                                   "hosts.agent-7: no such agent in the scenario (ids: [0, 1, 2])"]
    d = _doc(PLAN)
    d["network"]["emulate"] = False
    s = parse_scenario(d)
    assert any("hosts.netem" in p for p in s.hosts.problems(s))
    s = parse_scenario(_doc({k: v for k, v in PLAN.items() if k != "netem"}))
    assert s.hosts.problems(s) == ["hosts.netem: not placed on any host"]


def test_paper_hosts_scenario_is_the_paper_scenario_with_a_plan() -> None:
    s = load_scenario(PAPER_HOSTS)
    paper = load_scenario(ROOT / "deploy" / "scenarios" / "paper.yaml")
    assert s.hosts is not None and s.hosts.problems(s) == []
    assert s.hosts.processes_on("robots-pc") == ["agent-1", "agent-2"]
    assert s.hosts.processes_on("panda-pc") == ["agent-0"]
    assert s.hosts.processes_on("hub") == ["router", "netem"]
    a = s.model_dump(exclude={"hosts", "name"})
    b = paper.model_dump(exclude={"hosts", "name"})
    assert a == b


def test_host_launcher_rejects_bad_input(tmp_path: Path) -> None:
    sc = tmp_path / "s.yaml"
    with pytest.raises(ValueError, match="no host plan"):
        HostLauncher(sc, parse_scenario(_doc(None)), "hub", tmp_path, "r1")
    s = parse_scenario(_doc(PLAN))
    with pytest.raises(ValueError, match="not in the plan"):
        HostLauncher(sc, s, "elsewhere", tmp_path, "r1")
    with pytest.raises(ValueError, match="no Zenoh configuration agent-1.json5"):
        HostLauncher(sc, s, "robots-pc", tmp_path, "r1", zenoh_dir=tmp_path)
    la = HostLauncher(sc, s, "robots-pc", tmp_path, "r1")
    assert not la.coordinator and la.local == ["agent-1", "agent-2"]
    assert la.connect == "tcp/10.77.0.1:7447"
    assert launcher_name("robots-pc") == "launcher-robots-pc"
    hub = HostLauncher(sc, s, "hub", None, None)
    assert hub.coordinator and hub.run.startswith("ring3-") and hub.dir == Path("runs") / hub.run


def test_three_launchers_on_one_machine_share_a_run(tmp_path: Path) -> None:
    """Three `launch` commands (one per host of the plan) on 127.0.0.1: one run, one summary."""
    port = free_tcp_port()
    doc = _doc({"router": {"host": "hub", "endpoint": f"tcp/127.0.0.1:{port}"},
                "netem": "hub", "agent-0": "a", "agent-1": "b", "agent-2": "b"})
    sc = tmp_path / "ring3.yaml"
    sc.write_text(yaml.safe_dump(doc))
    out = tmp_path / "run"

    def launch(host: str, *extra: str) -> subprocess.Popen:
        return subprocess.Popen(
            [sys.executable, "-m", "rpbc_dist.runtime.multihost", "launch", str(sc), "--host", host,
             "-o", str(out), "-q", "--wait", "60", *extra],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)

    procs = {"b": launch("b")}  # before the router exists, without --run
    time.sleep(0.5)
    procs["hub"] = launch("hub", "--run", "r-local")
    procs["a"] = launch("a", "--run", "r-local", "--clock-offset", "3")
    outs = {}
    try:
        for name, p in procs.items():
            outs[name] = p.communicate(timeout=90)[0].decode(errors="replace")
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
    text = "\n".join(f"--- {k}\n{v}" for k, v in outs.items())
    assert all(p.returncode in (0, 1) for p in procs.values()), text
    assert procs["a"].returncode == 0 and procs["b"].returncode == 0, text
    for host in ("hub", "a", "b"):
        info = json.loads((out / f"host-{host}.json").read_text())
        assert info["run_id"] == "r-local"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["passivity"]["violations"] == 0
    for ch, net in summary["network"].items():
        assert net["sent"] >= 250 and net["delivered"] >= 0.9 * net["sent"], (ch, net)
    assert summary["interrupted"] is False and summary["failed"] == []


def test_a_process_failing_before_the_start_stops_the_whole_run(tmp_path: Path) -> None:
    """Per-process Zenoh files (--zenoh-dir) reach each process; agent-2's is broken: its host
    publishes the stop command, and every host ends quickly instead of waiting for agent-2."""
    port = free_tcp_port()
    doc = _doc({"router": {"host": "hub", "endpoint": f"tcp/127.0.0.1:{port}"},
                "netem": "hub", "agent-0": "a", "agent-1": "b", "agent-2": "b"})
    doc["duration_s"] = 60.0
    sc = tmp_path / "ring3.yaml"
    sc.write_text(yaml.safe_dump(doc))
    zd = tmp_path / "zenoh"
    zd.mkdir()
    for name in ("router", "netem", "launcher", "agent-0", "agent-1"):
        (zd / f"{name}.json5").write_text("{ scouting: { multicast: { enabled: false } } }\n")
    (zd / "agent-2.json5").write_text("{ transport: { no_such_key: 1 } }\n")
    out = tmp_path / "run"
    procs = {h: subprocess.Popen(
        [sys.executable, "-m", "rpbc_dist.runtime.multihost", "launch", str(sc), "--host", h,
         "-o", str(out), "-q", "--wait", "60", "--run", "r-fail", "--zenoh-dir", str(zd)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT) for h in ("hub", "a", "b")}
    t0 = time.monotonic()
    outs = {}
    try:
        for name, p in procs.items():
            outs[name] = p.communicate(timeout=60)[0].decode(errors="replace")
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
    text = "\n".join(f"--- {k}\n{v}" for k, v in outs.items())
    assert time.monotonic() - t0 < 40, text
    assert procs["b"].returncode == 1 and "agent-2 exited" in outs["b"], text
    assert procs["hub"].returncode == 1, text
    assert procs["a"].returncode == 0, text
    assert "no_such_key" in (out / "agent-2.log").read_text()


def test_stop_command_ends_every_host(tmp_path: Path) -> None:
    from rpbc_dist.logs.scan import read_records
    from rpbc_dist.runtime.multihost import stop_run

    port = free_tcp_port()
    ep = f"tcp/127.0.0.1:{port}"
    doc = _doc({"router": {"host": "hub", "endpoint": ep},
                "netem": "hub", "agent-0": "a", "agent-1": "b", "agent-2": "b"})
    doc["duration_s"] = 120.0
    sc = tmp_path / "ring3.yaml"
    sc.write_text(yaml.safe_dump(doc))
    out = tmp_path / "run"
    procs = {h: subprocess.Popen(
        [sys.executable, "-m", "rpbc_dist.runtime.multihost", "launch", str(sc), "--host", h,
         "-o", str(out), "-q", "--wait", "60", "--run", "r-stop"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT) for h in ("hub", "a", "b")}
    try:
        t_end = time.monotonic() + 60
        while time.monotonic() < t_end:
            f = out / "agent-2.mcap"
            if f.exists() and any(o.get("event") == "started"
                                  for *_r, o in read_records(f, topics={"/events"})):
                break
            time.sleep(0.2)
        t0 = time.monotonic()
        assert stop_run("r-stop", ep, timeout_s=30) == 0
        for p in procs.values():
            p.wait(timeout=30)
        assert time.monotonic() - t0 < 20
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
    outs = {h: p.stdout.read().decode(errors="replace") for h, p in procs.items()}
    assert procs["a"].returncode == 0 and procs["b"].returncode == 0, outs
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True and summary["passivity"]["violations"] == 0
