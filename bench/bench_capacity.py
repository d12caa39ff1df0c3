"""Capacity of the distributed runtime on this machine: how many real-time agents it holds.

Usage: ``python bench/bench_capacity.py [--rates 1000,100] [--agents-1000 8,12,16,20,24]
[--agents-100 16,32,48,64] [--repeats 3] [--duration 20] [--forwarder-priority 0,20]
[--keep DIR]``

For each control rate and each number N of agents (ascending), ``--repeats`` runs of
``rpbc-dist run`` (router, netem and N agent processes on this machine, through
:func:`rpbc_dist.runtime.experiment.run_experiment`) of a point-mass ring: N point masses in
the plane, consensus, 100 Hz network, random-walk delays in [0.2, 0.4] s, 5 % Bernoulli loss
(the consensus scenario's network, scaled).  Per run:

* **misses**: the median over the agents of their deadline-miss fraction (a tick whose work
  ended after the next deadline), from ``summary.json``;
* **delivery**: of the packets the agents sent in the middle of the run (their period from
  0.5 s after the start to 1 s before the end, so that nothing is still in flight), the fraction
  that reached the receiving agent (``/net/tx`` and ``/net/rx`` records), next to the
  configured 1 − p; and the netem's realised drop fraction;
* **netem p99**: the netem's added-delay error actual − scheduled (``/netem/out``), p99;
* **summary**: whether ``summary.json`` was written;
* **CPU**: the CPU time of every process over the run's steady part (``/proc/PID/task/*/
  schedstat``), as a share of one core: agents (mean per agent), netem, router; and an
  agent's split by thread: its control loop (main), its other Python threads (MCAP writer,
  Zenoh callbacks) and Zenoh's runtime threads.

A configuration *meets* the target when over the repeats the median of the misses is < 1 %,
the median delivery is at least 1 − p − 1 % (no starvation), the median netem p99 is ≤ 2 ms and
every run wrote its summary.  With several ``--forwarder-priority`` values (the router's and
the netem's SCHED_FIFO priority, 0: normal scheduling) the repeats of each N alternate between
them.  The search stops at the first N of a rate where none meets the target; the largest N
that met it is printed per rate and priority.  Each run's folder is kept under ``--keep``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from rpbc_dist.logs.scan import read_records
from rpbc_dist.runtime.experiment import run_experiment
from rpbc_dist.schemas.scenario import load_scenario

LOSS = 0.05
MISS_TARGET = 0.01
NETEM_P99_TARGET_S = 0.002
DELIVERY_TOLERANCE = 0.01
WINDOW_START_S = 0.5
WINDOW_END_S = 1.0


def scenario_yaml(n: int, rate_hz: int, duration_s: float) -> str:
    """The point-mass ring of ``n`` agents at ``rate_hz`` (YAML)."""
    head = f"""\
name: capacity_{n}_{rate_hz}
seed: 7
duration_s: {duration_s}
lambda: 1.0
network:
  rate_hz: 100
  default:
    delay: {{kind: random_walk, min_s: 0.2, max_s: 0.4, max_slope: 0.5}}
    loss: {{kind: bernoulli, p: {LOSS}}}
cmm:
  reconstruction: wvm
coupling:
  kind: quadratic
graph:
  topology: ring
  K: 1.5
  b: 1.0
formation:
  kind: consensus
