"""Reaching a running run from any host over Zenoh: find its id, stop it (``rpbc-dist stop``).

Both work on the run's liveliness tokens (``rpbc/<run>/alive/<process>``,
:mod:`rpbc_dist.schemas.keys`): a host launcher without ``--run`` takes the run id of the
coordinator's launcher token (:func:`discover_run`); :func:`stop_run` publishes the run's stop
command and waits until every token of the run has gone.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rpbc_dist.runtime.commands import CommandSigner
from rpbc_dist.runtime.credentials import ProcessCredentials
from rpbc_dist.runtime.session import client_config, close_session, open_session
from rpbc_dist.schemas import keys
from rpbc_dist.schemas.hosts import LAUNCHER

__all__ = ["discover_run", "launcher_name", "run_processes", "stop_run"]


def launcher_name(host: str) -> str:
    """Process name (liveliness token) of the launcher of ``host``."""
    return f"{LAUNCHER}-{keys.check_name(host, 'host name')}"


def discover_run(session: Any, router_host: str, timeout_s: float) -> str:
    """The run id of the coordinator's launcher token ``rpbc/*/alive/launcher-<router_host>``.

    Raises:
        RuntimeError: no such token within ``timeout_s``, or several runs (give ``--run``).
    """
    pattern = f"{keys.PREFIX}/*/alive/{launcher_name(router_host)}"
    t_end = time.monotonic() + timeout_s
    while True:
        runs: set[str] = set()
        try:
            for reply in session.liveliness().get(pattern, timeout=1.0):
                if reply.ok is not None:
                    parsed = keys.parse_alive_key(str(reply.ok.key_expr))
                    if parsed is not None:
                        runs.add(parsed[0])
        except Exception:
            pass
        if len(runs) == 1:
            return runs.pop()
        if len(runs) > 1:
            raise RuntimeError(
                f"several runs are being coordinated by {router_host}: "
                f"{', '.join(sorted(runs))}; give --run"
            )
        if time.monotonic() > t_end:
            raise RuntimeError(
                f"no run coordinated by host {router_host!r} appeared within "
                f"{timeout_s:g} s (is `rpbc-dist launch --host {router_host}` "
                f"running?); or give --run"
            )
        time.sleep(0.5)


def run_processes(session: Any, run: str) -> list[str]:
    """Names of the processes of ``run`` that hold a liveliness token now (sorted).

    A failed query counts as "nothing left" (the router itself went away).
    """
    names: set[str] = set()
    try:
        for r in session.liveliness().get(keys.alive_wildcard(run), timeout=1.0):
            parsed = keys.parse_alive_key(str(r.ok.key_expr)) if r.ok else None
            if parsed is not None:
                names.add(parsed[1])
    except Exception:
        names = set()
    return sorted(names)


def stop_run(
    run: str,
    connect: str | list[str],
    *,
    zenoh_config: Path | None = None,
    timeout_s: float = 30.0,
    on_sent: Callable[[], None] | None = None,
    credentials: ProcessCredentials | None = None,
) -> list[str]:
    """Publish the stop command of ``run`` and wait until its liveliness tokens are gone.

    Args:
        run: the run id.
        connect: Zenoh endpoint(s) of the run's router.
        zenoh_config: this client's Zenoh configuration file (TLS), see
            :func:`rpbc_dist.runtime.session.base_config`.
        timeout_s: how long to wait for the processes to leave.
        on_sent: called once the stop command is published.
        credentials: the launcher's credentials (router login; the stop command is signed
            with the run's control key, which the agents and the netem require).

    Returns:
        The processes still present after ``timeout_s``; ``[]`` when nothing of the run is
        left (or the router itself went away).

    Raises:
        ValueError: invalid run id, or an invalid Zenoh configuration file.
        SessionOpenError: the router could not be reached.
    """
    keys.check_run_id(run)
    login = credentials.zenoh_settings() if credentials is not None else {}
    session = open_session(client_config(connect, login, config_file=zenoh_config), deadline_s=10.0)
    try:
        payload = {"cmd": "stop", "run": run}
        if credentials is not None and credentials.control_private:
            signer = CommandSigner(credentials.control_private, f"{credentials.process}:stop")
            msg = signer.sign(payload)
        else:
            msg = json.dumps(payload).encode()
        session.put(keys.control_key(run), msg)
        if on_sent is not None:
            on_sent()
        t_end = time.monotonic() + timeout_s
        while True:
            left = run_processes(session, run)
            if not left or time.monotonic() > t_end:
                return left
            time.sleep(0.3)
    finally:
        close_session(session, timeout_s=2.0)
