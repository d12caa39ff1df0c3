"""The launchers' one-line live status of a run (agents' statuses over Zenoh)."""

from __future__ import annotations

import json
import sys
from typing import Any

import numpy as np
import zenoh

from rpbc_dist.schemas import keys
from rpbc_dist.schemas.scenario import Scenario

__all__ = ["formation_error", "print_status"]


def print_status(session: Any, s: Scenario, run: str, duration: float, now: float) -> None:
    """One status line: every agent's rate and misses (from its status queryable) and the
    largest formation error [mm]."""
    parts = []
    zs = {}
    try:
        replies = session.get(
            keys.status_wildcard(run),
            timeout=0.5,
            target=zenoh.QueryTarget.ALL,
            consolidation=zenoh.ConsolidationMode.NONE,
        )
        for r in replies:
            try:
                st = json.loads(r.ok.payload.to_bytes())
            except Exception:
                continue
            if "id" in st:
                zs[st["id"]] = st
    except Exception:
        pass
    for a in s.agents:
        st = zs.get(a.id)
        if st is None:
            parts.append(f"{a.id}: -")
            continue
        rate = st.get("rate_hz")
        parts.append(f"{a.id}: {rate or 0:6.1f} Hz miss {st.get('misses', 0)}")
    ferr = formation_error(s, zs)
    msg = f"t={now:5.1f}/{duration:g} s | " + " | ".join(parts)
    if ferr is not None:
        msg += f" | formation err {ferr * 1000:7.2f} mm"
    if sys.stderr.isatty():
        sys.stderr.write("\r" + msg[:160] + "   ")
    else:
        sys.stderr.write(msg + "\n")
    sys.stderr.flush()


def formation_error(s: Scenario, zs: dict) -> float | None:
    """The largest |z_j − z_i − z*_ij| over the edges [m] from the agents' statuses (None
    while one is missing)."""
    worst = 0.0
    for i, j in s.edges():
        if i not in zs or j not in zs or "z" not in zs[i] or "z" not in zs[j]:
            return None
        ea = s.edge_axes(i, j)
        ai, aj = s.agent(i).axes, s.agent(j).axes
        zi = np.array([zs[i]["z"][ai.index(a)] for a in ea])
        zj = np.array([zs[j]["z"][aj.index(a)] for a in ea])
        worst = max(worst, float(np.linalg.norm(zj - zi - s.offset(i, j))))
    return worst
