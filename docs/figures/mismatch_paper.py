r"""Merge the three sweeps of the plant-mismatch study of ``paper.yaml`` into
``docs/figures/mismatch_paper.{csv,png}`` (README, "Plants that differ from the model").

Usage: ``python docs/figures/mismatch_paper.py CTRL_DIR ROBOT_DIR ALL_DIR`` with the output
folders of the three ``rpbc-dist sweep`` commands (40 s, 3 seeds; 171 runs, ≈ 12 min on 2 cores)::

    rpbc-dist sweep paper --duration 40 --seeds 3 -o ctrl \
      --vary plant.payload_kg=0,0.25,0.5,0.75,1.0 \
      --vary plant.mass_scale=1.0,0.8,0.9,1.1,1.2 \
      --vary plant.viscous_friction=0,0.1,0.3,1.0 \
      --vary plant.coulomb_friction=0,0.1,0.3,0.6,1.0 \
      --vary plant.torque_noise_std=0,0.05,0.1,0.2,0.5 \
      --vary plant.encoder_noise_std=0,1e-5,1e-4,1e-3 \
      --vary plant.velocity_noise_std=0,1e-4,1e-3,1e-2 \
      --vary plant.actuation_delay_ticks=0,1,2,5 \
      --vary 'agents[kind=diff_drive].plant.wheel_lag_s=0,0.02,0.05,0.1' \
      --vary 'agents[kind=diff_drive].plant.slip=0,0.1,0.2,0.3'
    rpbc-dist sweep paper --duration 40 --seeds 3 -o robot \
      --set plant.gravity_compensation=robot \
      --vary plant.payload_kg=0,0.25,0.5,0.75,1.0 \
      --vary plant.mass_scale=1.0,0.8,0.9,1.1,1.2
    rpbc-dist sweep paper --duration 40 --seeds 3 -o all \
      --set plant.gravity_compensation=robot --set plant.payload_kg=0.5 \
      --set plant.mass_scale=1.1 --set plant.viscous_friction=0.3 \
      --set plant.torque_noise_std=0.05 --set plant.encoder_noise_std=1e-4 \
      --set plant.actuation_delay_ticks=1 \
      --set 'agents[kind=diff_drive].plant.wheel_lag_s=0.02' \
      --set 'agents[kind=diff_drive].plant.slip=0.1' \
      --vary plant.coulomb_friction=0,0.3,0.6

then ``python docs/figures/mismatch_paper.py ctrl robot all``.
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
