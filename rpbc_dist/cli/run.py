"""``rpbc-dist run SCENARIO``: the distributed experiment on this machine, one process each."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from rpbc_dist.cli.common import (
    EXIT_FAIL,
    EXIT_INVALID,
    EXIT_OK,
    default_run_dir,
    load_scenario_or_exit,
    print_error,
    print_loop_lines,
    print_summary,
)
from rpbc_dist.cli.live import (
    add_live_port_option,
    live_available,
    live_port_problem,
    missing_live_message,
)
from rpbc_dist.runtime.launcher import run_experiment


def cmd_run(args: argparse.Namespace) -> int:
    """Run the experiment; exit 0 if the formation converged, else 1."""
    s = load_scenario_or_exit(args.scenario)
    if args.live is not None:
        problem = live_port_problem(args.live_host, args.live) if live_available() else None
        if not live_available() or problem:
            print_error("run", problem or missing_live_message())
            return EXIT_INVALID
    out = Path(args.output) if args.output else default_run_dir(s, "run")
    summary, audit = run_experiment(
        Path(args.scenario),
        s,
        out,
        duration_s=args.duration,
        run_id=args.run,
        live=not args.quiet,
        live_port=args.live,
        live_host=args.live_host,
    )
    print_summary(summary)
    print_loop_lines(summary)
    for p in audit["problems"]:
        print(f"audit: {p}", file=sys.stderr)
    if summary.get("agents_died"):
        print(f"agents that died: {summary['agents_died']}", file=sys.stderr)
    print(f"wrote {out / 'summary.json'}")
    return EXIT_OK if summary["converged"] else EXIT_FAIL


def add_commands(subparsers: Any) -> None:
    """Register ``run``."""
    run = subparsers.add_parser("run", help="run the distributed experiment on this machine")
    run.add_argument("scenario")
    run.add_argument("--duration", type=float, help="override duration_s [s]")
    run.add_argument("-o", "--output", help="run folder (default runs/<name>-run-<time>)")
    run.add_argument("--run", help="run id (default <name>-<time>-<pid>)")
    run.add_argument("-q", "--quiet", action="store_true", help="no live status")
    add_live_port_option(run, "the run")
    run.set_defaults(func=cmd_run)
