"""``rpbc-dist run``: the whole distributed experiment on this machine, one OS process each.

Starts the Zenoh router, the netem router (unless ``network.emulate`` is false), the live view
(``rpbc-dist live``, with ``live_port``) and one agent process per agent; waits for every
liveliness token; publishes the start command; shows live status; stops everything at the end
or on Ctrl-C / SIGTERM (stop command → SIGTERM → SIGKILL, so that no process is left behind
even when one hangs); then recomputes ``summary.json`` from the processes' MCAP files.  An
agent that dies mid-run is reported and recorded; the others keep running.

Every child is ``python -m rpbc_dist.cli <verb> ...`` (:func:`cli_command`): the router, the
netem and the agents are the same commands a user would type.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import zenoh

from rpbc_dist.analysis.logsummary import summary_from_logs
from rpbc_dist.logs.writer import McapLog
from rpbc_dist.runner.summary import write_json
from rpbc_dist.runtime.session import (
    client_config,
    close_session,
    free_tcp_port,
    open_session,
    tcp_endpoint,
)
from rpbc_dist.schemas import keys
from rpbc_dist.schemas.scenario import Scenario

__all__ = [
    "STOP_GRACE_S",
    "Child",
    "Launcher",
    "cli_command",
    "is_agent",
    "new_run_id",
    "run_experiment",
]

STOP_GRACE_S = 5.0
"""How long the workers get to obey the stop command before SIGTERM."""
LIVE = "live"
"""Process name of the live view (``rpbc-dist live``)."""


@dataclass
class Child:
    """One child process of a launcher: its name, command line and fate."""

    name: str
    argv: list[str]
    proc: subprocess.Popen | None = None
    log_path: Path | None = None
    exit_code: int | None = None
    died_at_s: float | None = None
    expected_exit: bool = False
    extra: dict = field(default_factory=dict)


def cli_command(*args: str) -> list[str]:
    """Command line of ``rpbc-dist ARGS`` in this interpreter (``python -u -m rpbc_dist.cli``)."""
    return [sys.executable, "-u", "-m", "rpbc_dist.cli", *args]


def is_agent(name: str) -> bool:
    """Whether process ``name`` is an agent (``agent-<id>``)."""
    return keys.parse_agent_name(name) is not None


def new_run_id(s: Scenario) -> str:
    """A fresh run id: ``<scenario name>-<date>-<time>-<pid>``."""
    return (
        f"{keys.check_name(s.name.replace(' ', '_'), 'name') if s.name else 'run'}-"
        f"{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid() % 10000}"
    )


class Launcher:
    """The processes of one run on this machine: router, netem, one per agent (module docstring).

    Use :meth:`start`, :meth:`wait_ready`, :meth:`go`, then always :meth:`stop` and
    :meth:`close_log` (what :func:`run_experiment` does).
    """

    def __init__(
        self,
        scenario_path: Path,
        scenario: Scenario,
        run_dir: Path,
        run_id: str,
        duration_s: float | None = None,
        live: bool = True,
        agent_args: dict[int, list[str]] | None = None,
        live_port: int | None = None,
        live_host: str = "127.0.0.1",
    ) -> None:
        self.path = Path(scenario_path).resolve()
        #: Foxglove live view (one more child, ``rpbc-dist live``) on this port; None: none
        self.live_port = live_port
        self.live_host = live_host
        self.s = scenario
        self.dir = run_dir
        self.run = keys.check_run_id(run_id)
        self.duration = scenario.duration_s if duration_s is None else duration_s
        self.live = live
        self.agent_args = agent_args or {}
        self.children: list[Child] = []
        self.present: set[str] = set()
        self.stop_requested = threading.Event()
        self.events: list[dict] = []
        self.t_start: float | None = None
        self.log: McapLog | None = None
        self.session = None
        self.endpoint = ""

    # ------------------------------------------------------------------ helpers
    def _event(self, event: str, **fields) -> None:
        rec = {"event": event, "t_wall": time.time(), **fields}
        self.events.append(rec)
        if self.log is not None:
            self.log.log("/launcher/events", rec, time.monotonic_ns())

    def _spawn(self, child: Child) -> None:
        child.log_path = self.dir / f"{child.name}.log"
        fh = open(child.log_path, "wb")  # noqa: SIM115 - owned by the child's lifetime
        child.proc = subprocess.Popen(
            child.argv,
            stdout=fh if child.name != keys.ROUTER else subprocess.PIPE,
            stderr=fh,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )
        fh.close()
        self.children.append(child)
        self._event("spawned", process=child.name, pid=child.proc.pid)

    def _tail(self, child: Child, n: int = 8) -> str:
        try:
            lines = child.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join("    " + ln for ln in lines[-n:])

    def _expected(self) -> set[str]:
        names = {keys.agent_name(a.id) for a in self.s.agents}
        if self.s.network.emulate:
            names.add("netem")
        if self.live_port is not None:
            names.add(LIVE)
        return names

    # ------------------------------------------------------------------ start
    def start(self) -> None:
        """Router (reading back its endpoint), own session, netem and agents; ``run.json``."""
        self.dir.mkdir(parents=True, exist_ok=True)
        self.log = McapLog(
            self.dir / "launcher.mcap",
            metadata={
                "scenario": {
                    "name": self.s.name,
                    "seed": str(self.s.seed),
                    "json": self.s.model_dump_json(by_alias=True),
                },
                "run": {"run_id": self.run, "process": "launcher"},
            },
        )
        port = free_tcp_port()
        self.endpoint = tcp_endpoint(port)
        router = Child(
            keys.ROUTER, cli_command("router", "--listen", self.endpoint, "-o", str(self.dir))
        )
        self._spawn(router)
        line = self._read_line(router, timeout_s=20.0)
        if not line:
            raise RuntimeError(f"router did not start:\n{self._tail(router)}")
        self._event("router_ready", endpoint=self.endpoint)
        self.session = open_session(client_config(self.endpoint), deadline_s=20.0)
        self._live_sub = self.session.liveliness().declare_subscriber(
            keys.alive_wildcard(self.run), self._on_alive, history=True
        )
        self.ctrl_pub = self.session.declare_publisher(keys.control_key(self.run))
        common = ["--connect", self.endpoint, "--run", self.run, "-o", str(self.dir)]
        if self.s.network.emulate:
            self._spawn(Child(keys.NETEM, cli_command("netem", str(self.path), *common)))
        if self.live_port is not None:
            live = ["--port", str(self.live_port), "--host", self.live_host]
            live += ["--connect", self.endpoint, "--run", self.run]
            self._spawn(Child(LIVE, cli_command("live", str(self.path), *live)))
        for a in self.s.agents:
            self._spawn(
                Child(
                    keys.agent_name(a.id),
                    cli_command(
                        "agent",
                        str(self.path),
                        "--id",
                        str(a.id),
                        *common,
                        "--duration",
                        repr(self.duration),
                        *self.agent_args.get(a.id, []),
                    ),
                )
            )
        self._write_run_info()

    def _write_run_info(self) -> None:
        """``run.json``: what other tools need to reach this run while it is going."""
        info = {
            "run_id": self.run,
            "endpoint": self.endpoint,
            "scenario": str(self.path),
            "launcher_pid": os.getpid(),
            "pids": {c.name: c.proc.pid for c in self.children},
        }
        (self.dir / "run.json").write_text(json.dumps(info, indent=2) + "\n")

    def _read_line(self, child: Child, timeout_s: float) -> str:
        out: list[str] = []

        def rd() -> None:
            try:
                out.append(child.proc.stdout.readline().decode().strip())
            except Exception:
                pass

        th = threading.Thread(target=rd, daemon=True)
        th.start()
        th.join(timeout_s)
        if out and out[0]:
            # keep draining the router's stdout into its log so it never blocks on a pipe
            def drain() -> None:
                with open(child.log_path, "ab") as fh:
                    for chunk in iter(lambda: child.proc.stdout.readline(), b""):
                        fh.write(chunk)
                        fh.flush()

            threading.Thread(target=drain, daemon=True).start()
            return out[0]
        return ""

    def _on_alive(self, sample) -> None:
        parsed = keys.parse_alive_key(str(sample.key_expr))
        if parsed is None:
            return
        name = parsed[1]
        if str(sample.kind).endswith("PUT"):
            if name not in self.present:
                self.present.add(name)
                self._event("present", process=name)
        else:
            if name in self.present:
                self.present.discard(name)
                self._event("absent", process=name)

    def wait_ready(self, timeout_s: float = 90.0) -> None:
        """Until every expected process holds its liveliness token.

        Raises:
            RuntimeError: a child exited first, or ``timeout_s`` passed.
            KeyboardInterrupt: a stop was requested (signal) meanwhile.
        """
        t_end = time.monotonic() + timeout_s
        want = self._expected()
        while not want <= self.present:
            for c in self.children:
                if c.proc.poll() is not None:
                    raise RuntimeError(
                        f"{c.name} exited with status {c.proc.returncode} before the start:\n"
                        f"{self._tail(c)}"
                    )
            if self.stop_requested.is_set():
                raise KeyboardInterrupt
            if time.monotonic() > t_end:
                raise RuntimeError(f"timed out waiting for {sorted(want - self.present)}")
            time.sleep(0.05)
        self._event("all_present", processes=sorted(self.present))

    # ------------------------------------------------------------------ run
    def go(self) -> None:
        """Publish the start command and watch until the agents finish (or stop / overrun)."""
        self.ctrl_pub.put(json.dumps({"cmd": "start", "run": self.run}))
        self.t_start = time.monotonic()
        self._event("start_sent")
        last_print = 0.0
        agents = [c for c in self.children if is_agent(c.name)]
        while True:
            now = time.monotonic() - self.t_start
            for c in self.children:
                if c.exit_code is None and c.proc.poll() is not None:
                    c.exit_code = c.proc.returncode
                    c.died_at_s = now
                    normal = is_agent(c.name) and c.exit_code == 0 and now >= self.duration - 0.5
                    if not normal:
                        self._event("process_died", process=c.name, exit_code=c.exit_code, t=now)
                        print(
                            f"\n!! {c.name} exited with status {c.exit_code} at t={now:.1f} s;"
                            f" the others keep running\n{self._tail(c, 4)}",
                            file=sys.stderr,
                        )
            if all(c.exit_code is not None for c in agents):
                break
            if self.stop_requested.is_set():
                self._event("stop_requested", t=now)
                break
            if now > self.duration + 30.0:
                self._event("overrun", t=now)
                break
            if self.live and now - last_print >= 1.0:
                last_print = now
                self._print_status(now)
            time.sleep(0.05)
        if self.live:
            sys.stderr.write("\n")

    def _print_status(self, now: float) -> None:
        parts = []
        zs = {}
        try:
            replies = self.session.get(
                keys.status_wildcard(self.run),
                timeout=0.5,
                target=zenoh.QueryTarget.ALL,
                consolidation=zenoh.ConsolidationMode.NONE,
            )
            for r in replies:
                try:
                    st = json.loads(r.ok.payload.to_bytes())
                except Exception:
                    continue
                if "id" in st:
                    zs[st["id"]] = st
        except Exception:
            pass
        for a in self.s.agents:
            st = zs.get(a.id)
            if st is None:
                parts.append(f"{a.id}: -")
                continue
            rate = st.get("rate_hz")
            parts.append(f"{a.id}: {rate or 0:6.1f} Hz miss {st.get('misses', 0)}")
        ferr = self._formation_error(zs)
        msg = f"t={now:5.1f}/{self.duration:g} s | " + " | ".join(parts)
        if ferr is not None:
            msg += f" | formation err {ferr * 1000:7.2f} mm"
        if sys.stderr.isatty():
            sys.stderr.write("\r" + msg[:160] + "   ")
        else:
            sys.stderr.write(msg + "\n")
        sys.stderr.flush()

    def _formation_error(self, zs: dict) -> float | None:
        worst = 0.0
        for i, j in self.s.edges():
            if i not in zs or j not in zs or "z" not in zs[i] or "z" not in zs[j]:
                return None
            ea = self.s.edge_axes(i, j)
            ai, aj = self.s.agent(i).axes, self.s.agent(j).axes
            zi = np.array([zs[i]["z"][ai.index(a)] for a in ea])
            zj = np.array([zs[j]["z"][aj.index(a)] for a in ea])
            worst = max(worst, float(np.linalg.norm(zj - zi - self.s.offset(i, j))))
        return worst

    # ------------------------------------------------------------------ stop
    def stop(self) -> None:
        """Stop command, then SIGTERM, then SIGKILL: nothing is left behind."""
        try:
            if self.session is not None:
                self.ctrl_pub.put(json.dumps({"cmd": "stop", "run": self.run}))
        except Exception:
            pass
        workers = [c for c in self.children if c.name != keys.ROUTER]
        router = [c for c in self.children if c.name == keys.ROUTER]
        self._escalate(workers, grace_s=STOP_GRACE_S)
        if self.session is not None:
            close_session(self.session, timeout_s=2.0)
            self.session = None
        for c in router:
            self._signal(c, signal.SIGTERM)
        self._escalate(router, grace_s=STOP_GRACE_S)
        for c in self.children:
            if c.exit_code is None:
                c.exit_code = c.proc.returncode
        self._event("stopped")

    def _escalate(self, group: list[Child], grace_s: float) -> None:
        """Wait for ``group`` to exit; SIGTERM after ``grace_s``, SIGKILL 3 s later."""
        for sig, wait_s in ((None, grace_s), (signal.SIGTERM, 3.0), (signal.SIGKILL, 5.0)):
            alive = [c for c in group if c.proc.poll() is None]
            if not alive:
                return
            if sig is not None:
                for c in alive:
                    self._event("sigterm" if sig == signal.SIGTERM else "sigkill", process=c.name)
                    self._signal(c, sig)
            t_end = time.monotonic() + wait_s
            while time.monotonic() < t_end and any(c.proc.poll() is None for c in alive):
                time.sleep(0.05)

    @staticmethod
    def _signal(c: Child, sig: int) -> None:
        try:
            os.killpg(c.proc.pid, sig)
        except (ProcessLookupError, PermissionError):
            pass

    def close_log(self) -> None:
        """Finish the launcher's own MCAP file."""
        if self.log is not None:
            self.log.close()
            self.log = None

    def process_report(self) -> dict:
        """``{process: {"exit_code", "died_at_s"}}`` of every child (for ``summary.json``)."""
        return {c.name: {"exit_code": c.exit_code, "died_at_s": c.died_at_s} for c in self.children}


