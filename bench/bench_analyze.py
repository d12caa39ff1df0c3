"""Post-run analysis speed on a 10-minute paper-sized run folder (target: 30 s).

Usage::

    python bench/bench_analyze.py [--duration 600] [--dir DIR] [--keep] [--tools]
                                  [--what-if] [--tracemalloc] [--real]

Generates (unless ``DIR`` already holds one) a synthetic run folder with the real
:class:`rpbc_dist.logs.writer.McapLog` and the topics, record layouts and rates of a real
``rpbc-dist run paper`` (as written by ``agent_proc/agentlog.py`` and
``netem/process.py``):

* ``agent-0.mcap`` (Panda, 1 kHz control) and ``agent-1/2.mcap`` (diff-drive, 100 Hz):
  ``/agent/state`` once per network period, the period's control ticks (10 resp. 1) as one
  float64 block (q, dq, z, zdot, r, tau_c, command; layout of ``agent_proc/agentlog.py``);
* every agent: ``/agent/tick`` and ``/agent/pose`` at 100 Hz (with the ledger per neighbour),
  ``/net/tx`` 100/s per out-channel and ``/net/rx`` ~95/s per in-channel (66-byte packets as
  base64), ``/events`` (ready, started) and ``/loop/summary``;
* ``netem.mcap``: ``/netem/in`` (with the packet), ``/netem/out``, ``/netem/drop`` for the 6
  directed channels (random-walk delay 0.2–0.4 s, 5 % loss), ``/netem/config``, ``/events``.

Then times :func:`rpbc_dist.analysis.logsummary.summary_from_logs` and
:func:`rpbc_dist.analysis.figures.write_figures` (given the audit, as the ``analyze`` command
does) and prints wall time and peak memory (``ru_maxrss`` growth; ``--tracemalloc`` adds the
Python-heap peak, which slows the run).  ``--tools`` also times ``info`` (survey of every file),
``recover`` of a torn copy of ``agent-0.mcap`` and ``merge`` of the folder.  ``--real`` makes the
folder with a real ``rpbc-dist run`` of the paper scenario instead (takes the full duration).
Figures are printed, nothing is asserted.
"""

from __future__ import annotations

import argparse
import gc
import heapq
import math
import multiprocessing as mp
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "rpbc_dist" / "data" / "scenarios" / "paper.yaml"
TARGET_S = 30.0
F_N = 100  # network rate [Hz]
T_N = 1.0 / F_N


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _current_rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


# ------------------------------------------------------------------------------ generation


