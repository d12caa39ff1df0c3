"""PointMasses and the dynamics contract: a changed point-mass law is detected."""

from __future__ import annotations

import numpy as np

from rpbc_dist.agent_proc.core import AgentCore
from rpbc_dist.agent_proc.plant import PointMassController
from rpbc_dist.runner.vector_agents import PointMasses, dynamics_contract
from rpbc_dist.schemas.scenario import parse_scenario

DOC = {
    "origin": [0.1, 0.0, 0.0],
    "agents": [
        {
            "id": 0,
            "kind": "point_mass",
            "dim": 2,
            "control_rate_hz": 1000,
            "z0": [0.3, 0.1],
            "mass": 2.0,
            "eta": 0.5,
        },
        {"id": 1, "kind": "point_mass", "dim": 2, "z0": [-0.2, 0.0], "control_rate_hz": 100},
    ],
    "graph": {"topology": "complete"},
}


def test_contract_holds_for_point_masses_and_catches_a_changed_law() -> None:
    s = parse_scenario(DOC)
    cores = [AgentCore(s, i) for i in (0, 1)]
    assert all(dynamics_contract(c) is None for c in cores)

    class Other(PointMassController):
        def command(self, ps, tau_c):
            return super().command(ps, tau_c) * 1.0000001

    c = cores[0]
    c.controller = Other(c.controller.axes, 2.0, c.lam, 0.5, c.controller.gamma)
    assert "not a plain point mass" in dynamics_contract(c)
    c.controller.__class__ = PointMassController
    c.controller._c_v *= 1.01  # other constants: the engine reads them from the object
    assert dynamics_contract(c) is None


def test_point_masses_tick_like_the_agent_core() -> None:
    s = parse_scenario(DOC)
    cores = [AgentCore(s, i) for i in (0, 1)]
    pm = PointMasses([AgentCore(s, i) for i in (0, 1)])
    assert not pm.uniform  # 1 kHz and 100 Hz
    rec = np.empty((pm.Mmax, 2, 14))
    pm.period(rec)
    for n, c in enumerate(cores):
        rows = [c.control_tick() for _ in range(c.M)]
        assert np.array_equal(pm.Z[n], c.plant.z) and np.array_equal(pm.V[n], c.plant.v)
        assert np.array_equal(pm.S1[n], np.array([r.r for r in rows]).sum(axis=0))
        for m, r in enumerate(rows):
            assert np.array_equal(rec[m, n, 8:10], r.r) and np.array_equal(
                rec[m, n, 12:], r.command
            )
