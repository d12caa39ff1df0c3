"""``rpbc-dist run --live``: the launcher with one more child, the live view.

:class:`LiveLauncher` is the :class:`~rpbc_dist.runtime.launcher.Launcher` plus the process
``live`` (``rpbc-dist live``, :mod:`rpbc_dist.runtime.live`): a router user of its own (the
access control of :func:`rpbc_dist.runtime.deploy.acl_config` lets it read the telemetry and
the netem status, nothing else), its credentials on its stdin like every child, and its
liveliness token awaited before the start command, so that a viewer sees the run from its
first tick.  It is stopped like the netem (stop command, SIGTERM, SIGKILL).  Nothing here
imports the Foxglove SDK: the child does.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from rpbc_dist.runtime.deploy import LIVE
from rpbc_dist.runtime.launcher import Child, Launcher, cli_command
from rpbc_dist.schemas.scenario import Scenario

__all__ = ["LIVE", "LiveLauncher"]


class LiveLauncher(Launcher):
    """A :class:`Launcher` that also runs the live view on ``live_port`` (bound to
    ``live_host``)."""

    def __init__(
        self,
        scenario_path: Path,
        scenario: Scenario,
        run_dir: Path,
        run_id: str,
        *args: Any,
        live_port: int,
        live_host: str = "127.0.0.1",
        **kw: Any,
    ) -> None:
        super().__init__(scenario_path, scenario, run_dir, run_id, *args, **kw)
        self.live_port = int(live_port)
        self.live_host = live_host

    def _processes(self) -> list[str]:
        return [*super()._processes(), LIVE]

    def _expected(self) -> set[str]:
        return super()._expected() | {LIVE}

    def start(self) -> None:
        """The launcher's start, then the live view (``run.json`` rewritten with its pid)."""
        super().start()
        self._spawn(self._live_child())
        self._write_run_info()
        print(
            f"live view: ws://{self.live_host}:{self.live_port} (Foxglove WebSocket)",
            file=sys.stderr,
        )

    def _live_child(self) -> Child:
        """``rpbc-dist live``: its router login and the control public key (to obey stop)."""
        argv = cli_command(
            "live",
            str(self.path),
            *("--connect", self.endpoint, "--run", self.run, "--credentials", "-"),
            *("--port", str(self.live_port), "--host", self.live_host),
        )
        creds = self.creds.for_process(self.run, LIVE) | self._login(LIVE)
        return Child(LIVE, argv, credentials=creds)
