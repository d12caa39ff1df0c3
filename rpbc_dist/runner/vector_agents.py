"""Point-mass agents as arrays: the control ticks of every agent at once.

One control tick of :class:`rpbc_dist.agent_proc.core.AgentCore` for a point mass with the
quadratic coupling's folded CMM (:meth:`rpbc_dist.wvm.cmm.Cmm.control_tick`), element by
element the same float operations::

    r = ż + λ z  (− λ z_o)         τ_c = g ∘ r + h          u = (m/η) τ_c − m(γ/η + λ) ż
    v ← v + u (Δt/m)               z ← z + v Δt             Σr += r,  Σr² += r ∘ r

The constants (m/η, m(γ/η + λ), Δt/m, Δt, g and h of the leader terms) are read from the
agents' own objects, and :func:`dynamics_contract` checks on a copy of each distinct agent that
its objects compute exactly this, so a change of the point-mass law is noticed (the engine then
declines the scenario) instead of silently diverging.
"""

from __future__ import annotations

import copy

import numpy as np

from rpbc_dist.agent_proc.plant import PointMassController, PointMassPlant


def dynamics_contract(core) -> str | None:
    """None if ``core`` (an :class:`AgentCore`) is a point mass whose tick is the one above
    (checked on a deep copy with a random input), else the reason it is not."""
    if type(core.plant) is not PointMassPlant or type(core.controller) is not PointMassController:
        return f"agent {core.id}: not a plain point mass"
    if not core.cmm.fast or not all(core.cmm._full.values()):
        return f"agent {core.id}: CMM not on the full-axes fast path"
    c = copy.deepcopy(core)
    rng = np.random.default_rng(1)
    d = len(c.axes)
    c.plant.z = rng.standard_normal(d)
    c.plant.v = rng.standard_normal(d)
    c.cmm._g = rng.standard_normal(d)
    c.cmm._h = rng.standard_normal(d)
    z, v, g, h = c.plant.z.copy(), c.plant.v.copy(), c.cmm._g.copy(), c.cmm._h.copy()
    rec = c.control_tick()
    r = v + c.lam * z
    if c._lam_z_o is not None:
        r = r - c._lam_z_o
    tau = g * r + h
    u = c.controller._c_tau * tau - c.controller._c_v * v
    v2 = v + u * (c.plant.dt / c.plant.mass)
    z2 = z + v2 * c.plant.dt
    same = (
        np.array_equal(rec.r, r)
        and np.array_equal(rec.tau_c, tau)
        and np.array_equal(rec.command, u)
        and np.array_equal(c.plant.v, v2)
        and np.array_equal(c.plant.z, z2)
    )
    return None if same else f"agent {core.id}: the point-mass tick differs from the engine's"


