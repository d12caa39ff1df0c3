"""Sub-commands of the distributed runtime: router, agent, netem, netem-set, run."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def _router(args: argparse.Namespace) -> int:
    from rpbc_dist.runtime import router

    return router.main(args.router_argv)


def _run(args: argparse.Namespace) -> int:
    from rpbc_dist.cli import _default_run_dir, _load, _print_summary
    from rpbc_dist.runtime.launcher import run_experiment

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


def _analyze(args: argparse.Namespace) -> int:
    from rpbc_dist.analysis.logsummary import summary_from_logs
    from rpbc_dist.cli import _print_summary
    from rpbc_dist.runner.summary import write_json

    run_dir = Path(args.run_dir)
    if not run_dir.is_dir():
        print(f"rpbc-dist analyze: {run_dir} is not a folder", file=sys.stderr)
        return 2
    out = Path(args.output) if args.output else run_dir / "analysis"
    out.mkdir(parents=True, exist_ok=True)
    try:
        summary, audit = summary_from_logs(run_dir)
    except FileNotFoundError as err:
        print(f"rpbc-dist analyze: {err}", file=sys.stderr)
        return 2
    write_json(out / "summary.json", summary)
    _print_summary(summary)
    live_path = run_dir / "summary.json"
    if live_path.exists():
        live = json.loads(live_path.read_text())
        skip = {"runner", "loop", "agents_missing", "processes", "agents_died", "interrupted"}
        diff = [k for k in live if k not in skip and k in summary and live[k] != summary[k]]
        print("agrees with the live summary" if not diff else
              f"differs from the live summary in: {', '.join(diff)}")
    figs: list[Path] = []
    if not args.no_figures:
        try:
            from rpbc_dist.analysis.figures import write_figures
        except ImportError:
            write_figures = None
        if write_figures is not None:
            figs = write_figures(run_dir, out, audit=audit)
    for f in figs:
        print(f"figure: {f}")
    print(f"wrote {out / 'summary.json'}")
    failed = False
    if summary["passivity"]["violations"]:
        print(f"PASSIVITY VIOLATION: {summary['passivity']['violations']} ticks with "
              f"E_used > E_sent (min margin {summary['passivity']['min_margin_j']:g} J)",
              file=sys.stderr)
        failed = True
    for p in audit["problems"]:
        print(f"audit: {p}", file=sys.stderr)
        failed = True
    if args.check and failed:
        return 1
    return 0


def _replay(args: argparse.Namespace) -> int:
    from rpbc_dist.analysis.replay import ReplayError, replay

    try:
        res = replay(Path(args.run_dir), args.agent, until_s=args.until,
                     out_mcap=Path(args.out) if args.out else None)
    except (ReplayError, FileNotFoundError) as err:
        print(f"rpbc-dist replay: {err}", file=sys.stderr)
        return 2
    print(f"agent {res.agent}: replayed {res.ticks} control ticks, {res.periods} network ticks "
          f"(t = 0 .. {res.t_end:.3f} s)")
    for f, d in res.per_field.items():
        print(f"  max |{f} - logged| = {d!r}")
    print(f"max absolute difference: {res.max_abs_diff!r}")
    if args.out:
        print(f"wrote {args.out}")
    return 0 if res.max_abs_diff == 0.0 else 1


def add_commands(sub) -> None:
    from rpbc_dist.runtime.agent import add_agent_parser

    r = sub.add_parser("router", help="run the Zenoh router (a Python session in router mode)",
                       add_help=False)
    r.add_argument("router_argv", nargs=argparse.REMAINDER,
                   help="--listen ENDPOINT [-o DIR] [-v] (see rpbc-dist router --help)")
    r.set_defaults(func=_router)

    add_agent_parser(sub)

    try:
        from rpbc_dist.runtime import netem as netem_process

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

    an = sub.add_parser("analyze", help="summary, passivity audit and figures from MCAP logs")
    an.add_argument("run_dir")
    an.add_argument("-o", "--output", help="output folder (default RUN_DIR/analysis)")
    an.add_argument("--check", action="store_true",
                    help="exit 1 on a passivity violation or on missing data")
    an.add_argument("--no-figures", action="store_true")
    an.set_defaults(func=_analyze)

    rp = sub.add_parser("replay", help="re-execute one agent from its log and compare")
    rp.add_argument("run_dir")
    rp.add_argument("--agent", type=int, required=True)
    rp.add_argument("--until", type=float, help="stop after this run time [s]")
    rp.add_argument("--out", help="write the replayed trajectory to this MCAP file")
    rp.set_defaults(func=_replay)

    for mod in ("rpbc_dist.cli.mcap", "rpbc_dist.runtime.multihost", "rpbc_dist.runtime.deploy"):
        try:
            module = __import__(mod, fromlist=["add_commands"])
        except ImportError:
            continue
        module.add_commands(sub)


