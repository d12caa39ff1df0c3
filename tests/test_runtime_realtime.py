"""Real-time scheduling of the run's processes (rpbc_dist.runtime.realtime)."""

from __future__ import annotations

import os
import subprocess
import sys
import threading

import pytest

from rpbc_dist.runtime.realtime import (
    AGENT_PRIORITY,
    NETEM_PRIORITY,
    ROUTER_PRIORITY,
    current_policy,
    realtime_thread,
    run_priorities,
)

ROOT = os.geteuid() == 0 if hasattr(os, "geteuid") else False
needs_root = pytest.mark.skipif(not ROOT, reason="SCHED_FIFO needs root (or CAP_SYS_NICE)")


@pytest.mark.parametrize("agent", [None, 1, 10, 50, 90, 97, 99])
def test_router_and_netem_stay_above_the_agents(agent: int | None) -> None:
    p = run_priorities(agent)
    assert p["router"] > p["netem"] > p["agent"] >= 1
    assert p["router"] <= 99
    if agent is None:
        assert (p["agent"], p["netem"], p["router"]) == (
            AGENT_PRIORITY,
            NETEM_PRIORITY,
            ROUTER_PRIORITY,
        )


@pytest.mark.parametrize("agent", [0, -1])
def test_zero_means_normal_scheduling_for_every_process(agent: int) -> None:
    assert run_priorities(agent) == {"router": 0, "netem": 0, "agent": 0}
    assert realtime_thread(agent) == "off"


def _in_thread(priority: int) -> tuple[str, tuple[str, int]]:
    got: list = []

    def body() -> None:
        got.append((realtime_thread(priority), current_policy()))

    th = threading.Thread(target=body)
    th.start()
    th.join()
    return got[0]


@needs_root
def test_realtime_thread_changes_only_the_calling_thread() -> None:
    said, policy = _in_thread(5)
    assert said == "SCHED_FIFO 5" and policy == ("fifo", 5)
    assert current_policy()[0] == "other"  # the test's own thread is untouched


@needs_root
def test_realtime_process_covers_every_thread_and_later_ones() -> None:
    code = (
        "import threading, os\n"
        "from rpbc_dist.runtime.realtime import realtime_process, current_policy\n"
        "ev = threading.Event()\n"
        "th = threading.Thread(target=ev.wait); th.start()\n"
        "print(realtime_process(7))\n"
        "later = []\n"
        "t2 = threading.Thread(target=lambda: later.append(current_policy()))\n"
        "t2.start(); t2.join()\n"
        "print(current_policy(th.native_id), later[0])\n"
        "ev.set(); th.join()\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True
    ).stdout.splitlines()
    assert out[0].startswith("SCHED_FIFO 7 (")
    assert out[1] == "('fifo', 7) ('fifo', 7)"


@pytest.mark.skipif(ROOT, reason="checks the fallback without permission")
def test_refused_without_permission_falls_back_and_says_so() -> None:
    said, policy = _in_thread(5)
    assert said.startswith("normal (SCHED_FIFO refused") and policy[0] == "other"
