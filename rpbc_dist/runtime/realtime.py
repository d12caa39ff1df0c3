"""Real-time scheduling of a process's time-critical thread (SCHED_FIFO, when permitted)."""

from __future__ import annotations

import os
import threading

__all__ = ["realtime_loop", "realtime_process"]


def _fifo(priority: int, others: int) -> tuple[str | None, int]:
    """SCHED_FIFO ``priority`` for the calling thread and ``others`` for every other thread of
    the process; returns (why the first was refused, or None; how many others were set)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError) as err:
        return err.strerror or type(err).__name__, 0
    me, n = threading.get_native_id(), 0
    for tid in os.listdir("/proc/self/task") if os.path.isdir("/proc/self/task") else []:
        try:
            if int(tid) != me:
                os.sched_setscheduler(int(tid), os.SCHED_FIFO, os.sched_param(others))
                n += 1
        except (PermissionError, OSError, ValueError):
            pass
    return None, n


def realtime_loop(priority: int) -> str:
    """Put the calling thread in SCHED_FIFO ``priority`` and the process's other threads one
    level lower, if allowed; returns what happened (for the log).

    A loop that sleeps most of each period costs the rest of the machine little in a real-time
    class but runs as soon as its deadline comes, even when the cores are busy.  The other
    threads (MCAP writer, Zenoh) go one level lower: a thread holding the GIL must not be
    preempted by ordinary processes while the loop waits for it (priority inversion).  They all
    block between bursts of work.  ``priority`` ≤ 0: normal scheduling.
    """
    if priority <= 0 or not hasattr(os, "sched_setscheduler"):
        return "off"
    refused, others = _fifo(priority, max(1, priority - 1))
    if refused:
        return f"normal (SCHED_FIFO refused: {refused})"
    return f"SCHED_FIFO {priority} (+{others} threads at {priority - 1})"


def realtime_process(priority: int) -> str:
    """Put every thread of this process in SCHED_FIFO ``priority`` (threads created later
    inherit it), if allowed; returns what happened (for the log).

    For the router (``router --rt-priority``; ``rpbc-dist run --forwarder-priority``, which
    gives the netem's publishing thread the same priority through :func:`realtime_loop`):
    every packet passes through both, so with many real-time agents they must not wait behind
    them.  Call it first, before the Zenoh session and the log's writer thread exist.
    ``priority`` ≤ 0: normal scheduling.
    """
    if priority <= 0 or not hasattr(os, "sched_setscheduler"):
        return "off"
    refused, others = _fifo(priority, priority)
    if refused:
        return f"normal (SCHED_FIFO refused: {refused})"
    return f"SCHED_FIFO {priority} ({others + 1} threads)"
