"""How the tools (``netem-set``, ``stop``) reach a running run: its id, the router endpoint,
and the launcher's credentials (router login, control signing key).

``--run-dir DIR`` takes all three from a run folder made by ``rpbc-dist run`` on this machine
(``run.json`` and ``.secrets/launcher.json``, mode 0600); ``--run``, ``--connect`` and
``--credentials FILE`` give them one by one (multi-host: the launcher credentials written by
``rpbc-dist deploy certs``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from rpbc_dist.runtime.credentials import (
    CredentialError,
    ProcessCredentials,
    load_plan_secrets,
    read_credentials,
)
from rpbc_dist.schemas import keys
from rpbc_dist.schemas.hosts import LAUNCHER

__all__ = ["add_access_options", "resolve_access", "SECRETS_DIR"]

SECRETS_DIR = ".secrets"


def add_access_options(p: argparse.ArgumentParser, *, need_run: bool = True) -> None:
    """``--run-dir`` or ``--run`` / ``--connect`` / ``--credentials``."""
    p.add_argument(
        "--run-dir",
        help="folder of a local `rpbc-dist run` (id, endpoint, "
        "credentials from its run.json and .secrets/)",
    )
    p.add_argument("--run", help="run id" + ("" if need_run else " (default: all runs)"))
    p.add_argument("--connect", action="append", help="Zenoh endpoint of the router (repeatable)")
    p.add_argument(
        "--credentials",
        metavar="FILE",
        help="the launcher's credentials (mode 0600): router login and the key that signs commands",
    )
    p.add_argument(
        "--secrets",
        metavar="FILE",
        help="a host plan's secrets (multi-host; `rpbc-dist deploy certs` / `deploy secrets`): "
        "sign commands with them",
    )


def resolve_access(args: argparse.Namespace) -> tuple[str, list[str], ProcessCredentials | None]:
    """(run id, endpoints, credentials) from the options.

    Raises:
        ValueError: a missing or inconsistent option, or unreadable credentials.
    """
    run, connect, cred_file = args.run, args.connect, args.credentials
    if args.run_dir:
        d = Path(args.run_dir)
        try:
            info = json.loads((d / "run.json").read_text())
        except (OSError, ValueError) as exc:
            raise ValueError(f"--run-dir {d}: no readable run.json ({exc})") from None
        run = run or info.get("run_id")
        connect = connect or [info.get("endpoint")]
        if cred_file is None and (d / SECRETS_DIR / "launcher.json").exists():
            cred_file = str(d / SECRETS_DIR / "launcher.json")
    if not run:
        raise ValueError("give --run (or --run-dir)")
    keys.check_run_id(run)
    if not connect:
        raise ValueError("give --connect (or --run-dir)")
    creds = None
    try:
        if getattr(args, "secrets", None):
            doc = load_plan_secrets(Path(args.secrets)).for_process(run, LAUNCHER, signer=True)
            creds = ProcessCredentials.from_json(doc | {"zenoh": None}, LAUNCHER, run)
        elif cred_file is not None:
            creds = read_credentials(cred_file, LAUNCHER, run)
    except CredentialError as exc:
        raise ValueError(str(exc)) from None
    return run, list(connect), creds
