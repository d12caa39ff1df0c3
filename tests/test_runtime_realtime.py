"""runtime/realtime.py: SCHED_FIFO for a loop thread and for a whole process (in a child
process, so that the test process itself keeps normal scheduling)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from rpbc_dist.runtime.realtime import realtime_loop, realtime_process

PROBE = """
import os, threading
from rpbc_dist.runtime.realtime import {fn}
before = threading.Thread(target=threading.Event().wait, args=(5,), daemon=True)
before.start()
print({fn}(7))
seen = []
later = threading.Thread(target=lambda: seen.append(os.sched_getparam(0).sched_priority))
later.start(); later.join()
print(os.sched_getparam(0).sched_priority, os.sched_getparam(before.native_id).sched_priority,
      seen[0], os.sched_getscheduler(0) == os.SCHED_FIFO)
"""


def _probe(fn: str) -> list[str]:
    out = subprocess.run(
        [sys.executable, "-c", PROBE.format(fn=fn)], capture_output=True, text=True, timeout=30
    )
    assert out.returncode == 0, out.stderr
    return out.stdout.strip().splitlines()


def test_priority_zero_or_below_means_normal_scheduling() -> None:
    assert realtime_loop(0) == "off"
    assert realtime_process(0) == "off"
    assert realtime_process(-3) == "off"
    assert os.sched_getscheduler(0) == os.SCHED_OTHER


@pytest.mark.skipif(os.geteuid() != 0, reason="SCHED_FIFO needs root (CI runs as root)")
def test_realtime_process_puts_every_thread_at_the_priority_and_new_threads_inherit_it() -> None:
    said, prios = _probe("realtime_process")
    assert said == "SCHED_FIFO 7 (2 threads)"
    assert prios.split() == ["7", "7", "7", "True"]


@pytest.mark.skipif(os.geteuid() != 0, reason="SCHED_FIFO needs root (CI runs as root)")
def test_realtime_loop_puts_the_other_threads_one_lower() -> None:
    said, prios = _probe("realtime_loop")
    assert said.startswith("SCHED_FIFO 7 (+1 threads at 6)")
    assert prios.split() == ["7", "6", "7", "True"]


@pytest.mark.skipif(os.geteuid() == 0, reason="as root SCHED_FIFO is granted")
def test_without_permission_it_falls_back_and_says_so() -> None:
    said, prios = _probe("realtime_process")
    assert said.startswith("normal (SCHED_FIFO refused")
    assert prios.split()[-1] == "False"
