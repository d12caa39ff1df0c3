"""Sub-commands of the distributed runtime: router, agent, netem, netem-set, run."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def _router(args: argparse.Namespace) -> int:
    from rpbc_dist import router

    return router.main(args.router_argv)


def _run(args: argparse.Namespace) -> int:
    from rpbc_dist.cli import _default_run_dir, _load, _print_summary
    from rpbc_dist.launcher import run_experiment

    s = _load(args.scenario)
    out = Path(args.output) if args.output else _default_run_dir(s, "run")
    summary, audit = run_experiment(Path(args.scenario), s, out, duration_s=args.duration,
                                    run_id=args.run, live=not args.quiet)
    _print_summary(summary)
    for name, lp in summary.get("loop", {}).items():
        print(f"agent {name}: lateness p50 {lp['lateness_p50_us']} us, p99 "
              f"{lp['lateness_p99_us']} us, misses {lp['misses']}")
    for p in audit["problems"]:
        print(f"audit: {p}", file=sys.stderr)
    if summary.get("agents_died"):
        print(f"agents that died: {summary['agents_died']}", file=sys.stderr)
    print(f"wrote {out / 'summary.json'}")
    return 0 if summary["converged"] else 1


def add_commands(sub) -> None:
    from rpbc_dist.agent_proc.process import add_agent_parser

    r = sub.add_parser("router", help="run the Zenoh router (a Python session in router mode)",
                       add_help=False)
    r.add_argument("router_argv", nargs=argparse.REMAINDER,
                   help="--listen ENDPOINT [-o DIR] [-v] (see rpbc-dist router --help)")
    r.set_defaults(func=_router)

    add_agent_parser(sub)

    try:
        from rpbc_dist.netem import process as netem_process

        netem_process.add_netem_parser(sub)
        netem_process.add_netem_set_parser(sub)
    except ImportError:  # pragma: no cover - netem process module not installed
        pass

    run = sub.add_parser("run", help="run the distributed experiment on this machine")
    run.add_argument("scenario")
    run.add_argument("--duration", type=float, help="override duration_s [s]")
    run.add_argument("-o", "--output", help="run folder (default runs/<name>-run-<time>)")
    run.add_argument("--run", help="run id (default <name>-<time>-<pid>)")
    run.add_argument("-q", "--quiet", action="store_true", help="no live status")
    run.set_defaults(func=_run)


__all__ = ["add_commands", "json"]
