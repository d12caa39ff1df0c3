"""Merge the three sweeps of the plant-mismatch study of ``paper.yaml`` into
``docs/figures/mismatch_paper.{csv,png}`` (README, "Plants that differ from the model").

Usage: ``python docs/figures/mismatch_paper.py CTRL_DIR ROBOT_DIR ALL_DIR`` with the output
folders of the three ``rpbc-dist sweep`` commands given in the README.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

from rpbc_dist.runner.sweep import read_sweep_csv
from rpbc_dist.runner.sweep_plot import plot_sweep

HERE = Path(__file__).resolve().parent
SUFFIX = {1: " (robot gravity)", 2: " (all: robot gravity, 0.5 kg, ...)"}


def main(dirs: list[str]) -> None:
    """Read, relabel, write the CSV and draw the PNG."""
    rows: list[dict] = []
    for k, d in enumerate(dirs):
        for r in read_sweep_csv(Path(d) / "sweep.csv"):
            r["family"] = str(r["family"]) + SUFFIX.get(k, "")
            rows.append(r)
    with open(HERE / "mismatch_paper.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    plot_sweep(rows, HERE / "mismatch_paper.png", "paper: plant mismatch", 40.0, cols=4)
    print(f"wrote {HERE / 'mismatch_paper.csv'} and .png ({len(rows)} rows)")


if __name__ == "__main__":
    main(sys.argv[1:])
