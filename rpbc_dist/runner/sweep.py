"""Robustness study (paper Fig. 6): settling time against delay bounds and against loss.

Two families of in-process runs of one scenario, in parallel over the cores:

* delay: random-walk delays in [d, d + 0.2] s (slope limit of the scenario's default delay, or
  0.5), no loss, for every d of the grid;
* loss: Bernoulli loss p for every p of the grid, delays in [0.2, 0.4] s.

Settling time alone can hide a failure of communication: a formation also "settles" when its
agents are pulled to the common output origin z_o by the local scattering terms because almost
no wave gets through.  Each run therefore also reports where the group ended up: the centroid
of the agents' final positions on the ground-plane axes, and its distance ("drift") from the
centroid of the family's reference run (its first grid value).

Writes ``sweep.csv`` (one row per run) and ``sweep.png`` (settling time and drift against both).
"""

from __future__ import annotations

import csv
import os
import sys
from collections.abc import Mapping
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from rpbc_dist.runner.sim import simulate
from rpbc_dist.schemas.network import BernoulliLoss, NoLoss, RandomWalkDelay
from rpbc_dist.schemas.scenario import Scenario, ScenarioError, parse_scenario


def parse_grid(text: str) -> list[float]:
    """'a:b:step' (inclusive of b within rounding) or 'a,b,c'."""
    try:
        if ":" in text:
            a, b, step = (float(x) for x in text.split(":"))
            if step <= 0:
                raise ValueError
            n = int(np.floor((b - a) / step + 1e-9)) + 1
            return [round(a + k * step, 10) for k in range(max(n, 0))]
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"bad grid {text!r}: use START:STOP:STEP or a,b,c") from None


