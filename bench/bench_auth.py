"""What packet authentication costs: per packet in-process, and in real agent loops.

Usage: ``python bench/bench_auth.py [--duration S] [--reps N]``.  Prints, measured in one run:

1. the cost of :func:`encode` + :func:`decode` of one full wave packet (dim 2 and 3, R = 16)
   with HMAC-SHA256 (sign + verify with the channel's key) and without, interleaved in blocks
   so that machine noise hits both alike: min / median / max over the blocks, and the ratio;
2. the deadline misses and loop lateness of the paper experiment's real agent processes
   (``rpbc-dist run``: local router with login, netem) with authenticated packets and with
   ``--no-packet-auth``, alternating, ``--reps`` runs each.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from rpbc_dist.runtime.experiment import run_experiment
from rpbc_dist.schemas.packet import WavePacket, channel_key, decode, encode, run_tag

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "rpbc_dist" / "data" / "scenarios" / "paper.yaml"


def packet_costs(dim: int, blocks: int = 30, block: int = 2000) -> dict[bool, list[float]]:
    """µs per encode + decode of one packet, with (True) and without (False) the HMAC."""
    tag = run_tag("bench")
    key = channel_key(b"s" * 32, "bench", 0, 1)
    waves = np.random.default_rng(0).normal(size=(17, dim)) * 0.1
    e_cum = float(0.5 * np.sum(waves**2) * 0.01)
    pkt = WavePacket(tag, 0, 1, 1, 100, 0, 100, e_cum, waves)
    cost: dict[bool, list[float]] = {True: [], False: []}
    for b in range(blocks):
        for auth in (True, False) if b % 2 == 0 else (False, True):
            k = key if auth else None
            t0 = time.perf_counter()
            for _ in range(block):
                raw = encode(pkt, k)
                decode(raw, run_tag=tag, src=0, dst=1, dim=dim, period_s=0.01, key=k)
            cost[auth].append((time.perf_counter() - t0) / block * 1e6)
    return cost


def _mmm(xs: list[float], fmt: str = "{:.2f}") -> str:
    return "/".join(fmt.format(v) for v in (min(xs), statistics.median(xs), max(xs)))


def loop_runs(duration: float, reps: int) -> dict[bool, list[dict]]:
    """The per-agent loop figures of ``reps`` paper runs with and without packet auth."""
    from rpbc_dist.schemas.scenario import load_scenario

    scenario = load_scenario(PAPER)
    ids = scenario.ids
    out: dict[bool, list[dict]] = {True: [], False: []}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(reps):
            for auth in (True, False) if r % 2 == 0 else (False, True):
                args = {} if auth else {i: ["--no-packet-auth"] for i in ids}
                res, _audit = run_experiment(
                    PAPER,
                    scenario,
                    Path(tmp) / f"run-{r}-{int(auth)}",
                    duration_s=duration,
                    live=False,
                    agent_args=args,
                )
                if not res["converged"]:
                    print(f"  (run {r + 1}, auth={auth}: not converged in {duration:g} s)")
                out[auth].append(res["loop"])
                print(f"  rep {r + 1}: auth={'on ' if auth else 'off'} done", flush=True)
    return out


def main() -> None:
    """Print both tables."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=40.0, help="run length [s]")
    ap.add_argument("--reps", type=int, default=3, help="runs per variant")
    ap.add_argument("--no-runs", action="store_true", help="only the in-process figures")
    a = ap.parse_args()
    print("1. encode + decode of one packet (R = 16), µs, min/median/max over 30 blocks")
    print(f"{'dim':>4} {'with HMAC':>22} {'without':>22} {'ratio (median)':>16}")
    for dim in (2, 3):
        c = packet_costs(dim)
        ratio = statistics.median(c[True]) / statistics.median(c[False])
        print(f"{dim:>4} {_mmm(c[True]):>22} {_mmm(c[False]):>22} {ratio:>16.2f}")
    if a.no_runs:
        return
    print(f"\n2. paper experiment, {a.duration:g} s runs, {a.reps} per variant (alternating)")
    runs = loop_runs(a.duration, a.reps)
    print(f"{'agent':>6} {'misses % (auth on)':>24} {'misses % (off)':>24} {'p99 µs on':>20}")
    for aid in sorted(runs[True][0], key=int):
        on = [100 * float(r[aid]["miss_fraction"]) for r in runs[True]]
        off = [100 * float(r[aid]["miss_fraction"]) for r in runs[False]]
        p99 = [float(r[aid]["lateness_p99_us"]) for r in runs[True]]
        p99_off = [float(r[aid]["lateness_p99_us"]) for r in runs[False]]
        print(
            f"{aid:>6} {_mmm(on, '{:.2f}'):>24} {_mmm(off, '{:.2f}'):>24} "
            f"{_mmm(p99, '{:.0f}'):>20}  (off {_mmm(p99_off, '{:.0f}')})"
        )


if __name__ == "__main__":
    main()
