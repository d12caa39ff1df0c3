"""``rpbc-dist validate SCENARIO``, ``schema`` and ``scenarios``: the scenario format and the
built-in scenarios.

``scenarios``
    lists the built-in scenarios (name and the one-line description of each file);
``scenarios copy NAME DIR``
    copies one into DIR (as ``DIR/NAME.yaml``; DIR may also be the target file) to edit it;
``scenarios show NAME``
    prints one.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path
from typing import Any

from rpbc_dist.cli.common import EXIT_INVALID, EXIT_OK, load_scenario_or_exit, print_error
from rpbc_dist.cli.shipped import SCENARIO_SUFFIXES, builtin_scenarios, describe
from rpbc_dist.schemas.scenario import Scenario


def cmd_validate(args: argparse.Namespace) -> int:
    """Check a scenario: one line per problem (exit 2), or a one-line description (exit 0)."""
    s = load_scenario_or_exit(args.file)
    print(
        f"{args.file}: ok — {len(s.agents)} agents, {len(s.edges())} edges, "
        f"{len(s.directed_channels())} directed channels, {s.duration_s:g} s"
    )
    return EXIT_OK


def cmd_schema(args: argparse.Namespace) -> int:  # noqa: ARG001
    """Print the JSON Schema of the scenario format."""
    print(json.dumps(Scenario.model_json_schema(by_alias=True), indent=2))
    return EXIT_OK


def cmd_scenarios(args: argparse.Namespace) -> int:  # noqa: ARG001
    """List the built-in scenarios: name and description, one per line."""
    shipped = builtin_scenarios()
    width = max(len(n) for n in shipped)
    for name, path in shipped.items():
        print(f"{name:<{width}}  {describe(path)}")
    print(
        f"\n{len(shipped)} built-in scenarios; use a name wherever a scenario file is expected "
        "(rpbc-dist sim paper), or `rpbc-dist scenarios copy NAME DIR` to edit one",
        file=sys.stderr,
    )
    return EXIT_OK


def _builtin_or_exit(command: str, name: str) -> Path:
    shipped = builtin_scenarios()
    stem = Path(name).stem if Path(name).suffix in SCENARIO_SUFFIXES else name
    if stem not in shipped:
        print_error(command, f"no built-in scenario {name!r} (built-in: {', '.join(shipped)})")
        raise SystemExit(EXIT_INVALID)
    return shipped[stem]


def cmd_scenarios_copy(args: argparse.Namespace) -> int:
    """Copy built-in scenario NAME into DIR; exit 2 if unknown or the target exists."""
    src = _builtin_or_exit("scenarios copy", args.name)
    dest = Path(args.dir)
    if dest.suffix in SCENARIO_SUFFIXES and not dest.is_dir():
        target = dest
    else:
        target = dest / src.name
    if target.exists() and not args.force:
        print_error("scenarios copy", f"{target} exists (--force overwrites it)")
        return EXIT_INVALID
    target.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src, target)
    print(f"wrote {target}; edit it, then: rpbc-dist validate {target}")
    return EXIT_OK


def cmd_scenarios_show(args: argparse.Namespace) -> int:
    """Print built-in scenario NAME."""
    sys.stdout.write(_builtin_or_exit("scenarios show", args.name).read_text(encoding="utf-8"))
    return EXIT_OK


def _add_scenarios(subparsers: Any) -> None:
    sc = subparsers.add_parser(
        "scenarios",
        help="list the built-in scenarios (copy one to edit it: scenarios copy NAME DIR)",
        description=__doc__.split("\n\n", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sc.set_defaults(func=cmd_scenarios)
    sub = sc.add_subparsers(dest="scenarios_command")
    cp = sub.add_parser("copy", help="copy a built-in scenario into a folder to edit it")
    cp.add_argument("name", help="built-in scenario name (rpbc-dist scenarios lists them)")
    cp.add_argument("dir", help="target folder (or target .yaml file)")
    cp.add_argument("--force", action="store_true", help="overwrite an existing file")
    cp.set_defaults(func=cmd_scenarios_copy)
    sh = sub.add_parser("show", help="print a built-in scenario")
    sh.add_argument("name")
    sh.set_defaults(func=cmd_scenarios_show)


def add_commands(subparsers: Any) -> None:
    """Register ``validate``, ``schema`` and ``scenarios``."""
    v = subparsers.add_parser("validate", help="check a scenario (a file or a built-in name)")
    v.add_argument("file", metavar="SCENARIO")
    v.set_defaults(func=cmd_validate)

    sc = subparsers.add_parser("schema", help="print the JSON Schema of the scenario format")
    sc.set_defaults(func=cmd_schema)

    _add_scenarios(subparsers)