def parse_sets(items: list[str]) -> dict[str, Any]:
    """``KEY=VALUE`` overrides (KEY a dotted path into the scenario document, VALUE YAML);
    raises ValueError naming the malformed item."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--set {item!r}: expected KEY=VALUE (e.g. cmm.redundancy=0)")
        try:
            out[key.strip()] = yaml.safe_load(value)
        except yaml.YAMLError as err:
            raise ValueError(f"--set {item!r}: value is not YAML: {err}") from None
    return out


def apply_sets(base: Scenario, sets: Mapping[str, Any]) -> Scenario:
    """The scenario with every override of :func:`parse_sets` applied and re-validated
    (raises ScenarioError naming the field)."""
    if not sets:
        return base
    doc = base.model_dump(by_alias=True, exclude_none=True)
    for key, value in sets.items():
        cur = doc
        parts = key.split(".")
        for part in parts[:-1]:
            nxt = cur.get(part) if isinstance(cur, dict) else None
            if nxt is None:
                nxt = cur[part] = {}
            cur = nxt
        cur[parts[-1]] = value
    s = parse_scenario(doc, source=base._source)
    return s


def _variant(base: Scenario, family: str, value: float, dmin: float, dmax: float) -> Scenario:
    if base.network.default.impairments is not None:
        raise ScenarioError(
            [
                "network.default: the sweep varies the shorthand delay/loss "
                "fields; write the default channel without impairments:"
            ]
        )
    s = base.model_copy(deep=True)
    s._source = base._source
    slope = 0.5
    if isinstance(base.network.default.delay, RandomWalkDelay):
        slope = base.network.default.delay.max_slope
    s.network.channels = {}
    if family == "delay":
        s.network.default.delay = RandomWalkDelay(min_s=value, max_s=value + 0.2, max_slope=slope)
        s.network.default.loss = NoLoss()
    else:
        s.network.default.delay = RandomWalkDelay(min_s=dmin, max_s=dmax, max_slope=slope)
        s.network.default.loss = BernoulliLoss(p=value) if value > 0 else NoLoss()
    return s


def _run_one(args: tuple[str, float, dict, float | None]) -> dict:
    family, value, data, duration = args
    s = Scenario.model_validate(data)
    res = simulate(s, duration)
    sm = res.summary
    pas = sm["passivity"]
    pos = [p[:2] for p in sm["final_positions"].values() if len(p) >= 2]
    cx, cy = (float(np.mean([p[0] for p in pos])), float(np.mean([p[1] for p in pos])))
    delivered = sum(c["delivered"] for c in sm["network"].values())
    sent = sum(c["sent"] for c in sm["network"].values())
    return {
        "family": family,
        "value": value,
        "converged": sm["converged"],
        "settling_time_s": sm["settling_time_s"],
        "final_formation_error_m": sm["final_formation_error_m"],
        "final_leader_error_m": sm["final_leader_error_m"],
        "passivity_violations": pas["violations"],
        "min_margin_j": pas["min_margin_j"],
        "credit_used_j_max": pas["credit_used_j_max"],
        "credit_exceeded": pas["credit_exceeded"],
        "port_mismatches": pas["port"]["mismatches"],
        "reconstructed": sum(c["reconstructed"] for c in sm["network"].values()),
        "delivered_fraction": delivered / sent if sent else 0.0,
        "centroid_x_m": cx,
        "centroid_y_m": cy,
        "wall_s": res.wall_s,
    }


def run_sweep(
    base: Scenario,
    out_dir: Path,
    delays: list[float],
    losses: list[float],
    duration_s: float | None = None,
    jobs: int | None = None,
    base_delay: tuple[float, float] = (0.2, 0.4),
    sets: Mapping[str, Any] | None = None,
) -> list[dict]:
    """Run both families over the grids (``sets``: :func:`parse_sets` overrides applied to
    every run first); writes ``sweep.csv`` and ``sweep.png`` into ``out_dir``."""
    base = apply_sets(base, sets or {})
    out_dir.mkdir(parents=True, exist_ok=True)
    tasks = []
    for fam, grid in (("delay", delays), ("loss", losses)):
        for v in grid:
            s = _variant(base, fam, v, *base_delay)
            tasks.append((fam, v, s.model_dump(by_alias=True), duration_s))
    jobs = jobs or os.cpu_count() or 1
    rows: list[dict] = []
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futs = [pool.submit(_run_one, t) for t in tasks]
        for n, f in enumerate(as_completed(futs), 1):
            row = f.result()
            rows.append(row)
            st = row["settling_time_s"]
            print(
                f"[{n}/{len(tasks)}] {row['family']}={row['value']:g}: "
                f"converged={row['converged']} settling="
                f"{'never' if st is None else f'{st:.2f} s'} "
                f"violations={row['passivity_violations']}",
                file=sys.stderr,
                flush=True,
            )
    rows.sort(key=lambda r: (r["family"], r["value"]))
    for fam in ("delay", "loss"):
        rr = [r for r in rows if r["family"] == fam]
        for r in rr:
            r["drift_m"] = float(
                np.hypot(
                    r["centroid_x_m"] - rr[0]["centroid_x_m"],
                    r["centroid_y_m"] - rr[0]["centroid_y_m"],
                )
            )
    with open(out_dir / "sweep.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]) if rows else ["family"])
        w.writeheader()
        w.writerows(rows)
    plot_sweep(rows, out_dir / "sweep.png", base.name, duration_s or base.duration_s)
    print(f"wrote {out_dir / 'sweep.csv'} and {out_dir / 'sweep.png'}")
    return rows


def plot_sweep(rows: list[dict], path: Path, name: str, duration: float) -> None:
    """Settling time and drift against delay and loss (one panel per family) into ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fams = [f for f in ("delay", "loss") if any(r["family"] == f for r in rows)]
    fig, axs = plt.subplots(1, max(len(fams), 1), figsize=(5.5 * max(len(fams), 1), 4))
    axs = np.atleast_1d(axs)
    for ax, fam in zip(axs, fams):
        rr = [r for r in rows if r["family"] == fam]
        x = np.array([r["value"] for r in rr]) * (100 if fam == "loss" else 1)
        y = np.array(
            [r["settling_time_s"] if r["settling_time_s"] is not None else np.nan for r in rr],
            dtype=float,
        )
        ok = np.array([r["converged"] for r in rr])
        ax.plot(x, y, "-", color="0.6", zorder=1)
        ax.scatter(x[ok], y[ok], color="tab:blue", label="converged", zorder=2)
        ax.scatter(
            x[~ok],
            np.where(np.isnan(y[~ok]), duration, y[~ok]),
            marker="x",
            color="tab:red",
            label="not converged (x at run length: never settled)",
            zorder=3,
        )
        ax.set_xlabel(
            "minimum delay [s] (window 0.2 s, no loss)"
            if fam == "delay"
            else "packet loss [%] (delay 0.2–0.4 s)"
        )
        ax.set_ylabel("settling time [s]")
        ax.grid(alpha=0.3)
        ax2 = ax.twinx()
        ax2.plot(
            x,
            [1000 * r["drift_m"] for r in rr],
            "s--",
            color="tab:green",
            ms=3,
            label=f"drift of the group's centroid vs {fam}={rr[0]['value']:g}",
        )
        ax2.set_ylabel("drift [mm]", color="tab:green")
        h1, l1 = ax.get_legend_handles_labels()
        h2, l2 = ax2.get_legend_handles_labels()
        ax.legend(h1 + h2, l1 + l2, fontsize=7, loc="upper left")
    fig.suptitle(f"{name}: robustness (settling = last time max formation error > 0.02 m)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
