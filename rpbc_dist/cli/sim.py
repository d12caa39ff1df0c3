"""``rpbc-dist sim SCENARIO``: every agent in one process, in virtual time."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from rpbc_dist.cli.common import (
    EXIT_FAIL,
    EXIT_OK,
    default_run_dir,
    load_scenario_or_exit,
    print_summary,
)
from rpbc_dist.runner.sim import ENGINES, run_sim


def cmd_sim(args: argparse.Namespace) -> int:
    """Run the scenario in-process; exit 0 if the formation converged, else 1."""
    s = load_scenario_or_exit(args.scenario)
    out = Path(args.output) if args.output else default_run_dir(s, "sim")
    res = run_sim(
        s,
        out,
        duration_s=args.duration,
        progress=not args.quiet,
        mcap=not args.no_mcap,
        engine=args.engine,
    )
    print_summary(res.summary)
    print(f"wrote {out / 'summary.json'} ({res.summary['duration_s'] / res.wall_s:.1f}x real time)")
    return EXIT_OK if res.summary["converged"] else EXIT_FAIL


def add_commands(subparsers: Any) -> None:
    """Register ``sim``."""
    sm = subparsers.add_parser("sim", help="run a scenario in-process, in virtual time")
    sm.add_argument("scenario")
    sm.add_argument("-o", "--output", help="run folder (default runs/<name>-sim-<time>)")
    sm.add_argument("--duration", type=float, help="override duration_s [s]")
    sm.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    sm.add_argument(
        "--no-mcap",
        action="store_true",
        help="do not write the MCAP logs (faster; summary.json is the same)",
    )
    sm.add_argument(
        "--engine",
        choices=ENGINES,
        default="auto",
        help="auto (default): the vector engine when it takes the run (point masses, quadratic "
        "coupling), else per-agent; both give the same results and logs to the bit",
    )
    sm.set_defaults(func=cmd_sim)
