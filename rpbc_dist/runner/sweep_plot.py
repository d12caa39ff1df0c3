"""The sweep figure: one panel per family, settling time against the swept value.

Markers on the settling-time axis (left):

* converged — blue dot at the settling time;
* settled but not converged (formation error below 0.02 m at the end, the strict bounds of
  docs/design.md §1.6 not met) — orange triangle at the settling time;
* never settled (formation error above 0.02 m at the end of the run) — red cross **at the run
  length** (the axis always reaches it then).

With several seeds the markers are the medians and the bars span min–max over seeds.  Right
axis: for the network families (``delay``, ``loss``) the drift of the group's centroid [mm];
for the other families the final formation and leader errors [mm] (log scale).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["markers", "plot_sweep"]


def _x(rows: list[dict], fam: str) -> tuple[np.ndarray, list[str] | None]:
    vals = [r["value"] for r in rows]
    try:
        x = np.array([float(v) for v in vals]) * (100 if fam == "loss" else 1)
        return x, None
    except (TypeError, ValueError):
        return np.arange(len(vals), dtype=float), [str(v) for v in vals]


def markers(rows: list[dict], duration: float) -> dict[str, list[tuple[int, float]]]:
    """Which row is drawn as what, at which settling-time y [s]: ``converged``, ``settled``
    (not converged) and ``never`` (never settled: at ``duration``); (row index, y) pairs."""
    out: dict[str, list[tuple[int, float]]] = {"converged": [], "settled": [], "never": []}
    for n, r in enumerate(rows):
        st = r["settling_time_s"]
        if st is None or st == "":
            out["never"].append((n, float(duration)))
        elif r["converged"]:
            out["converged"].append((n, float(st)))
        else:
            out["settled"].append((n, float(st)))
    return out


def _spread(rows: list[dict], name: str, duration: float) -> np.ndarray | None:
    """(2, n) distances of min and max below/above the median, or None with one seed."""
    if f"{name}_min" not in rows[0]:
        return None
    med = np.array([duration if r[name] is None else r[name] for r in rows], dtype=float)
    lo = np.array([duration if r[f"{name}_min"] is None else r[f"{name}_min"] for r in rows])
    hi = np.array([duration if r[f"{name}_max"] is None else r[f"{name}_max"] for r in rows])
    return np.vstack([np.maximum(med - lo, 0.0), np.maximum(hi - med, 0.0)])


def _right_axis(ax, fam: str, rows: list[dict], x: np.ndarray) -> None:
    ax2 = ax.twinx()
    if fam in ("delay", "loss"):
        ax2.plot(
            x,
            [1000 * r["drift_m"] for r in rows],
            "s--",
            color="tab:green",
            ms=3,
            label=f"drift of the group's centroid vs {fam}={rows[0]['value']}",
        )
        ax2.set_ylabel("drift [mm]", color="tab:green")
    else:
        for name, color, label in (
            ("final_formation_error_m", "tab:green", "final formation error"),
            ("final_leader_error_m", "tab:purple", "final leader error"),
        ):
            y = np.maximum([1000 * r[name] for r in rows], 1e-7)
            ax2.plot(x, y, "s--", color=color, ms=3, label=label)
            if f"{name}_min" in rows[0]:
                lo = np.maximum([1000 * r[f"{name}_min"] for r in rows], 1e-7)
                hi = np.maximum([1000 * r[f"{name}_max"] for r in rows], 1e-7)
                ax2.fill_between(x, lo, hi, color=color, alpha=0.15)
        ax2.set_yscale("log")
        ax2.set_ylabel("final error [mm]")
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, fontsize=6, loc="lower right", framealpha=0.6)


def _panel(ax, fam: str, rows: list[dict], duration: float) -> dict:
    x, labels = _x(rows, fam)
    mk = markers(rows, duration)
    y = np.array([np.nan if r["settling_time_s"] is None else r["settling_time_s"] for r in rows])
    ax.plot(x, y, "-", color="0.6", zorder=1)
    err = _spread(rows, "settling_time_s", duration)
    if err is not None:
        yy = np.where(np.isnan(y), duration, y)
        ax.errorbar(x, yy, yerr=err, fmt="none", ecolor="0.5", capsize=2, zorder=1)
    styles = {
        "converged": dict(color="tab:blue", marker="o", label="converged"),
        "settled": dict(color="tab:orange", marker="^", label="settled, not converged"),
        "never": dict(
            color="tab:red", marker="x", label=f"never settled (at run length {duration:g} s)"
        ),
    }
    for kind, pts in mk.items():
        if pts:
            idx = [n for n, _ in pts]
            ax.scatter(x[idx], [v for _, v in pts], zorder=3, **styles[kind])
    tops = [v for pts in mk.values() for _, v in pts]
    if err is not None:
        tops += list(np.where(np.isnan(y), duration, y) + err[1])
    ax.set_ylim(0.0, 1.2 * max(tops) if tops else 1.0)  # room above the markers
    if labels is not None:
        ax.set_xticks(x, labels)
    if fam == "delay":
        ax.set_xlabel("minimum delay [s] (window 0.2 s, no loss)")
    elif fam == "loss":
        ax.set_xlabel("packet loss [%] (delay 0.2–0.4 s)")
    else:
        ax.set_xlabel(fam)
    ax.set_ylabel("settling time [s]")
    ax.grid(alpha=0.3)
    _right_axis(ax, fam, rows, x)
    drawn = {k: [(float(x[n]), v) for n, v in pts] for k, pts in mk.items()}
    drawn["line"] = [(float(a), float(b)) for a, b in zip(x, y, strict=True)]
    return drawn


def _value_key(row: dict) -> tuple[int, float]:
    """Order of a family's points along its axis: numbers ascending (a grid given as
    1.0,0.8,0.9 is drawn left to right), other values as given."""
    v = row["value"]
    return (0, float(v)) if isinstance(v, int | float) and not isinstance(v, bool) else (1, 0.0)


def plot_sweep(
    rows: list[dict], path: Path, name: str, duration: float, cols: int = 3
) -> dict[str, dict]:
    """One panel per family (``cols`` per row) into ``path``; returns per family the (x, y) of
    every marker kind (see :func:`markers`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fams = list(dict.fromkeys(r["family"] for r in rows))
    n = max(len(fams), 1)
    cols = min(n, cols)
    nrows = -(-n // cols)
    fig, axs = plt.subplots(nrows, cols, figsize=(5.5 * cols, 4 * nrows), squeeze=False)
    drawn = {}
    for ax, fam in zip(axs.flat, fams):
        mine = sorted((r for r in rows if r["family"] == fam), key=_value_key)
        drawn[fam] = _panel(ax, fam, mine, duration)
    for ax in list(axs.flat)[len(fams) :]:
        ax.set_visible(False)
    seeds = int(rows[0].get("seeds", 1)) if rows else 1
    fig.suptitle(
        f"{name}: settling = last time max formation error > 0.02 m"
        + (f"; median and min–max over {seeds} seeds" if seeds > 1 else "")
    )
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 0.97))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return drawn
