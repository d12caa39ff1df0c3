"""``rpbc-dist netem`` and ``rpbc-dist netem-set`` (TEMPORARY: forwards to today's parsers).

Helper B delivers the real module with the same entry point; this one only keeps the command
table complete until then.
"""

from __future__ import annotations

from typing import Any

from rpbc_dist.runtime.netem import add_netem_parser, add_netem_set_parser


def add_commands(subparsers: Any) -> None:
    """Register ``netem`` and ``netem-set``."""
    add_netem_parser(subparsers)
    add_netem_set_parser(subparsers)
