"""One host's run lifecycle around its :class:`~rpbc_dist.runtime.multihost.HostLauncher`:
start, supervise, and always stop, with SIGINT / SIGTERM ending the whole run."""

from __future__ import annotations

import signal
from collections.abc import Callable
from typing import Any

from rpbc_dist.runtime.multihost import HostLauncher
from rpbc_dist.runtime.session import SessionOpenError

__all__ = ["launch_host"]


def launch_host(
    la: HostLauncher,
    *,
    on_started: Callable[[HostLauncher], None] | None = None,
    on_error: Callable[[Exception], None] | None = None,
) -> bool:
    """Run this host's part: start, supervise, and always stop (``rpbc-dist launch``).

    SIGINT / SIGTERM meanwhile end the whole run (the stop command goes to every host).

    Args:
        la: the host's launcher (not started).
        on_started: called once this host's processes are started.
        on_error: called with the error that ended the start or the supervision (a process
            or the router could not start, the router was not reachable), before the stop.

    Returns:
        False if an error ended the run, True otherwise (finished or interrupted).
    """
    previous = {}

    def _stop(signum: int, frame: Any) -> None:  # noqa: ARG001
        la.interrupted = True
        la.stop_requested.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        previous[sig] = signal.signal(sig, _stop)
    ok = True
    try:
        la.start()
        if on_started is not None:
            on_started(la)
        la.supervise()
    except KeyboardInterrupt:
        pass
    except (RuntimeError, SessionOpenError, ValueError) as exc:
        ok = False
        if on_error is not None:
            on_error(exc)
    finally:
        la.stop()
        la.close_log()
        for sig, h in previous.items():
            signal.signal(sig, h)
    return ok