agents:
"""
    rows = []
    for i in range(n):
        a = 2.0 * math.pi * i / n
        rows.append(
            f"  - {{id: {i}, kind: point_mass, dim: 2, control_rate_hz: {rate_hz}, eta: 1.0, "
            f"gamma: 1.0, z0: [{0.3 * math.cos(a):.5f}, {0.3 * math.sin(a):.5f}]}}"
        )
    return head + "\n".join(rows) + "\n"


def _cpu_ns(pid: int) -> dict[str, int] | None:
    """CPU time of the threads of ``pid`` so far [ns], by kind (None once it is gone):
    ``main`` (the control loop of an agent), ``python`` (the other Python threads: MCAP writer,
    Zenoh callbacks), ``zenoh`` (Zenoh's runtime threads, named rx-/tx-/app-/net-/acc-)."""
    kinds = {"main": 0, "python": 0, "zenoh": 0}
    try:
        for tid in os.listdir(f"/proc/{pid}/task"):
            try:
                with open(f"/proc/{pid}/task/{tid}/schedstat") as fh:
                    ns = int(fh.read().split()[0])
                with open(f"/proc/{pid}/task/{tid}/comm") as fh:
                    comm = fh.read().strip()
            except (OSError, ValueError, IndexError):
                continue
            if int(tid) == pid:
                kinds["main"] += ns
            elif comm.split("-")[0] in ("rx", "tx", "app", "net", "acc"):
                kinds["zenoh"] += ns
            else:
                kinds["python"] += ns
    except OSError:
        return None
    return kinds


class CpuSampler(threading.Thread):
    """Samples the CPU time of a run's processes once a second (from its ``run.json``)."""

    def __init__(self, run_dir: Path) -> None:
        super().__init__(name="cpu-sampler", daemon=True)
        self.run_dir = run_dir
        self.samples: list[tuple[float, dict[str, dict[str, int]]]] = []
        self.t_ready: float | None = None
        self.stop = threading.Event()

    def _pids(self) -> dict[str, int] | None:
        try:
            return json.loads((self.run_dir / "run.json").read_text())["pids"]
        except (OSError, ValueError, KeyError):
            return None

    def _all_ready(self, names: list[str]) -> bool:
        for n in names:
            try:
                if "ready" not in (self.run_dir / f"{n}.log").read_text(errors="replace"):
                    return False
            except OSError:
                return False
        return True

    def run(self) -> None:
        pids = None
        while pids is None and not self.stop.wait(0.2):
            pids = self._pids()
        if pids is None:
            return
        agents = [n for n in pids if n.startswith("agent-")]
        while not self.stop.is_set():
            if self.t_ready is None and self._all_ready(agents):
                self.t_ready = time.monotonic()
            now = {n: _cpu_ns(p) for n, p in pids.items()}
            self.samples.append((time.monotonic(), {n: v for n, v in now.items() if v}))
            self.stop.wait(1.0)

    def shares(self, duration_s: float, kind: str | None = None) -> dict[str, float]:
        """CPU share of one core per process over the steady part of the run (of its
        threads of ``kind`` only, see :func:`_cpu_ns`; None: all)."""
        if self.t_ready is None or len(self.samples) < 2:
            return {}
        t_a, t_b = self.t_ready + 2.0, self.t_ready + duration_s - 1.0
        inside = [s for s in self.samples if t_a <= s[0] <= t_b]
        if len(inside) < 2:
            return {}
        (t0, c0), (t1, c1) = inside[0], inside[-1]
        kinds = [kind] if kind else ["main", "python", "zenoh"]
        return {
            n: sum(c1[n][k] - c0[n][k] for k in kinds) * 1e-9 / (t1 - t0) for n in c1 if n in c0
        }


@dataclass
class RunResult:
    """The figures of one run."""

    misses: float | None = None
    delivery: float | None = None
    netem_drop: float | None = None
    netem_p99_s: float | None = None
    summary: bool = False
    cpu: dict[str, float] = field(default_factory=dict)
    #: an agent's CPU share by thread kind (main / python / zenoh), mean over the agents
    agent_threads: dict[str, float] = field(default_factory=dict)
    note: str = ""


def _delivery(run_dir: Path, n: int, period_s: float, duration_s: float) -> float | None:
    """Fraction of the packets sent in the middle of the run that reached their receiver."""
    k1 = int(WINDOW_START_S / period_s)
    k2 = int((duration_s - WINDOW_END_S) / period_s)
    sent: dict[tuple[int, int], set[int]] = {}
    got: dict[tuple[int, int], set[int]] = {}
    for i in range(n):
        path = run_dir / f"agent-{i}.mcap"
        if not path.exists():
            continue
        for topic, _t, _p, _s, o in read_records(path, {"/net/tx", "/net/rx"}):
            if topic == "/net/tx" and k1 <= int(o["period"]) <= k2:
                sent.setdefault((i, int(o["dst"])), set()).add(int(o["seq"]))
            elif topic == "/net/rx":
                got.setdefault((int(o["src"]), i), set()).add(int(o["seq"]))
    total = sum(len(v) for v in sent.values())
    if not total:
        return None
    return sum(len(v & got.get(ch, set())) for ch, v in sent.items()) / total


def _netem_figures(run_dir: Path) -> tuple[float | None, float | None]:
    """(realised drop fraction, p99 of actual − scheduled [s]) from ``netem.mcap``."""
    path = run_dir / "netem.mcap"
    if not path.exists():
        return None, None
    n_in = n_drop = 0
    errs: list[float] = []
    for topic, _t, _p, _s, o in read_records(path, {"/netem/in", "/netem/drop", "/netem/out"}):
        if topic == "/netem/in":
            n_in += 1
        elif topic == "/netem/drop":
            n_drop += 1
        elif o.get("error_s") is not None:
            errs.append(float(o["error_s"]))
    errs.sort()
    p99 = errs[min(len(errs) - 1, int(0.99 * len(errs)))] if errs else None
    return (n_drop / n_in if n_in else None), p99


def run_once(
    n: int, rate_hz: int, duration_s: float, run_dir: Path, args: list[str], fwd: int = 0
) -> RunResult:
    """One ``rpbc-dist run`` of the ring of ``n`` agents at ``rate_hz``, the router and the
    netem at SCHED_FIFO priority ``fwd`` (0: normal scheduling); its figures."""
    run_dir.mkdir(parents=True, exist_ok=True)
    path = run_dir.parent / f"{run_dir.name}.yaml"
    path.write_text(scenario_yaml(n, rate_hz, duration_s))
    s = load_scenario(path)
    sampler = CpuSampler(run_dir)
    sampler.start()
    res = RunResult()
    try:
        sm, _audit = run_experiment(
            path,
            s,
            run_dir,
            live=False,
            agent_args={a.id: list(args) for a in s.agents},
            forwarder_priority=fwd,
        )
        fr = sorted(
            v["miss_fraction"] for v in sm["loop"].values() if v["miss_fraction"] is not None
        )
        res.misses = statistics.median(fr) if fr else None
    except Exception as exc:  # a failed run is a result too
        res.note = f"{type(exc).__name__}: {exc}"[:120]
    finally:
        sampler.stop.set()
        sampler.join(2.0)
    res.summary = (run_dir / "summary.json").exists()
    res.cpu = sampler.shares(duration_s)
    for kind in ("main", "python", "zenoh"):
        per = [v for k, v in sampler.shares(duration_s, kind).items() if k.startswith("agent-")]
        if per:
            res.agent_threads[kind] = statistics.fmean(per)
    res.delivery = _delivery(run_dir, n, 1.0 / s.network.rate_hz, duration_s)
    res.netem_drop, res.netem_p99_s = _netem_figures(run_dir)
    return res


def _mmm(vals: list[float | None], scale: float = 1.0, fmt: str = "{:.2f}") -> str:
    v = sorted(x * scale for x in vals if x is not None)
    if not v:
        return "-"
    return "/".join(fmt.format(x) for x in (v[0], statistics.median(v), v[-1]))


def _fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:.3f}"


