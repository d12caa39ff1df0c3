"""``rpbc-dist sweep SCENARIO``: the robustness study over delay bounds and loss (paper Fig. 6)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from rpbc_dist.cli.common import (
    EXIT_INVALID,
    EXIT_OK,
    load_scenario_or_exit,
    positive_float,
    print_error,
)
from rpbc_dist.cli.rundir import RunDirError, claim_run_dir, default_run_dir, release_run_dir
from rpbc_dist.runner.sweep import apply_sets, parse_grid, parse_sets, run_sweep
from rpbc_dist.schemas.scenario import ScenarioError


def cmd_sweep(args: argparse.Namespace) -> int:
    """Run the sweep (CSV + PNG in the output folder); exit 2 on a malformed grid."""
    s = load_scenario_or_exit(args.scenario)
    try:
        delays = parse_grid(args.delays) if args.delays else []
        losses = parse_grid(args.losses) if args.losses else []
        sets = parse_sets(args.set or [])
        apply_sets(s, sets)
    except ValueError as err:
        print_error("sweep", err)
        return EXIT_INVALID
    except ScenarioError as err:
        for line in err.problems:
            print_error("sweep", f"--set: {line}")
        return EXIT_INVALID
    default = default_run_dir(s, "sweep")
    try:  # a default folder is unique (rundir); an explicit one may hold earlier sweeps
        out = Path(args.output) if args.output else claim_run_dir(None, default, "sweep")
    except RunDirError as exc:
        print_error("sweep", exc)
        return EXIT_INVALID
    try:
        run_sweep(
            s,
            out,
            delays=delays,
            losses=losses,
            duration_s=args.duration,
            jobs=args.jobs,
            base_delay=(args.loss_delay_min, args.loss_delay_max),
            sets=sets,
        )
    finally:
        release_run_dir(out)
    return EXIT_OK


def add_commands(subparsers: Any) -> None:
    """Register ``sweep``."""
    sw = subparsers.add_parser("sweep", help="robustness study over delay bounds and loss (Fig. 6)")
    sw.add_argument("scenario", help="scenario file or built-in name")
    sw.add_argument(
        "--delays",
        help="delay lower bounds [s] as START:STOP:STEP or a,b,c; each run uses "
        "[d, d + 0.2] s random-walk delays without loss",
    )
    sw.add_argument("--losses", help="loss probabilities as START:STOP:STEP or a,b,c")
    sw.add_argument("--loss-delay-min", type=float, default=0.2)
    sw.add_argument("--loss-delay-max", type=float, default=0.4)
    sw.add_argument("--duration", type=positive_float, help="override duration_s [s]")
    sw.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override a scenario field for every run (dotted path, YAML value; "
        "repeatable), e.g. --set cmm.redundancy=0 --set origin=[0.4,0.1,0.3]",
    )
    sw.add_argument("-j", "--jobs", type=int, default=None, help="worker processes")
    sw.add_argument("-o", "--output", help="default runs/<name>-sweep-<date>-<time>-<pid>")
    sw.set_defaults(func=cmd_sweep)
