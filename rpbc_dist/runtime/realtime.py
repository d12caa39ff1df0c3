"""Real-time scheduling of the run's processes (``SCHED_FIFO``, when permitted).

Priorities on one machine (``rpbc-dist run``; each process has ``--rt-priority``):

=============  =========  ==================================================================
process        default    threads
=============  =========  ==================================================================
router         30         every thread (Zenoh's routing runs in its own threads)
netem          20         the scheduler thread; every other thread one lower (19)
agent          10         the control loop; every other thread one lower (9)
=============  =========  ==================================================================

The router and the netem are *above* the agents: every packet passes through both, and an
agent that wakes up must never keep them from forwarding (with the agents above them, 16 agents
at 1 kHz starved them: a fifth of the packets arrived).  All of them block between short bursts
of work, so the machine's ordinary processes still run in between; the kernel's real-time
throttling (``/proc/sys/kernel/sched_rt_runtime_us``, 95 % by default) bounds what they can take
in any case.  The other threads of a process go one level below its time-critical thread, not
to normal scheduling: a thread that holds the GIL must not be preempted by ordinary processes
while the time-critical thread waits for it (priority inversion).  Threads created later
inherit the policy of the thread that creates them.

Without permission (not root, no ``CAP_SYS_NICE``, ``RLIMIT_RTPRIO`` too low) every function
here falls back to normal scheduling and says so in its return value, which the processes log
(agents: the ``started`` event; netem and router: stderr and their ``/events``).  Priority ≤ 0
means normal scheduling on purpose.
"""

from __future__ import annotations

import os
import threading

__all__ = [
    "AGENT_PRIORITY",
    "NETEM_PRIORITY",
    "ROUTER_PRIORITY",
    "current_policy",
    "run_priorities",
    "realtime_loop",
    "realtime_process",
    "realtime_thread",
]

AGENT_PRIORITY = 10
"""Default SCHED_FIFO priority of an agent's control loop."""
NETEM_PRIORITY = 20
"""Default SCHED_FIFO priority of the netem's scheduler thread."""
ROUTER_PRIORITY = 30
"""Default SCHED_FIFO priority of the router's threads."""


def _threads() -> list[int]:
    """Native ids of this process's threads."""
    try:
        return [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return []


def _set(tid: int, priority: int) -> str | None:
    """SCHED_FIFO ``priority`` for thread ``tid`` (0: the caller); None, or why it failed."""
    try:
        os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError) as err:
        return err.strerror or type(err).__name__
    return None


def _supported(priority: int) -> bool:
    return priority > 0 and hasattr(os, "sched_setscheduler")


def realtime_thread(priority: int) -> str:
    """Put the calling thread (only) in SCHED_FIFO ``priority``; returns what happened."""
    if not _supported(priority):
        return "off"
    err = _set(0, priority)
    return f"normal (SCHED_FIFO refused: {err})" if err else f"SCHED_FIFO {priority}"


def realtime_loop(priority: int) -> str:
    """Put the calling thread in SCHED_FIFO ``priority`` and the process's other threads one
    level lower, if allowed; returns what happened (for the log).

    A loop that sleeps most of each period costs the rest of the machine little in a real-time
    class but runs as soon as its deadline comes, even when the cores are busy.  The other
    threads (MCAP writer, Zenoh) go one level lower (module docstring).  ``priority`` ≤ 0:
    normal scheduling.
    """
    if not _supported(priority):
        return "off"
    err = _set(0, priority)
    if err:
        return f"normal (SCHED_FIFO refused: {err})"
    me = threading.get_native_id()
    lower = max(1, priority - 1)
    others = sum(1 for tid in _threads() if tid != me and _set(tid, lower) is None)
    return f"SCHED_FIFO {priority} (+{others} threads at {lower})"


def realtime_process(priority: int) -> str:
    """Put every thread of this process in SCHED_FIFO ``priority`` (threads it creates later
    inherit it), if allowed; returns what happened (for the log).  Call it early (before the
    Zenoh session is opened) so that every thread is covered."""
    if not _supported(priority):
        return "off"
    err = _set(0, priority)
    if err:
        return f"normal (SCHED_FIFO refused: {err})"
    me = threading.get_native_id()
    others = sum(1 for tid in _threads() if tid != me and _set(tid, priority) is None)
    return f"SCHED_FIFO {priority} ({others + 1} threads)"


def run_priorities(agent: int | None) -> dict[str, int]:
    """SCHED_FIFO priorities of a run's ``router``, ``netem`` and ``agent`` processes when the
    agents get ``agent`` (None: the defaults; ≤ 0: normal scheduling for all three): the
    router and the netem always stay above the agents (at most 99)."""
    if agent is None:
        return {"router": ROUTER_PRIORITY, "netem": NETEM_PRIORITY, "agent": AGENT_PRIORITY}
    if agent <= 0:
        return {"router": 0, "netem": 0, "agent": 0}
    return {
        "router": min(99, max(ROUTER_PRIORITY, agent + 20)),
        "netem": min(98, max(NETEM_PRIORITY, agent + 10)),
        "agent": min(97, agent),
    }


def current_policy(tid: int = 0) -> tuple[str, int]:
    """(policy name, priority) of thread ``tid`` (0: the caller), e.g. ``("fifo", 20)``."""
    policy = os.sched_getscheduler(tid)
    names = {os.SCHED_OTHER: "other", os.SCHED_FIFO: "fifo", os.SCHED_RR: "rr"}
    return names.get(policy, str(policy)), os.sched_getparam(tid).sched_priority