def _median(vals: list[float | None]) -> float | None:
    v = [x for x in vals if x is not None]
    return statistics.median(v) if v else None


def meets(results: list[RunResult]) -> bool:
    """Whether the repeats of one configuration meet the target (module docstring)."""
    m, d, p = (
        _median([r.misses for r in results]),
        _median([r.delivery for r in results]),
        _median([r.netem_p99_s for r in results]),
    )
    return (
        m is not None
        and m < MISS_TARGET
        and d is not None
        and d >= 1.0 - LOSS - DELIVERY_TOLERANCE
        and p is not None
        and p <= NETEM_P99_TARGET_S
        and all(r.summary for r in results)
    )


TKINDS = ("main", "python", "zenoh")
HEADER = (
    f"{'N':>4s} {'rate':>6s} {'fwd':>4s} {'misses % min/med/max':>22s} "
    f"{'delivery min/med/max':>22s} "
    f"{'netem drop':>10s} {'netem p99 ms':>18s} {'summary':>8s} {'CPU agent/netem/router':>24s} "
    f"{'agent main/py/zenoh':>20s} {'meets':>5s}"
)


def row(n: int, rate: int, fwd: int, results: list[RunResult]) -> str:
    """One table row for the repeats of one configuration."""
    summ = f"{sum(r.summary for r in results)}/{len(results)}"
    cpus = [r.cpu for r in results if r.cpu]
    if cpus:
        ag = statistics.median(
            statistics.fmean(v for k, v in c.items() if k.startswith("agent-")) for c in cpus
        )
        ne = statistics.median(c.get("netem", 0.0) for c in cpus)
        ro = statistics.median(c.get("router", 0.0) for c in cpus)
        cpu = f"{100 * ag:.1f}/{100 * ne:.1f}/{100 * ro:.1f} %"
    else:
        cpu = "-"
    threads = [r.agent_threads for r in results if r.agent_threads]
    split = (
        "/".join(f"{100 * statistics.median(t[k] for t in threads):.1f}" for k in TKINDS) + " %"
        if threads
        else "-"
    )
    return (
        f"{n:4d} {rate:6d} {fwd:4d} {_mmm([r.misses for r in results], 100):>22s} "
        f"{_mmm([r.delivery for r in results], 1, '{:.3f}'):>22s} "
        f"{_fmt(_median([r.netem_drop for r in results])):>10s} "
        f"{_mmm([r.netem_p99_s for r in results], 1e3):>18s} {summ:>8s} {cpu:>24s} "
        f"{split:>20s} {'yes' if meets(results) else 'no':>5s}"
    )


