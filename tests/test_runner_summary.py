"""runner.summary: agents without a trajectory (a missing log) leave their edges out instead
of raising KeyError (the 32-agent run whose summary.json was never written)."""

from __future__ import annotations

import numpy as np

from rpbc_dist.runner.summary import build_summary, coop_speeds, formation_errors
from rpbc_dist.schemas.scenario import parse_scenario


def test_missing_agents_leave_their_edges_out() -> None:
    agents = [
        {"id": k, "kind": "point_mass", "dim": 2, "control_rate_hz": 100, "z0": [k, 0.0]}
        for k in range(32)
    ]
    agents[3]["leader"] = {"x": {"ref": 0.0, "gain": 1.0}}
    s = parse_scenario({"graph": {"topology": "ring"}, "agents": agents})
    t = np.arange(5) * 0.01
    present = [i for i in range(32) if i not in (3, 24)]
    z = {i: np.tile([float(i), 0.0], (5, 1)) for i in present}
    axes = {i: ("x", "y") for i in present}
    form = formation_errors(s, z, axes)
    assert "23-24" not in form and "24-25" not in form and len(form) == 32 - 4
    assert form["0-1"][0] == 1.0
    assert set(coop_speeds(s, z, axes)) == set(present)
    out = build_summary(s, t, z, z, axes, {}, {})
    assert out["final_formation_error_m"] == 31.0 and "24" not in out["final_positions"]
