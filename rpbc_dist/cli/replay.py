"""``rpbc-dist replay RUN_DIR --agent N``: re-execute one agent from its log and compare."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from rpbc_dist.analysis.replay import ReplayError, replay
from rpbc_dist.cli.common import EXIT_FAIL, EXIT_INVALID, EXIT_OK, print_error


def cmd_replay(args: argparse.Namespace) -> int:
    """Replay; exit 0 if it reproduces the log exactly, 1 if not, 2 on unusable input."""
    try:
        res = replay(
            Path(args.run_dir),
            args.agent,
            until_s=args.until,
            out_mcap=Path(args.out) if args.out else None,
        )
    except (ReplayError, FileNotFoundError) as err:
        print_error("replay", err)
        return EXIT_INVALID
    print(
        f"agent {res.agent}: replayed {res.ticks} control ticks, {res.periods} network ticks "
        f"(t = 0 .. {res.t_end:.3f} s)"
    )
    for f, d in res.per_field.items():
        print(f"  max |{f} - logged| = {d!r}")
    print(f"max absolute difference: {res.max_abs_diff!r}")
    if args.out:
        print(f"wrote {args.out}")
    return EXIT_OK if res.max_abs_diff == 0.0 else EXIT_FAIL


def add_commands(subparsers: Any) -> None:
    """Register ``replay``."""
    rp = subparsers.add_parser("replay", help="re-execute one agent from its log and compare")
    rp.add_argument("run_dir")
    rp.add_argument("--agent", type=int, required=True)
    rp.add_argument("--until", type=float, help="stop after this run time [s]")
    rp.add_argument("--out", help="write the replayed trajectory to this MCAP file")
    rp.set_defaults(func=cmd_replay)