def run_experiment(
    scenario_path: Path,
    scenario: Scenario,
    run_dir: Path,
    duration_s: float | None = None,
    run_id: str | None = None,
    live: bool = True,
    agent_args: dict[int, list[str]] | None = None,
    live_port: int | None = None,
    live_host: str = "127.0.0.1",
) -> tuple[dict, dict]:
    """Run the distributed experiment; returns (summary, audit).

    Writes ``summary.json`` (from the MCAP files) and ``timing.json`` into ``run_dir``; SIGINT /
    SIGTERM end the run early (``summary["interrupted"]``).  ``agent_args``: extra command-line
    arguments per agent id (benchmarks).  ``live_port``: also serve the Foxglove live view
    there (bound to ``live_host``).
    """
    la = Launcher(
        scenario_path,
        scenario,
        run_dir,
        run_id or new_run_id(scenario),
        duration_s,
        live,
        agent_args,
        live_port,
        live_host,
    )
    previous = {}

    def _stop(signum, frame):  # noqa: ARG001
        la.stop_requested.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        previous[sig] = signal.signal(sig, _stop)
    interrupted = False
    try:
        la.start()
        print(
            f"run {la.run}: router {la.endpoint}, {len(scenario.agents)} agents"
            f"{', netem' if scenario.network.emulate else ''}; logs in {run_dir}",
            file=sys.stderr,
        )
        if live_port is not None:
            print(f"live view: ws://{live_host}:{live_port} (Foxglove WebSocket)", file=sys.stderr)
        la.wait_ready()
        la.go()
        interrupted = la.stop_requested.is_set()
    except KeyboardInterrupt:
        interrupted = True
    finally:
        la.stop()
        la.close_log()
        for sig, h in previous.items():
            signal.signal(sig, h)
    procs = la.process_report()
    died = {k: v for k, v in procs.items() if is_agent(k) and v["exit_code"] not in (0,)}
    summary, audit = summary_from_logs(
        run_dir,
        scenario,
        extra={"processes": procs, "agents_died": sorted(died), "interrupted": interrupted},
    )
    write_json(run_dir / "summary.json", summary)
    t_total = (time.monotonic() - la.t_start) if la.t_start else 0.0
    write_json(
        run_dir / "timing.json", {"wall_s": t_total, "run_id": la.run, "endpoint": la.endpoint}
    )
    return summary, audit