def _channel_plan(src: int, dst: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Delay [s] and loss flag of packets 1..n on channel src→dst (the same in every process)."""
    rng = np.random.default_rng(1000 * src + dst)
    steps = rng.uniform(-0.5, 0.5, n) * T_N  # |dT/dt| <= 0.5
    d = np.empty(n)
    x = 0.3
    for k in range(n):
        x = min(0.4, max(0.2, x + steps[k]))
        d[k] = x
    lost = rng.random(n) < 0.05
    return d, lost


def _e_sent(src: int, dst: int, s: np.ndarray | int) -> Any:
    """Cumulative energy sent on src→dst through packet s [J]."""
    return (0.02 * (src + 1) / (dst + 2)) * (1.0 - np.exp(-np.asarray(s) / 300.0)) + 1e-7 * s


def _targets(n: int) -> list[np.ndarray]:
    return [
        np.array(
            [
                0.35 + 0.1 * math.cos(math.pi + 2 * math.pi * i / n),
                0.1 * math.sin(math.pi + 2 * math.pi * i / n),
            ]
        )
        for i in range(n)
    ]


def _packets() -> list[bytes]:
    rng = np.random.default_rng(7)
    return [bytes(rng.integers(0, 256, 66, dtype=np.uint8)) for _ in range(64)]


def _throttle(log: Any, limit: int = 40_000) -> None:
    while log.queue_depth > limit:
        time.sleep(0.005)


def _gen_agent(out: str, i: int, duration: float, scenario_json: str) -> int:
    from rpbc_dist.logs.writer import McapLog

    ids = [0, 1, 2]
    nbrs = [j for j in ids if j != i]
    n_per = int(round(duration * F_N))
    M = 10 if i == 0 else 1  # control ticks per network period (Panda 1 kHz, robots 100 Hz)
    dim = 3 if i == 0 else 2
    z0 = [np.array([0.484, 0.0, 0.413]), np.array([0.32, 0.25]), np.array([0.35, -0.28])][i]
    tgt = _targets(3)[i]
    tgt = np.array([*tgt, 0.3]) if dim == 3 else tgt
    tau = 1.5
    pk = _packets()
    plans = {j: _channel_plan(j, i, n_per) for j in nbrs}
    # arrivals at receiver i, per period: (src, seq)
    arrivals: dict[int, list[tuple[int, int]]] = {}
    for j, (d, lost) in plans.items():
        for s in range(1, n_per):
            if not lost[s - 1]:
                k = s + int(math.ceil(d[s - 1] / T_N))
                arrivals.setdefault(k, []).append((j, s))
    meta = {
        "scenario": {"name": "paper", "seed": "2020", "json": scenario_json},
        "run": {
            "run_id": "bench",
            "process": f"agent-{i}",
            "pid": "0",
            "agent_id": str(i),
            "clock_offset_s": "0.0",
        },
    }
    t0_mono = 2_000_000_000_000
    log = McapLog(Path(out) / f"agent-{i}.mcap", metadata=meta)
    log.log("/events", {"event": "ready"}, t0_mono - 50_000_000)
    log.log("/events", {"event": "started", "t0_monotonic_ns": t0_mono}, t0_mono)
    nq_, nu_ = (7, 7) if i == 0 else (3, 2)
    widths = {"q": nq_, "dq": nq_, "z": dim, "zdot": dim, "r": dim, "tau_c": nu_, "command": nu_}
    layout, c = {}, 0
    for name, w in widths.items():
        layout[name] = [c, c + w]
        c += w
    highest = {j: -1 for j in nbrs}
    n_rec = 0
    dt_c = T_N / M
    for k in range(n_per + 1):
        t_k = k * T_N
        t_ns = int(t_k * 1e9) + 15_000
        e = math.exp(-t_k / tau)
        z = tgt + (z0 - tgt) * e
        zd = -(z0 - tgt) * e / tau
        for j in nbrs:  # network tick: one packet per edge
            if k >= 1:
                log.log_bytes(
                    "/net/tx",
                    pk[(k + j) % 64],
                    t_ns,
                    t_ns,
                    k,
                    fields={
                        "dst": j,
                        "seq": k,
                        "period": k,
                        "energy": 1e-5,
                        "e_sent": float(_e_sent(i, j, k)),
                    },
                )
                n_rec += 1
        drained = []
        for j, s in arrivals.get(k, []):
            highest[j] = max(highest[j], s)
            drained.append({"src": j, "seq": s})
            t_recv = t_ns - 3_000_000
            log.log_bytes(
                "/net/rx",
                pk[(s + i) % 64],
                t_recv,
                int(s * T_N * 1e9),
                s,
                fields={
                    "src": j,
                    "seq": s,
                    "t_recv_ns": t_recv,
                    "drained_period": k,
                    "status": "accepted",
                },
            )
            n_rec += 1
        ledger = {}
        for j in nbrs:
            h = highest[j]
            used = 0.97 * float(_e_sent(j, i, h)) if h >= 1 else 0.0
            ledger[str(j)] = {
                "sent": used / 0.97,
                "arrived": used / 0.97,
                "used": used,
                "highest_seq": h,
                "stale": 0,
                "duplicate": 0,
                "reconstructed": k // 20,
                "recovered": k // 40,
                "clipped": 0,
            }
        log.log(
            "/agent/tick",
            {
                "period": k,
                "t": t_k,
                "t_consume_ns": t_ns,
                "z": z.tolist(),
                "zdot": zd.tolist(),
                "consumed": {str(j): None for j in nbrs},
                "drained": drained,
                "ledger": ledger,
                "events": {"torque_saturation": 0},
            },
            t_ns,
            sequence=k,
        )
        log.log(
            "/agent/pose",
            {
                "timestamp": {"sec": t_ns // 10**9, "nsec": t_ns % 10**9},
                "frame_id": "world",
                "pose": {
                    "position": {"x": z[0], "y": z[1], "z": z[2] if dim == 3 else 0.0},
                    "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
                },
            },
            t_ns,
        )
        n_rec += 3
        if k == n_per:
            break
        # the period's control ticks as one float64 block (agentlog.AgentLogger.state)
        nq = 7 if i == 0 else 3
        nu = 7 if i == 0 else 2
        rows = np.empty((M, 2 * nq + 3 * dim + 2 * nu))
        for m in range(M):
            t = (k * M + m) * dt_c
            em = math.exp(-t / tau)
            zz = tgt + (z0 - tgt) * em
            q = 0.1 * em + 0.01 * np.arange(nq)
            rows[m] = np.concatenate((q, q, zz, -(z0 - tgt) * em / tau, zz, q[:nu], q[:nu]))
        log.log_bytes(
            "/agent/state",
            rows.tobytes(),
            t_ns,
            sequence=k * M,
            fields={"tick0": k * M, "count": M, "t0": k * M * dt_c, "layout": layout},
        )
        n_rec += 1
        if k % 500 == 0:
            _throttle(log)
    log.log(
        "/loop/summary",
        {"event": "finished", "ticks": n_per * M + 1, "misses": 0, "ledger": {}, "events": {}},
        t0_mono + int(duration * 1e9),
    )
    log.close(timeout_s=600)
    return n_rec + 3


def _gen_netem(out: str, duration: float, scenario_json: str) -> int:
    from rpbc_dist.logs.writer import McapLog

    n_per = int(round(duration * F_N))
    chans = [(s, d) for s in range(3) for d in range(3) if s != d]
    meta = {
        "scenario": {"name": "paper", "seed": "2020", "json": scenario_json},
        "run": {"run_id": "bench", "process": "netem", "pid": "0"},
        "netem": {
            "t0_unix_ns": "1700000000000000000",
            "t0_monotonic_ns": "1999700000000",
            "clock": "log_time and t_* are netem-local monotonic time since t0",
            "channels": ",".join(f"{s}-{d}" for s, d in chans),
        },
    }
    pk = _packets()
    log = McapLog(Path(out) / "netem.mcap", metadata=meta)
    log.log("/events", {"event": "starting", "detail": "channels=6", "t_s": 0.01}, 10_000_000)
    for s_, d_ in chans:
        log.log(
            "/netem/config",
            {
                "channel": f"{s_}-{d_}",
                "src": s_,
                "dst": d_,
                "source": "scenario",
                "id": "",
                "t_s": 0.01,
                "override_json": "",
                "model_json": "{}",
            },
            10_000_000,
        )
    plans = {c: _channel_plan(*c, n_per) for c in chans}
    shift = 0.3  # netem clock = agents' run clock + 0.3 s (t0 differ by 0.3 s)
    n_rec = 0
    outs: list[tuple[float, tuple[int, int], int, float, float]] = []
    for s in range(1, n_per):
        t_in = s * T_N + shift + 0.0005
        for c in chans:
            d, lost = plans[c]
            log.log(
                "/netem/in",
                {
                    "data": pk[(s + c[0]) % 64],
                    "len": 66,
                    "src": c[0],
                    "dst": c[1],
                    "n": s - 1,
                    "t_in": t_in,
                },
                int(t_in * 1e9),
            )
            n_rec += 1
            if lost[s - 1]:
                log.log(
                    "/netem/drop",
                    {"src": c[0], "dst": c[1], "n": s - 1, "t_in": t_in, "reason": "loss"},
                    int(t_in * 1e9),
                )
                n_rec += 1
            else:
                heapq.heappush(outs, (t_in + d[s - 1], c, s - 1, t_in, d[s - 1]))
        # publish the copies that are due by now (like the scheduler)
        while outs and outs[0][0] <= t_in:
            t_out, c, n, ti, dd = heapq.heappop(outs)
            log.log(
                "/netem/out",
                {
                    "src": c[0],
                    "dst": c[1],
                    "n": n,
                    "copy": 0,
                    "t_in": ti,
                    "scheduled_s": t_out,
                    "actual_s": t_out + 2e-5,
                    "delay_s": dd + 2e-5,
                    "error_s": 2e-5,
                },
                int(t_out * 1e9),
            )
            n_rec += 1
        if s % 500 == 0:
            _throttle(log)
    log.log(
        "/events",
        {"event": "stopped", "detail": "", "t_s": duration + 1},
        int((duration + 1) * 1e9),
    )
    log.close(timeout_s=600)
    return n_rec + 8


def _job(args: tuple[str, str, float, str]) -> tuple[str, int, float]:
    kind, out, duration, sj = args
    t = time.perf_counter()
    n = (
        _gen_netem(out, duration, sj)
        if kind == "netem"
        else _gen_agent(out, int(kind), duration, sj)
    )
    return kind, n, time.perf_counter() - t


def generate(out: Path, duration: float) -> None:
    from rpbc_dist.schemas.scenario import load_scenario

    sc = load_scenario(SCENARIO)
    data = sc.model_dump(by_alias=True)
    data["duration_s"] = duration
    import json

    sj = json.dumps(data)
    out.mkdir(parents=True, exist_ok=True)
    t = time.perf_counter()
    jobs = [(k, str(out), duration, sj) for k in ("0", "netem", "1", "2")]
    with mp.get_context("fork").Pool(min(4, os.cpu_count() or 1)) as pool:
        for kind, n, dt in pool.imap_unordered(_job, jobs):
            print(
                f"  generated {'netem' if kind == 'netem' else 'agent-' + kind}: "
                f"{n} records in {dt:.1f} s"
            )
    print(f"generated {out} in {time.perf_counter() - t:.1f} s")


def real_run(out: Path, duration: float) -> None:
    cmd = [
        sys.executable,
        "-m",
        "rpbc_dist.cli",
        "run",
        str(SCENARIO),
        "--duration",
        str(duration),
        "-o",
        str(out),
        "-q",
    ]
    print("running", " ".join(cmd))
    subprocess.run(cmd, check=False, cwd=ROOT)


# ------------------------------------------------------------------------------- timing


def _timed(label: str, fn: Any, *args: Any, **kw: Any) -> tuple[Any, float, float]:
    gc.collect()
    before = _current_rss_mb()
    peak0 = _rss_mb()
    t = time.perf_counter()
    res = fn(*args, **kw)
    dt = time.perf_counter() - t
    peak = _rss_mb()
    grow = max(0.0, peak - max(peak0, before))
    print(f"  {label:<42} {dt:8.2f} s   peak RSS {peak:7.0f} MB (+{grow:.0f} MB)")
    return res, dt, peak


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=600.0, help="run length [s] (600)")
    ap.add_argument("--dir", type=Path, help="run folder (reused if it has agent-0.mcap)")
    ap.add_argument("--keep", action="store_true", help="keep the generated folder")
    ap.add_argument("--tools", action="store_true", help="also time info / recover / merge")
    ap.add_argument(
        "--tracemalloc",
        action="store_true",
        help="also measure the Python-heap peak of the analysis (slower)",
    )
    ap.add_argument(
        "--what-if",
        action="store_true",
        help="also time summary_from_logs with the cyclic GC off while reading",
    )
    ap.add_argument(
        "--real",
        action="store_true",
        help="make the folder with a real rpbc-dist run (takes --duration seconds)",
    )
    a = ap.parse_args(argv)

    tmp = None
    run_dir = a.dir
    if run_dir is None:
        tmp = Path(tempfile.mkdtemp(prefix="bench-analyze-"))
        run_dir = tmp / "run"
    if not (run_dir / "agent-0.mcap").exists():
        if a.real:
            real_run(run_dir, a.duration)
        else:
            generate(run_dir, a.duration)
    files = sorted(run_dir.glob("*.mcap"))
    total = sum(f.stat().st_size for f in files)
    print(f"run folder {run_dir}: {len(files)} files, {total / 2**20:.0f} MB")
    for f in files:
        print(f"  {f.name}: {f.stat().st_size / 2**20:.1f} MB")

    from rpbc_dist.analysis.figures import write_figures
    from rpbc_dist.analysis.logsummary import summary_from_logs

    print(f"analysis (start RSS {_current_rss_mb():.0f} MB):")
    t_all = time.perf_counter()
    (summary, audit), t_sum, _ = _timed("summary_from_logs", summary_from_logs, run_dir)
    figdir = run_dir / "figures"
    paths, t_fig, peak = _timed(
        "write_figures (audit given)", write_figures, run_dir, figdir, audit=audit
    )
    wall = time.perf_counter() - t_all
    verdict = "within" if wall <= TARGET_S else "OVER"
    print(f"  {'summary + figures':<42} {wall:8.2f} s   target {TARGET_S:.0f} s: {verdict}")
    print(f"  peak RSS of the process: {peak:.0f} MB; {len(paths)} figures in {figdir}")
    print(f"  summary: converged={summary.get('converged')}, passivity={summary.get('passivity')}")
    _, t_fig_alone, _ = _timed(
        "write_figures (computes the audit itself)", write_figures, run_dir, figdir
    )

    if a.what_if:
        try:
            gc.disable()
            _timed("summary_from_logs, gc disabled while reading", summary_from_logs, run_dir)
        finally:
            gc.enable()

    if a.tools:
        from rpbc_dist.logs.merge import merge_files
        from rpbc_dist.logs.recover import recover_file
        from rpbc_dist.logs.survey import survey

        print("tools:")
        _timed("info (survey of every file)", lambda: [survey(f) for f in files])
        torn = run_dir.parent / "torn-agent-0.mcap"
        src = run_dir / "agent-0.mcap"
        with open(src, "rb") as fi, open(torn, "wb") as fo:
            fo.write(fi.read(int(src.stat().st_size * 0.7)))
        rep, _, _ = _timed(
            "recover (torn 70 % of agent-0.mcap)",
            recover_file,
            torn,
            run_dir.parent / "recovered.mcap",
        )
        print(f"    kept {rep.messages} messages, {rep.scan.bytes_after_last_chunk} bytes lost")
        merged = run_dir.parent / "all.mcap"
        rep, _, _ = _timed("merge (whole folder, --clock log)", merge_files, [run_dir], merged)
        print(f"    {rep.messages_out} messages, {merged.stat().st_size / 2**20:.0f} MB")
        for p in (torn, run_dir.parent / "recovered.mcap", merged):
            p.unlink(missing_ok=True)

    if a.tracemalloc:
        import tracemalloc

        tracemalloc.start()
        summary_from_logs(run_dir)
        cur, peak_sum = tracemalloc.get_traced_memory()
        tracemalloc.reset_peak()
        write_figures(run_dir, figdir, audit=audit)
        cur, peak_fig = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        print(
            f"  tracemalloc peak: summary_from_logs {peak_sum / 2**20:.0f} MB, "
            f"write_figures {peak_fig / 2**20:.0f} MB"
        )

    if tmp is not None and not a.keep:
        shutil.rmtree(tmp, ignore_errors=True)
    elif tmp is not None:
        print(f"kept {run_dir}")
    _ = (t_sum, t_fig, t_fig_alone)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
