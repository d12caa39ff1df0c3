"""The ``rpbc-dist`` command line.

Exit status: 0 success, 1 the run finished but did not converge / a check failed, 2 invalid
input (scenario file or arguments), 3 data was lost (``recover``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from rpbc_dist.schemas.scenario import Scenario, ScenarioError, load_scenario

EXIT_INVALID = 2


def load_or_report(path: str) -> Scenario | None:
    """The scenario at ``path``, or None after printing one line per problem to stderr."""
    try:
        return load_scenario(path)
    except ScenarioError as err:
        for line in err.problems:
            print(f"{path}: {line}", file=sys.stderr)
        return None


def _load(path: str) -> Scenario:
    s = load_or_report(path)
    if s is None:
        raise SystemExit(EXIT_INVALID)
    return s


def _default_run_dir(s: Scenario, kind: str) -> Path:
    import time

    return Path("runs") / f"{s.name}-{kind}-{time.strftime('%Y%m%d-%H%M%S')}"


def cmd_validate(args: argparse.Namespace) -> int:
    s = _load(args.file)
    n_edges = len(s.edges())
    print(
        f"{args.file}: ok — {len(s.agents)} agents, {n_edges} edges, "
        f"{len(s.directed_channels())} directed channels, {s.duration_s:g} s"
    )
    return 0


def cmd_schema(args: argparse.Namespace) -> int:
    print(json.dumps(Scenario.model_json_schema(by_alias=True), indent=2))
    return 0


def _print_summary(summary: dict) -> None:
    keys = (
        "converged",
        "settling_time_s",
        "final_formation_error_m",
        "final_leader_error_m",
        "final_coop_speed_max",
        "passivity",
    )
    for k in keys:
        print(f"{k}: {json.dumps(summary.get(k))}")


def cmd_sim(args: argparse.Namespace) -> int:
    from rpbc_dist.runner.sim import run_sim

    s = _load(args.scenario)
    out = Path(args.output) if args.output else _default_run_dir(s, "sim")
    res = run_sim(s, out, duration_s=args.duration, progress=not args.quiet,
                  mcap=not args.no_mcap)
    _print_summary(res.summary)
    print(f"wrote {out / 'summary.json'} ({res.summary['duration_s'] / res.wall_s:.1f}x real time)")
    return 0 if res.summary["converged"] else 1


def cmd_sweep(args: argparse.Namespace) -> int:
    from rpbc_dist.runner.sweep import parse_grid, run_sweep

    s = _load(args.scenario)
    out = Path(args.output) if args.output else _default_run_dir(s, "sweep")
    try:
        delays = parse_grid(args.delays) if args.delays else []
        losses = parse_grid(args.losses) if args.losses else []
    except ValueError as err:
        print(f"rpbc-dist sweep: {err}", file=sys.stderr)
        return EXIT_INVALID
    run_sweep(
        s, out, delays=delays, losses=losses, duration_s=args.duration, jobs=args.jobs,
        base_delay=(args.loss_delay_min, args.loss_delay_max),
    )
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="rpbc-dist",
        description="Passive cooperative control of heterogeneous robots over delayed, "
        "lossy networks (r-passivity + wave variables + CMM).",
    )
    sub = p.add_subparsers(dest="command", required=True)

    v = sub.add_parser("validate", help="check a scenario file")
    v.add_argument("file")
    v.set_defaults(func=cmd_validate)

    sc = sub.add_parser("schema", help="print the JSON Schema of the scenario format")
    sc.set_defaults(func=cmd_schema)

    sm = sub.add_parser("sim", help="run a scenario in-process, in virtual time")
    sm.add_argument("scenario")
    sm.add_argument("-o", "--output", help="run folder (default runs/<name>-sim-<time>)")
    sm.add_argument("--duration", type=float, help="override duration_s [s]")
    sm.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    sm.add_argument("--no-mcap", action="store_true",
                    help="do not write the MCAP logs (faster; summary.json is the same)")
    sm.set_defaults(func=cmd_sim)

    sw = sub.add_parser("sweep", help="robustness study over delay bounds and loss (Fig. 6)")
    sw.add_argument("scenario")
    sw.add_argument(
        "--delays",
        help="delay lower bounds [s] as START:STOP:STEP or a,b,c; each run uses "
        "[d, d + 0.2] s random-walk delays without loss",
    )
    sw.add_argument("--losses", help="loss probabilities as START:STOP:STEP or a,b,c")
    sw.add_argument("--loss-delay-min", type=float, default=0.2)
    sw.add_argument("--loss-delay-max", type=float, default=0.4)
    sw.add_argument("--duration", type=float, help="override duration_s [s]")
    sw.add_argument("-j", "--jobs", type=int, default=None, help="worker processes")
    sw.add_argument("-o", "--output")
    sw.set_defaults(func=cmd_sweep)

    try:  # commands of the distributed runtime and analysis, when present
        from rpbc_dist.cli import runtime_cmds as cli_runtime

        cli_runtime.add_commands(sub)
    except ImportError as err:  # pragma: no cover - only while those modules are missing
        if "cli_runtime" not in str(err):
            raise
    return p


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "router":  # the router has its own parser
        from rpbc_dist.runtime import router

        return router.main(argv[1:])
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