def search_point(
    n: int, rate: int, fwds: list[int], args: argparse.Namespace, base: Path
) -> dict[int, list[RunResult]]:
    """The repeats of ``n`` agents at ``rate`` for each forwarder priority (interleaved, so
    that the machine's load drifts alike over all of them); prints one row per priority."""
    results: dict[int, list[RunResult]] = {f: [] for f in fwds}
    for k in range(args.repeats):
        for f in fwds:
            d = base / f"n{n}_r{rate}_f{f}_{k}"
            results[f].append(run_once(n, rate, args.duration, d, args.agent_arg, f))
            if results[f][-1].note:
                print(f"     run {k}: {results[f][-1].note}", file=sys.stderr)
    for f in fwds:
        print(row(n, rate, f, results[f]), flush=True)
    return results


def main(argv: list[str] | None = None) -> int:
    """Run the search and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rates", default="1000,100", help="control rates [Hz], comma separated")
    ap.add_argument("--agents-1000", default="8,12,16,20,24", help="N to try at 1 kHz")
    ap.add_argument("--agents-100", default="16,32,48,64", help="N to try at 100 Hz")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--duration", type=float, default=20.0, help="run length [s]")
    ap.add_argument("--keep", type=Path, default=None, help="keep the run folders here")
    ap.add_argument("--no-stop", action="store_true", help="try every N even after a failure")
    ap.add_argument(
        "--forwarder-priority",
        default="0",
        help="SCHED_FIFO priorities of the router and the netem to compare, comma separated "
        "(0: normal scheduling; `rpbc-dist run --forwarder-priority`)",
    )
    ap.add_argument(
        "--agent-arg", action="append", default=[], help="extra agent argument (repeatable)"
    )
    args = ap.parse_args(argv)
    tmp = tempfile.TemporaryDirectory(prefix="bench_capacity_")
    base = args.keep if args.keep is not None else Path(tmp.name)
    print(
        f"bench_capacity: point-mass ring, 100 Hz network, 0.2-0.4 s random-walk delays, "
        f"{LOSS:.0%} loss; {args.duration:g} s runs x {args.repeats}; {os.cpu_count()} CPUs"
    )
    print(HEADER)
    fwds = [int(f) for f in args.forwarder_priority.split(",") if f]
    best: dict[tuple[int, int], int | None] = {}
    for rate in [int(r) for r in args.rates.split(",") if r]:
        ns = getattr(args, f"agents_{rate}", None) or "8,16"
        best.update({(rate, f): None for f in fwds})
        for n in [int(x) for x in ns.split(",") if x]:
            ok = [f for f, res in search_point(n, rate, fwds, args, base).items() if meets(res)]
            best.update({(rate, f): n for f in ok})
            if not ok and not args.no_stop:
                break
    for (rate, fwd), n in best.items():
        print(
            f"largest N meeting the target at {rate} Hz, forwarders at priority {fwd}: "
            f"{n if n is not None else 'none'}"
        )
    tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
