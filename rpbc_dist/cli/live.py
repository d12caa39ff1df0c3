"""``rpbc-dist live`` (the live view of a run) and ``rpbc-dist live-layout`` (its layout).

``live SCENARIO --run ID --connect EP [--port P] [--host H]`` serves the Foxglove WebSocket
protocol for a running experiment (:mod:`rpbc_dist.runtime.live`); ``rpbc-dist run --live``
starts it for you.  ``live-layout SCENARIO [-o FILE]`` writes the Foxglove layout for a
scenario (:mod:`rpbc_dist.runtime.live_layout`).  Both need the optional dependency
``foxglove-sdk`` (``pip install 'rpbc-dist[live]'``); without it they exit 2 with that hint.
"""

from __future__ import annotations

import argparse
import importlib.util
import socket
import sys
from pathlib import Path
from typing import Any

from rpbc_dist.cli.common import EXIT_FAIL, EXIT_INVALID, load_scenario_or_exit, print_error
from rpbc_dist.runtime.credentials import read_credentials
from rpbc_dist.runtime.deploy import LIVE
from rpbc_dist.runtime.session import SessionOpenError
from rpbc_dist.schemas import keys

__all__ = [
    "DEFAULT_PORT",
    "add_commands",
    "add_live_port_option",
    "live_available",
    "live_port_problem",
    "missing_live_message",
]

DEFAULT_PORT = 8765
"""Foxglove's default WebSocket port (``--live`` without a value)."""


def live_available() -> bool:
    """Whether the optional ``foxglove-sdk`` package is installed."""
    return importlib.util.find_spec("foxglove") is not None


def missing_live_message() -> str:
    """The hint printed when ``foxglove-sdk`` is missing."""
    return (
        "the live view needs the optional package foxglove-sdk: "
        "pip install 'rpbc-dist[live]' (or pip install foxglove-sdk)"
    )


def live_port_problem(host: str, port: int) -> str | None:
    """Why the live view could not listen on ``host:port`` (in use, bad address), or ``None``
    (checked by binding it once: another process may still take it before the server)."""
    try:
        with socket.create_server((host, port)):
            return None
    except OSError as exc:
        return f"cannot listen on {host}:{port} for the live view: {exc.strerror or exc}"


def cmd_live(args: argparse.Namespace) -> int:
    """Serve the live view until the run's stop command (exit 0); 2 on invalid input, no
    foxglove-sdk, a port in use or no router."""
    if not live_available():
        print_error("live", missing_live_message())
        return EXIT_INVALID
    # optional heavy dependency: imported only when the live view is used
    from rpbc_dist.runtime.live import run_live_process

    s = load_scenario_or_exit(args.scenario)
    try:
        run = keys.check_run_id(args.run)
        creds = None
        if args.credentials is not None or not args.insecure:
            creds = read_credentials(args.credentials, LIVE, run)
        return run_live_process(s, run, args.connect, args.port, args.host, credentials=creds)
    except (ValueError, RuntimeError) as exc:  # CredentialError is a ValueError
        print_error("live", exc)
        return EXIT_INVALID
    except SessionOpenError as exc:
        print_error("live", exc)
        return EXIT_FAIL


def cmd_live_layout(args: argparse.Namespace) -> int:
    """Write (or print) the Foxglove layout of a scenario's live view."""
    if not live_available():
        print_error("live-layout", missing_live_message())
        return EXIT_INVALID
    from rpbc_dist.runtime.live_layout import layout_json

    text = layout_json(load_scenario_or_exit(args.scenario))
    if args.output:
        Path(args.output).write_text(text)
        print(f"wrote {args.output}")
    else:
        sys.stdout.write(text)
    return 0


def add_live_port_option(p: argparse.ArgumentParser, what: str) -> None:
    """``--live [PORT]`` and ``--live-host`` (for ``run`` and ``play``)."""
    p.add_argument(
        "--live",
        nargs="?",
        type=int,
        const=DEFAULT_PORT,
        default=None,
        metavar="PORT",
        help=f"serve {what} live to Foxglove on ws://HOST:PORT (default port {DEFAULT_PORT}; "
        "needs foxglove-sdk)",
    )
    p.add_argument(
        "--live-host",
        default="127.0.0.1",
        metavar="HOST",
        help="address the live view binds (default 127.0.0.1; 0.0.0.0: every interface)",
    )


def add_commands(subparsers: Any) -> None:
    """Register ``live`` and ``live-layout``."""
    p = subparsers.add_parser(
        "live",
        help="serve a running experiment to Foxglove (WebSocket)",
        description="Serve a running experiment's telemetry to Foxglove over the Foxglove "
        "WebSocket protocol (started by `rpbc-dist run --live`).",
    )
    p.add_argument("scenario")
    p.add_argument("--run", required=True, help="run id")
    p.add_argument("--connect", required=True, metavar="ENDPOINT", help="Zenoh router endpoint")
    p.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"(default {DEFAULT_PORT})")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument(
        "--credentials",
        metavar="FILE",
        help="the live view's router login and the run's control public key: '-' reads one "
        "JSON line from standard input (what `run --live` does), else a file of mode 0600",
    )
    p.add_argument(
        "--insecure",
        action="store_true",
        help="without credentials: no router login, accept unsigned stop commands",
    )
    p.set_defaults(func=cmd_live)
    lay = subparsers.add_parser(
        "live-layout",
        help="write the Foxglove layout of a scenario's live view",
        description="Write the Foxglove layout (3D view, Figs. 3-5, energy margins, network, "
        "deadline misses) for a scenario's live view.",
    )
    lay.add_argument("scenario")
    lay.add_argument("-o", "--output", help="output file (default: stdout)")
    lay.set_defaults(func=cmd_live_layout)
