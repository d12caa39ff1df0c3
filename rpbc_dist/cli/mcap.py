"""``rpbc-dist info / recover / merge / play`` (TEMPORARY: forwards to today's parsers).

Helper A delivers the real module with the same entry point; this one only keeps the command
table complete until then.
"""

from __future__ import annotations

from typing import Any

from rpbc_dist.logs import tools


def add_commands(subparsers: Any) -> None:
    """Register ``info``, ``recover``, ``merge`` and ``play``."""
    tools.add_commands(subparsers)
