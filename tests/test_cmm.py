"""Communication Management Module (rpbc_dist.wvm.cmm): the quadratic fast (affine) path
equals the general per-edge path tick by tick, and the leader term / start-up behave."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rpbc_dist.wvm.cmm import Cmm
from rpbc_dist.wvm.coupling import Coupling, QuadraticCoupling, leader_term
from rpbc_dist.wvm.edge import EdgeSide
from rpbc_dist.wvm.scattering import side_sign, startup_wave

T_N = 0.01
LAM = 0.8


class WrappedQuadratic(Coupling):
    """The quadratic coupling behind a non-QuadraticCoupling type: forces Cmm's general path."""

    def __init__(self) -> None:
        self._q = QuadraticCoupling()
        self.calls = 0

    def solve(self, x, s_in, sigma, b, K):
        self.calls += 1
        return self._q.solve(x, s_in, sigma, b, K)

    def potential(self, e):
        return self._q.potential(e)

    def gradient(self, e):
        return self._q.gradient(e)


# agent 3 with task axes (x, y, z); neighbours with different axis subsets, b, K, offsets
EDGE_SPECS = {
    # j: (idx, b, K, r_hat)
    1: ([0, 1], 1.0, 1.5, [0.05, -0.02]),
    4: ([0, 1, 2], 0.3, 4.0, [-0.1, 0.0, 0.03]),
    7: ([2], 2.5, 0.2, [0.0]),
}
LEADER_IDX = np.array([2])
LEADER_REF = np.array([0.3])
LEADER_GAIN = np.array([1.0])


def build(coupling: Coupling, policy: str, delay_gain: bool, i: int = 3) -> Cmm:
    edges = {
        j: EdgeSide(
            i=i,
            j=j,
            idx=np.array(idx),
            r_hat=np.array(rh),
            sigma=side_sign(i, j),
            b=b,
            K=K,
            period_s=T_N,
            coupling=coupling,
            policy=policy,
            delay_gain=delay_gain,
        )
        for j, (idx, b, K, rh) in EDGE_SPECS.items()
    }
    return Cmm(3, edges, LEADER_IDX, LEADER_REF, LEADER_GAIN, LAM, coupling)


