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
    print_loop_lines,
    print_summary,
)
from rpbc_dist.runtime.experiment import run_experiment


def cmd_run(args: argparse.Namespace) -> int:
    """Run the experiment; exit 0 if the formation converged, else 1."""
    s = load_scenario_or_exit(args.scenario)
    out = Path(args.output) if args.output else default_run_dir(s, "run")
    try:
        restart = parse_restart(args.restart)
    except ValueError as err:
        print(f"rpbc-dist run: --restart: {err}", file=sys.stderr)
        return EXIT_INVALID
    summary, audit = run_experiment(
        Path(args.scenario),
        s,
        out,
        duration_s=args.duration,
        run_id=args.run,
        live=not args.quiet,
        restart=restart,
        router_login=not args.open_router,
        rt_priority=args.rt_priority,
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
    run.add_argument(
        "--restart",
        default="no",
        metavar="POLICY",
        help="no (default) | on-failure[:N]: restart an agent that fails, N times at most "
        "(default 3), to rejoin the run (like systemd's Restart=)",
    )
    run.add_argument(
        "--rt-priority",
        type=int,
        default=None,
        help="SCHED_FIFO priority of the agents' control threads (0: normal scheduling; "
        "default: the agent's own, 10)",
    )
    run.add_argument(
        "--open-router",
        action="store_true",
        help="let any local process connect to the router (no login, no access control); "
        "packets and commands are still authenticated (tests)",
    )
    run.set_defaults(func=cmd_run)


def parse_restart(text: str) -> int:
    """How many restarts per agent a ``--restart`` policy allows: no → 0,
    on-failure → 3, on-failure:N → N."""
    if text == "no":
        return 0
    head, _, n = text.partition(":")
    if head != "on-failure":
        raise ValueError(f"{text!r}: expected no, on-failure or on-failure:N")
    if not n:
        return 3
    if not n.isdigit():
        raise ValueError(f"{text!r}: N must be a whole number")
    return int(n)
