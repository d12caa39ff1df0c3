"""``rpbc-dist validate FILE`` and ``rpbc-dist schema``: the scenario format."""

from __future__ import annotations

import argparse
import json
from typing import Any

from rpbc_dist.cli.common import EXIT_OK, load_scenario_or_exit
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


def add_commands(subparsers: Any) -> None:
    """Register ``validate`` and ``schema``."""
    v = subparsers.add_parser("validate", help="check a scenario file")
    v.add_argument("file")
    v.set_defaults(func=cmd_validate)

    sc = subparsers.add_parser("schema", help="print the JSON Schema of the scenario format")
    sc.set_defaults(func=cmd_schema)