class PointMasses:
    """The plants, local laws and folded CMMs of ``cores`` (runner order), as (N, dim) arrays."""

    def __init__(self, cores: list) -> None:
        col = lambda f: np.array([[f(c)] for c in cores], dtype=float)  # noqa: E731
        self.N = len(cores)
        self.Z = np.array([c.plant.z for c in cores], dtype=float)
        self.V = np.array([c.plant.v for c in cores], dtype=float)
        self.dim = self.Z.shape[1]
        self.lam = cores[0].lam
        self.lam_z_o = cores[0]._lam_z_o
        self.c_tau = col(lambda c: c.controller._c_tau)
        self.c_v = col(lambda c: c.controller._c_v)
        self.dtm = col(lambda c: c.plant.dt / c.plant.mass)
        self.dt = col(lambda c: c.plant.dt)
        self.g_lead = np.array([c.cmm._g_lead for c in cores], dtype=float)
        self.h_lead = np.array([c.cmm._h_lead for c in cores], dtype=float)
        self.g, self.h = self.g_lead.copy(), self.h_lead.copy()
        self.M = np.array([c.M for c in cores], dtype=np.int64)
        self.Mmax = int(self.M.max())
        self.uniform = bool((self.M == self.Mmax).all())
        self.S1 = np.zeros_like(self.Z)
        self.S2 = np.zeros_like(self.Z)
        self.ticks = 0  # control ticks done per agent with M = Mmax (see tick_of)

    def period(self, record: np.ndarray | None = None) -> None:
        """The M control ticks of every agent in one network period (Σr, Σr² from 0).

        ``record`` (Mmax, N, 7·dim), if given, receives per tick the logged state row
        q, dq (after the step), z, zdot, r, tau_c, command (before the step)."""
        if self.uniform and record is None:
            self._period_fast()
            return
        self.S1 = np.zeros_like(self.Z)
        self.S2 = np.zeros_like(self.Z)
        for n in range(self.Mmax):
            rows = None if self.uniform else np.nonzero(self.M > n)[0]
            self._tick(rows, None if record is None else record[n])

    def _scalars(self) -> tuple:
        """The per-agent constants as Python floats when all agents share them (a scalar
        operand gives the same float operation per element as a column of equal values)."""
        out = []
        for a in (self.c_tau, self.c_v, self.dtm, self.dt):
            out.append(float(a[0, 0]) if (a == a[0, 0]).all() else a)
        return tuple(out)

    def _period_fast(self) -> None:
        """:meth:`period` for equal M and no record: the same operations into preallocated
        buffers; the rows of r are kept and summed at the end (``sum(axis=0)`` over ticks is
        the running sum from 0.0, and so is the sum of their squares).  The constants are
        (N, dim) arrays (a scalar or column operand gives the same operation per element but
        costs numpy more per call) and the outputs are passed positionally."""
        if not hasattr(self, "_bufs"):
            c_tau, _c_v, _dtm, _dt = self._scalars()
            lam = self.lam
            self._one = type(lam) is float and lam == 1.0 and self.lam_z_o is None
            self._one = self._one and type(c_tau) is float and c_tau == 1.0  # x·1.0 is x
            full = lambda a: np.ascontiguousarray(np.broadcast_to(a, self.Z.shape))  # noqa: E731
            self._consts = tuple(full(a) for a in (self.c_tau, self.c_v, self.dtm, self.dt))
            self._lam_full = full(np.float64(lam))
            self._rows = np.empty((self.Mmax, *self.Z.shape))
            self._bufs = tuple(np.empty_like(self.Z) for _ in range(3))
        c_tau, c_v, dtm, dt = self._consts
        Z, V, g, h = self.Z, self.V, self.g, self.h
        t1, t2, t3 = self._bufs
        mul, add, sub = np.multiply, np.add, np.subtract
        if self._one:  # λ = 1, m/η = 1, no origin
            for r in self._rows:
                add(V, Z, r)
                mul(g, r, t1)
                add(t1, h, t1)  # τ_c
                mul(c_v, V, t3)
                sub(t1, t3, t2)  # u
                mul(t2, dtm, t2)
                add(V, t2, V)
                mul(V, dt, t3)
                add(Z, t3, Z)
        else:
            lam, lzo = self._lam_full, self.lam_z_o
            for r in self._rows:
                mul(Z, lam, t1)
                add(V, t1, r)
                if lzo is not None:
                    sub(r, lzo, r)
                mul(g, r, t1)
                add(t1, h, t1)  # τ_c
                mul(c_v, V, t3)
                mul(c_tau, t1, t2)
                sub(t2, t3, t2)  # u
                mul(t2, dtm, t2)
                add(V, t2, V)
                mul(V, dt, t3)
                add(Z, t3, Z)
        rows = self._rows
        self.S1 = rows.sum(axis=0)
        self.S2 = (rows * rows).sum(axis=0)

    def _tick(self, rows: np.ndarray | None, rec: np.ndarray | None) -> None:
        if rows is None:
            Z, V, g, h = self.Z, self.V, self.g, self.h
            c_tau, c_v, dtm, dt = self.c_tau, self.c_v, self.dtm, self.dt
        else:
            Z, V, g, h = self.Z[rows], self.V[rows], self.g[rows], self.h[rows]
            c_tau, c_v, dtm, dt = self.c_tau[rows], self.c_v[rows], self.dtm[rows], self.dt[rows]
        r = V + self.lam * Z
        if self.lam_z_o is not None:
            r = r - self.lam_z_o
        tau = g * r + h
        u = c_tau * tau - c_v * V
        V2 = V + u * dtm
        Z2 = Z + V2 * dt
        if rec is not None:
            d = self.dim
            sel = slice(None) if rows is None else rows
            for col, a in enumerate((Z2, V2, Z, V, r, tau, u)):
                rec[sel, col * d : (col + 1) * d] = a
        if rows is None:
            self.Z, self.V = Z2, V2
            self.S1 = self.S1 + r
            self.S2 = self.S2 + r * r
        else:
            self.Z[rows], self.V[rows] = Z2, V2
            self.S1[rows] = self.S1[rows] + r
            self.S2[rows] = self.S2[rows] + r * r