def _assert_close(a: np.ndarray, b: np.ndarray, rel: float, what: str) -> None:
    scale = max(float(np.max(np.abs(a))), float(np.max(np.abs(b))), 1e-300)
    assert float(np.max(np.abs(a - b))) <= rel * scale, (what, a, b)


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(min_value=0, max_value=2**32 - 1),
    n_periods=st.integers(min_value=1, max_value=25),
    m=st.sampled_from([1, 2, 10]),
    policy=st.sampled_from(["zero", "hold", "wvm"]),
    delay_gain=st.booleans(),
)
def test_fast_path_equals_general_path(seed, n_periods, m, policy, delay_gain) -> None:
    rng = np.random.default_rng(seed)
    wrapped = WrappedQuadratic()
    fast = build(QuadraticCoupling(), policy, delay_gain)
    gen = build(wrapped, policy, delay_gain)
    assert fast.fast and not gen.fast
    next_seq = dict.fromkeys(EDGE_SPECS, 1)
    r_base = rng.normal(size=3)
    started_ticks = 0
    wave_scale = dict.fromkeys(EDGE_SPECS, 0.0)
    for k in range(n_periods + 1):
        t = k * T_N
        out_f = fast.finish_period(k - 1)
        out_g = gen.finish_period(k - 1)
        assert out_f.keys() == out_g.keys()
        assert (k == 0) == (not out_f)
        for j in out_f:
            pf, pg = out_f[j], out_g[j]
            assert (pf.seq, pf.period) == (pg.seq, pg.period)
            # The fast path gets Σ s_out² from Σ r, Σ r² (P²Σx² + 2PQΣx + mQ²), so its
            # rounding is relative to the period's wave scale S = max |P x| + |Q|, not to
            # s_send itself: compare s_send² to 1e-12·S² and the wave to 1e-12·S where the
            # sign is well defined.
            S = wave_scale[j]
            assert np.all(np.abs(pf.wave**2 - pg.wave**2) <= 1e-12 * S**2), (j, pf.wave, pg.wave)
            big = np.abs(pg.wave) > 1e-5 * S
            assert np.all(np.abs(pf.wave - pg.wave)[big] <= 1e-12 * S), (j, pf.wave, pg.wave)
            assert abs(pf.energy - pg.energy) <= 1e-12 * 0.5 * S**2 * len(pf.wave) * T_N
            assert pf.prev_wave is not None and pg.prev_wave is not None
            assert abs(fast.edges[j].ledger.sent_j - gen.edges[j].ledger.sent_j) <= 1e-12 * (
                fast.edges[j].ledger.sent_j + 0.5 * S**2 * len(pf.wave) * T_N
            )
            gen.edges[j].s_send_last = fast.edges[j].s_send_last.copy()
        # random incoming packets (same to both): losses, gaps, duplicates, stale ones
        for j, (idx, *_rest) in EDGE_SPECS.items():
            for _ in range(rng.integers(0, 3)):
                u = rng.uniform()
                if u < 0.6:
                    seq = next_seq[j]
                    next_seq[j] += int(rng.integers(1, 3))
                else:
                    seq = max(1, next_seq[j] - int(rng.integers(1, 4)))  # stale or duplicate
                wave = rng.normal(size=len(idx)) * 10.0 ** rng.uniform(-2, 1)
                prev = rng.normal(size=len(idx))
                ts, tr = t - rng.uniform(0.1, 0.3), t
                st_f = fast.edges[j].receive(seq, wave, ts, tr, prev)
                st_g = gen.edges[j].receive(seq, wave, ts, tr, prev)
                assert st_f == st_g
        used_f = fast.consume(t)
        used_g = gen.consume(t)
        assert used_f == used_g
        for j in EDGE_SPECS:
            ef, eg = fast.edges[j], gen.edges[j]
            # The held waves agree up to rounding of the reservoir (wvm also modulates by the
            # local outgoing wave, itself equal up to rounding).  A clipped wave has
            # |s| = √(2 E_avail/T_N), so an E_avail rounding of δ moves it by up to √(2δ/T_N):
            # allow δ = 1e-13·E_arrived there.
            tol = 1e-10 * float(np.max(np.abs(ef.s_in))) + np.sqrt(
                2e-13 * ef.ledger.arrived_j / T_N
            )
            assert float(np.max(np.abs(ef.s_in - eg.s_in))) <= tol, (j, ef.s_in, eg.s_in)
            assert ef.ledger.used_j == pytest.approx(eg.ledger.used_j, rel=1e-12, abs=1e-300)
            # from here on compare the two *paths* on identical edge state
            eg.s_in, eg.s_last = ef.s_in.copy(), ef.s_last.copy()
            eg.ledger.used_j, eg.ledger.arrived_j = ef.ledger.used_j, ef.ledger.arrived_j
        if k == n_periods:
            break
        # control ticks of period k: τ_c per tick
        wave_scale = dict.fromkeys(EDGE_SPECS, 0.0)
        for _ in range(m):
            r = r_base + rng.normal(size=3) * 10.0 ** rng.uniform(-3, 0)
            for j, e in fast.edges.items():
                if e.started:
                    _, _, P, Q = QuadraticCoupling.affine(e.s_in, e.sigma, e.b, e.K)
                else:
                    P, Q = e.sigma * np.sqrt(0.5 * e.b), np.zeros(e.dim)
                x = r[e.idx] + e.r_hat
                wave_scale[j] = max(wave_scale[j], float(np.max(np.abs(P * x) + np.abs(Q))))
            tau_f = fast.control_tick(r)
            tau_g = gen.control_tick(r)
            _assert_close(tau_f, tau_g, 1e-12, "tau_c")
            started_ticks += sum(e.started for e in gen.edges.values())
    assert wrapped.calls == started_ticks  # the general path really solved every started edge


def _expected_tau_c(cmm: Cmm, r: np.ndarray) -> np.ndarray:
    """τ_c = Σ_j τ_ij + τ*_i, computed from the definitions (eq. 25)."""
    tau = np.zeros(3)
    tau[LEADER_IDX] += leader_term(r[LEADER_IDX], LEADER_REF, LEADER_GAIN, LAM)
    for e in cmm.edges.values():
        if e.started:
            _, t = QuadraticCoupling().solve(r[e.idx] + e.r_hat, e.s_in, e.sigma, e.b, e.K)
            tau[e.idx] += t
    return tau


def test_startup_only_leader_pulls_and_waves_are_startup_waves() -> None:
    cmm = build(QuadraticCoupling(), "wvm", False)
    r = np.array([0.2, -0.1, 0.5])
    tau = cmm.control_tick(r)
    # no packet yet: only the leader term on axis z
    expected = np.zeros(3)
    expected[2] = LEADER_GAIN[0] * (LAM * LEADER_REF[0] - r[2])
    assert tau == pytest.approx(expected, abs=1e-15)
    out = cmm.finish_period(0)
    assert sorted(out) == sorted(EDGE_SPECS)
    for j, pkt in out.items():
        e = cmm.edges[j]
        assert pkt.wave == pytest.approx(startup_wave(r[e.idx] + e.r_hat, e.b, e.sigma), rel=1e-12)


def test_tau_c_is_sum_of_edges_and_leader() -> None:
    rng = np.random.default_rng(5)
    cmm = build(QuadraticCoupling(), "wvm", False)
    for j, (idx, *_r) in EDGE_SPECS.items():
        if j != 7:  # edge 7 stays in start-up
            cmm.edges[j].receive(1, rng.normal(size=len(idx)), 0.0, 0.2)
    cmm.consume(0.2)
    assert cmm.edges[1].started and cmm.edges[4].started and not cmm.edges[7].started
    for _ in range(5):
        r = rng.normal(size=3)
        assert cmm.control_tick(r) == pytest.approx(_expected_tau_c(cmm, r), rel=1e-12, abs=1e-14)
