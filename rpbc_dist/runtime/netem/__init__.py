"""The netem router process: impairs every agent → agent packet of a run (docs/design.md §2).

``rpbc-dist netem SCENARIO --connect ENDPOINT --run RUN_ID [-o DIR]`` runs it (the command
line is :mod:`rpbc_dist.cli.netem`); ``rpbc-dist netem-set add|update|remove|list …`` changes
it while it runs.

Data path::

    agent src ─► rpbc/<run>/out/<src>/<dst> ─► [netem: stack] ─► rpbc/<run>/in/<dst>/<src>

A thin shell around the pure channel models of :mod:`rpbc_dist.netem`:

* :mod:`~rpbc_dist.runtime.netem.process` — lifecycle and Zenoh I/O (:class:`NetemRouter`);
* :mod:`~rpbc_dist.runtime.netem.scheduler` — the heap scheduler that publishes each copy at
  its due time;
* :mod:`~rpbc_dist.runtime.netem.control` — ``netem/set`` reconfiguration and the status;
* :mod:`~rpbc_dist.runtime.netem.client` — the ``netem-set`` client.

The MCAP records are written by :mod:`rpbc_dist.logs.netem_layout`.
"""

from rpbc_dist.runtime.netem.client import build_override, list_stacks, query_status, send_request
from rpbc_dist.runtime.netem.control import NetemControl
from rpbc_dist.runtime.netem.process import PROC_NAME, NetemRouter, serve
from rpbc_dist.runtime.netem.scheduler import ChanState, ErrorHistogram, Scheduler

__all__ = [
    "PROC_NAME",
    "ChanState",
    "ErrorHistogram",
    "NetemControl",
    "NetemRouter",
    "Scheduler",
    "build_override",
    "list_stacks",
    "query_status",
    "send_request",
    "serve",
]
