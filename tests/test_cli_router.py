"""``rpbc-dist router`` (rpbc_dist.cli.router): an endpoint that cannot be bound is exit 2."""

from __future__ import annotations

import subprocess
import sys

import pytest

from rpbc_dist.runtime.session import free_tcp_port, tcp_endpoint


@pytest.mark.slow
def test_router_on_a_busy_port_is_invalid_input() -> None:
    ep = tcp_endpoint(free_tcp_port())
    first = subprocess.Popen(
        [sys.executable, "-m", "rpbc_dist.cli", "router", "--listen", ep],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        assert first.stdout is not None and first.stdout.readline().strip() == ep
        second = subprocess.run(
            [sys.executable, "-m", "rpbc_dist.cli", "router", "--listen", ep],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert second.returncode == 2, second.stderr
        assert second.stderr.startswith("rpbc-dist router: cannot start the Zenoh router on")
        assert second.stdout == ""
    finally:
        first.terminate()
        assert first.wait(15) == 0
