"""``rpbc-dist router``: the run's Zenoh router (a Python session in router mode)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from rpbc_dist.cli.common import EXIT_INVALID, print_error
from rpbc_dist.runtime.realtime import realtime_process
from rpbc_dist.runtime.router import DEFAULT_LISTEN, serve_router
from rpbc_dist.runtime.session import DEFAULT_LEASE_MS


def cmd_router(args: argparse.Namespace) -> int:
    """Serve until SIGINT / SIGTERM; exit 2 if the router cannot start (e.g. port in use)."""
    if args.rt_priority > 0:
        print(f"rpbc-dist router: scheduling {realtime_process(args.rt_priority)}", file=sys.stderr)
    try:
        return serve_router(
            args.listen,
            args.out,
            lease_ms=args.lease_ms,
            verbose=args.verbose,
            parent_pid=args.parent_pid,
        )
    except RuntimeError as exc:
        print_error("router", exc)
        return EXIT_INVALID


def add_commands(subparsers: Any) -> None:
    """Register ``router``."""
    p = subparsers.add_parser(
        "router",
        help="run the Zenoh router (a Python session in router mode)",
        description="The run's Zenoh router: a Python session in router mode (no ``zenohd`` "
        "binary needed).",
    )
    p.add_argument(
        "--listen",
        default=DEFAULT_LISTEN,
        help=f"Zenoh endpoint to listen on (default {DEFAULT_LISTEN}: free port)",
    )
    p.add_argument(
        "-o", "--out", type=Path, default=None, help="directory for router.mcap (presence events)"
    )
    p.add_argument(
        "--lease-ms",
        type=int,
        default=DEFAULT_LEASE_MS,
        help=f"announced lease in ms (default {DEFAULT_LEASE_MS})",
    )
    p.add_argument("-v", "--verbose", action="store_true", help="log presence events to stderr")
    p.add_argument(
        "--parent-pid",
        type=int,
        help="stop when this process (the launcher that started the router) is gone",
    )
    p.add_argument(
        "--rt-priority",
        type=int,
        default=0,
        help="SCHED_FIFO priority of all the router's threads (default 0: normal scheduling; "
        "needs root or CAP_SYS_NICE, else falls back to normal and says so)",
    )
    p.set_defaults(func=cmd_router)
