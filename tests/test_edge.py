"""One edge side of the CMM (rpbc_dist.wvm.edge, DESIGN §1.4): ordering, zero-order hold,
start-up, reconstruction, energy recovery and — above all — the receiver's energy reservoir:
for ANY pattern of drops, duplicates, reordering and late packets, E_used ≤ E_sent at every
network tick."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rpbc_dist.wvm import reconstruction
from rpbc_dist.wvm.coupling import QuadraticCoupling
from rpbc_dist.wvm.edge import EdgeSide
from rpbc_dist.wvm.scattering import (
    compress,
    packet_energy,
    side_sign,
    startup_wave,
    wave_out,
)

T_N = 0.01
M = 10
POLICIES = ("zero", "hold", "wvm")


def side(
    i: int = 0,
    j: int = 1,
    dim: int = 2,
    policy: str = "wvm",
    delay_gain: bool = False,
    energy_recovery: bool = True,
    r_hat: np.ndarray | None = None,
    b: float = 1.0,
    K: float = 1.5,
) -> EdgeSide:
    return EdgeSide(
        i=i,
        j=j,
        idx=np.arange(dim),
        r_hat=np.zeros(dim) if r_hat is None else r_hat,
        sigma=side_sign(i, j),
        b=b,
        K=K,
        period_s=T_N,
        coupling=QuadraticCoupling(),
        policy=policy,
        delay_gain=delay_gain,
        energy_recovery=energy_recovery,
    )


def feed(s: EdgeSide, block: np.ndarray) -> None:
    """Accumulate one period's outgoing waves (shape (M, dim))."""
    s.accumulate(block.sum(axis=0), (block * block).sum(axis=0), block.shape[0])


def send_const(s: EdgeSide, wave, period: int):
    """Make ``s`` send exactly ``wave`` for ``period`` (a constant block compresses to it)."""
    feed(s, np.tile(np.asarray(wave, dtype=float), (M, 1)))
    return s.finish_period(period)


# =========================================================================== the reservoir
@st.composite
def channel_runs(draw):
    """An adversarial directed channel: per packet a list of delivery lags in network ticks
    ([] = dropped, several = duplicated, large = late/reordered), a within-tick delivery order,
    random outgoing waves with occasional bursts, and the CMM options."""
    n = draw(st.integers(min_value=1, max_value=40))
    fates = draw(
        st.lists(
            st.lists(st.integers(min_value=0, max_value=12), min_size=0, max_size=3),
            min_size=n,
            max_size=n,
        )
    )
    return {
        "fates": fates,
        "order_seed": draw(st.integers(min_value=0, max_value=2**32 - 1)),
        "wave_seed": draw(st.integers(min_value=0, max_value=2**32 - 1)),
        "dim": draw(st.integers(min_value=1, max_value=3)),
        "policy": draw(st.sampled_from(POLICIES)),
        "delay_gain": draw(st.booleans()),
        "energy_recovery": draw(st.booleans()),
        "with_prev": draw(st.booleans()),
        "extra_ticks": draw(st.integers(min_value=0, max_value=15)),
        "jitter": draw(st.booleans()),
    }


def run_channel(cfg) -> list[tuple[float, float, float]]:
    """Drive a real sending EdgeSide and a real receiving EdgeSide over the adversarial channel.
    Returns per tick (E_sent_sender, E_arrived_receiver, E_used_receiver)."""
    rng = np.random.default_rng(cfg["wave_seed"])
    order_rng = np.random.default_rng(cfg["order_seed"])
    dim = cfg["dim"]
    snd = side(0, 1, dim)
    rcv = side(1, 0, dim, cfg["policy"], cfg["delay_gain"], cfg["energy_recovery"])
    fates = cfg["fates"]
    n_ticks = len(fates) + 13 + cfg["extra_ticks"]
    inbox: dict[int, list] = {}
    trace = []
    for n in range(n_ticks):
        t = n * T_N
        # sender: one period of random outgoing waves (occasional large bursts), one packet
        if n < len(fates):
            scale = 10.0 ** rng.uniform(-3, 2)
            feed(snd, rng.normal(size=(M, dim)) * scale)
            pkt = snd.finish_period(n)
            assert pkt is not None
            for lag in fates[n]:
                t_recv = t + lag * T_N + (rng.uniform(0, T_N) if cfg["jitter"] else 0.0)
                inbox.setdefault(n + lag, []).append(
                    (pkt.seq, pkt.wave.copy(), t, t_recv, pkt.prev_wave.copy())
                )
        # receiver's own outgoing waves (the wvm policy modulates by them)
        feed(rcv, rng.normal(size=(M, dim)) * 10.0 ** rng.uniform(-3, 2))
        rcv.finish_period(n)
        # deliveries of this tick, in adversarial order
        arrivals = inbox.pop(n, [])
        for k in order_rng.permutation(len(arrivals)):
            seq, wave, ts, tr, prev = arrivals[k]
            status = rcv.receive(seq, wave, ts, tr, prev if cfg["with_prev"] else None)
            assert status in ("accepted", "stale", "duplicate")
        used_before = rcv.ledger.used_j
        rcv.consume(t)
        # the ledger books exactly the energy of the wave that is applied for the next period
        # (the difference of two running sums: absolute rounding ~ ulp(E_used))
        assert rcv.ledger.used_j - used_before == pytest.approx(
            packet_energy(rcv.s_in, T_N), rel=1e-12, abs=1e-14 * rcv.ledger.used_j
        )
        assert 0.0 <= rcv.last_gain <= 1.0
        trace.append((snd.ledger.sent_j, rcv.ledger.arrived_j, rcv.ledger.used_j))
    return trace


@settings(max_examples=400, deadline=None)
@given(channel_runs())
def test_reservoir_used_never_exceeds_sent(cfg) -> None:
    """DESIGN §1.4 (normative): E_used_i(t) ≤ E_sent_j(t) at every network tick, for every
    policy, with and without delay-dependent gain and energy recovery."""
    trace = run_channel(cfg)
    for n, (sent, arrived, used) in enumerate(trace):
        assert used <= sent * (1.0 + 1e-12), (n, sent, arrived, used)
        assert arrived <= sent * (1.0 + 1e-12), (n, sent, arrived)
        assert used <= arrived * (1.0 + 1e-12), (n, arrived, used)
        assert used >= 0.0


@settings(max_examples=100, deadline=None)
@given(channel_runs())
def test_perfect_channel_uses_almost_everything(cfg) -> None:
    """Non-tautology check of the harness: with every packet delivered once, in order, on the
    tick it was sent, without gain, nothing is clipped and E_used == E_sent (up to rounding)."""
    cfg = {**cfg, "fates": [[0]] * len(cfg["fates"]), "delay_gain": False, "jitter": False}
    trace = run_channel(cfg)
    sent, arrived, used = trace[len(cfg["fates"]) - 1]
    assert arrived == pytest.approx(sent, rel=1e-12)
    assert used == pytest.approx(sent, rel=1e-9)


# =========================================================================== ordering
def test_newest_wins_within_a_period() -> None:
    snd, rcv = side(0, 1), side(1, 0, policy="hold")
    p1 = send_const(snd, [1.0, 2.0], 0)
    p2 = send_const(snd, [0.5, -0.5], 1)
    assert rcv.receive(p1.seq, p1.wave, 0.0, 0.02, p1.prev_wave) == "accepted"
    assert rcv.receive(p2.seq, p2.wave, 0.01, 0.02, p2.prev_wave) == "accepted"
    assert rcv.consume(0.02) == p2.seq
    assert np.allclose(rcv.s_in, p2.wave)
    assert rcv.ledger.superseded == 1
    # the superseded packet's energy is still in the reservoir (it was sent)
    assert rcv.ledger.arrived_j == pytest.approx(p1.energy + p2.energy)


def test_newest_wins_when_reordered() -> None:
    snd, rcv = side(0, 1), side(1, 0, policy="hold")
    p1 = send_const(snd, [1.0, 2.0], 0)
    p2 = send_const(snd, [0.5, -0.5], 1)
    assert rcv.receive(p2.seq, p2.wave, 0.01, 0.02, p2.prev_wave) == "accepted"
    assert rcv.receive(p1.seq, p1.wave, 0.0, 0.02, p1.prev_wave) == "stale"
    assert rcv.consume(0.02) == p2.seq
    assert np.allclose(rcv.s_in, p2.wave)
    assert rcv.ledger.stale == 1


def test_stale_and_duplicate_never_change_held_wave() -> None:
    snd, rcv = side(0, 1), side(1, 0, policy="hold")
    pk = [send_const(snd, [0.1 * (k + 1), -0.2 * (k + 1)], k) for k in range(5)]
    # build a reservoir so that 'hold' is not clipped: p[3] superseded by p[4]
    rcv.receive(pk[3].seq, pk[3].wave, 0.03, 0.05, pk[3].prev_wave)
    rcv.receive(pk[4].seq, pk[4].wave, 0.04, 0.05, pk[4].prev_wave)
    assert rcv.consume(0.05) == 5
    held = rcv.s_in.copy()
    arrived = rcv.ledger.arrived_j
    # duplicate of the newest, with forged content, and two stale packets
    forged = pk[4].wave * 100.0
    assert rcv.receive(pk[4].seq, forged, 0.04, 0.06, pk[4].prev_wave) == "duplicate"
    assert rcv.receive(pk[1].seq, pk[1].wave, 0.01, 0.06, pk[1].prev_wave) == "stale"
    assert rcv.receive(pk[0].seq, pk[0].wave, 0.00, 0.06, pk[0].prev_wave) == "stale"
    assert np.array_equal(rcv.s_in, held)  # receive() never touches the held wave
    assert rcv.consume(0.06) is None  # nothing new: reconstruction
    assert np.allclose(rcv.s_in, pk[4].wave)  # hold repeats the newest, not a stale one
    assert np.allclose(rcv.s_last, pk[4].wave)
    assert rcv.ledger.arrived_j == arrived  # no energy credited for stale/duplicate
    lg = rcv.ledger
    assert (lg.received, lg.accepted, lg.duplicate, lg.stale) == (5, 2, 1, 2)
    assert lg.received == lg.accepted + lg.duplicate + lg.stale


def test_duplicate_while_pending_keeps_first_copy() -> None:
    snd, rcv = side(0, 1), side(1, 0)
    p1 = send_const(snd, [0.3, 0.4], 0)
    assert rcv.receive(p1.seq, p1.wave, 0.0, 0.01, p1.prev_wave) == "accepted"
    assert rcv.receive(p1.seq, p1.wave * 7, 0.0, 0.011, p1.prev_wave) == "duplicate"
    rcv.consume(0.02)
    assert np.allclose(rcv.s_in, p1.wave)
    assert rcv.ledger.arrived_j == pytest.approx(p1.energy)


# =========================================================================== zero-order hold
def test_zero_order_hold_between_consumes() -> None:
    snd, rcv = side(0, 1), side(1, 0)
    p1 = send_const(snd, [0.3, -0.4], 0)
    p2 = send_const(snd, [5.0, 5.0], 1)
    rcv.receive(p1.seq, p1.wave, 0.0, 0.01, p1.prev_wave)
    rcv.consume(0.01)
    held = rcv.s_in.copy()
    r = np.array([0.2, 0.1])
    taus = []
    for k in range(M):
        taus.append(rcv.control_tick(r))
        if k == 3:  # a packet arrives mid-period: it waits for the next network tick
            rcv.receive(p2.seq, p2.wave, 0.01, 0.014, p2.prev_wave)
        assert np.array_equal(rcv.s_in, held)
    assert all(np.array_equal(taus[0], t) for t in taus)
    # τ is that of the quadratic coupling with the held wave
    r_s, tau = QuadraticCoupling().solve(r, held, rcv.sigma, rcv.b, rcv.K)
    assert np.allclose(taus[0], tau, rtol=1e-12, atol=1e-15)
    # the period's outgoing packet carries the wave of that constant (r^s, τ)
    out = rcv.finish_period(1)
    assert np.allclose(out.wave, wave_out(r_s, tau, rcv.b, rcv.sigma), rtol=1e-12)
    rcv.consume(0.02)
    assert not np.array_equal(rcv.s_in, held)


# =========================================================================== start-up
@pytest.mark.parametrize("i,j", [(0, 1), (1, 0)])
def test_startup_no_pull_but_transmits(i: int, j: int) -> None:
    r_hat = np.array([0.05, -0.02])
    s = side(i, j, r_hat=r_hat)
    assert not s.started
    s.consume(0.0)  # a network tick without any packet
    assert np.all(s.s_in == 0.0) and not s.started
    rng = np.random.default_rng(1)
    rs = rng.normal(size=(M, 2))
    for r in rs:
        tau = s.control_tick(r)
        assert np.all(tau == 0.0)
    pkt = s.finish_period(0)
    expected = compress(np.array([startup_wave(r + r_hat, s.b, s.sigma) for r in rs]))
    assert np.allclose(pkt.wave, expected, rtol=1e-12, atol=1e-15)
    # constant r: exactly the start-up wave of r + r̂ (r^s = x, τ = 0)
    r = np.array([0.3, -0.7])
    for _ in range(M):
        s.control_tick(r)
    pkt = s.finish_period(1)
    assert np.allclose(pkt.wave, startup_wave(r + r_hat, s.b, s.sigma), rtol=1e-12)
    # a packet received but not yet consumed does not start the edge
    other = side(j, i)
    p = send_const(other, [0.1, 0.1], 0)
    s.receive(p.seq, p.wave, 0.0, 0.005, p.prev_wave)
    assert np.all(s.control_tick(r) == 0.0)
    s.consume(0.01)
    assert s.started
    assert not np.all(s.control_tick(r) == 0.0)


def test_no_packet_before_period_has_ticks() -> None:
    s = side()
    assert s.finish_period(0) is None
    assert s.ledger.packets_sent == 0 and s.ledger.sent_j == 0.0


# =========================================================================== energy recovery
def _three_packets():
    snd = side(0, 1)
    return [send_const(snd, w, k) for k, w in enumerate([[1.0, 0.5], [2.0, -1.0], [0.2, 0.3]])]


def test_energy_recovery_credits_lost_packet_once() -> None:
    p1, p2, p3 = _three_packets()
    rcv = side(1, 0, energy_recovery=True)
    rcv.receive(p1.seq, p1.wave, 0.00, 0.01, p1.prev_wave)
    rcv.consume(0.01)
    # p2 lost; p3 carries p2's wave
    assert np.allclose(p3.prev_wave, p2.wave)
    rcv.receive(p3.seq, p3.wave, 0.02, 0.03, p3.prev_wave)
    assert rcv.ledger.arrived_j == pytest.approx(p1.energy + p2.energy + p3.energy, rel=1e-14)
    assert rcv.ledger.recovered == 1
    # p2 arrives late: stale, not credited again
    assert rcv.receive(p2.seq, p2.wave, 0.01, 0.035, p2.prev_wave) == "stale"
    assert rcv.ledger.arrived_j == pytest.approx(p1.energy + p2.energy + p3.energy, rel=1e-14)
    assert rcv.ledger.recovered == 1
    # duplicate of p3: no credit either
    rcv.receive(p3.seq, p3.wave, 0.02, 0.036, p3.prev_wave)
    assert rcv.ledger.arrived_j == pytest.approx(p1.energy + p2.energy + p3.energy, rel=1e-14)


def test_energy_recovery_only_for_the_immediate_predecessor() -> None:
    snd = side(0, 1)
    pk = [send_const(snd, [0.1 * (k + 1), 0.2], k) for k in range(5)]
    rcv = side(1, 0, energy_recovery=True)
    rcv.receive(pk[0].seq, pk[0].wave, 0.0, 0.01, pk[0].prev_wave)
    # pk[1], pk[2] lost; pk[3] credits pk[2] only
    rcv.receive(pk[3].seq, pk[3].wave, 0.03, 0.04, pk[3].prev_wave)
    assert rcv.ledger.arrived_j == pytest.approx(pk[0].energy + pk[2].energy + pk[3].energy)
    # the in-order successor pk[4] credits nothing extra (pk[3] arrived)
    rcv.receive(pk[4].seq, pk[4].wave, 0.04, 0.05, pk[4].prev_wave)
    assert rcv.ledger.arrived_j == pytest.approx(
        pk[0].energy + pk[2].energy + pk[3].energy + pk[4].energy
    )
    assert rcv.ledger.recovered == 1


@pytest.mark.parametrize("recovery,with_prev", [(False, True), (True, False)])
def test_no_recovery_when_disabled_or_no_copy(recovery: bool, with_prev: bool) -> None:
    p1, p2, p3 = _three_packets()
    rcv = side(1, 0, energy_recovery=recovery)
    rcv.receive(p1.seq, p1.wave, 0.00, 0.01, p1.prev_wave)
    rcv.receive(p3.seq, p3.wave, 0.02, 0.03, p3.prev_wave if with_prev else None)
    assert rcv.ledger.arrived_j == pytest.approx(p1.energy + p3.energy)
    assert rcv.ledger.recovered == 0


def test_first_packet_lost_is_recovered() -> None:
    p1, p2, _ = _three_packets()
    rcv = side(1, 0)
    rcv.receive(p2.seq, p2.wave, 0.01, 0.02, p2.prev_wave)
    assert rcv.ledger.arrived_j == pytest.approx(p1.energy + p2.energy)


# =========================================================================== reconstruction
wave_vals = st.floats(min_value=-100, max_value=100, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(
    st.integers(1, 3).flatmap(
        lambda n: st.tuples(
            st.lists(wave_vals, min_size=n, max_size=n), st.lists(wave_vals, min_size=n, max_size=n)
        )
    )
)
def test_reconstruction_policies(pair) -> None:
    s_last, s_out = (np.array(v) for v in pair)
    assert np.all(reconstruction.zero(s_last, s_out) == 0.0)
    h = reconstruction.hold(s_last, s_out)
    assert np.array_equal(h, s_last) and h is not s_last
    w = reconstruction.wvm(s_last, s_out)
    assert np.array_equal(w, np.sign(s_last) * np.minimum(np.abs(s_last), np.abs(s_out)))
    assert np.all(np.abs(w) <= np.abs(s_last)) and np.all(np.abs(w) <= np.abs(s_out))
    assert np.all(w * s_last >= 0.0)
    assert set(reconstruction.POLICIES) == {"zero", "hold", "wvm"}


def _receiver_with_reservoir(policy: str):
    """Receiver that consumed p2 while p1 (large) was superseded: a reservoir of e(p1)."""
    snd = side(0, 1)
    p1 = send_const(snd, [10.0, -10.0], 0)
    p2 = send_const(snd, [0.4, -0.3], 1)
    rcv = side(1, 0, policy=policy)
    rcv.receive(p1.seq, p1.wave, 0.00, 0.02, p1.prev_wave)
    rcv.receive(p2.seq, p2.wave, 0.01, 0.02, p2.prev_wave)
    rcv.consume(0.02)
    return rcv, p2


@pytest.mark.parametrize("policy", POLICIES)
def test_reconstruction_in_edge(policy: str) -> None:
    rcv, p2 = _receiver_with_reservoir(policy)
    s_out_local = np.array([0.1, -5.0])
    send_const(rcv, s_out_local, 2)  # the receiver's own outgoing wave of the last period
    avail = rcv.ledger.available_j
    assert rcv.consume(0.03) is None
    assert rcv.ledger.reconstructed == 1
    expected = {
        "zero": np.zeros(2),
        "hold": p2.wave,
        "wvm": np.sign(p2.wave) * np.minimum(np.abs(p2.wave), np.abs(s_out_local)),
    }[policy]
    assert np.allclose(rcv.s_in, expected, rtol=1e-12, atol=0.0)
    assert rcv.ledger.reservoir_clipped == 0
    assert rcv.ledger.available_j == pytest.approx(avail - packet_energy(expected, T_N))


@pytest.mark.parametrize("policy", ["hold", "wvm"])
def test_reservoir_bound_applies_after_policy(policy: str) -> None:
    snd = side(0, 1)
    p1 = send_const(snd, [1.0, -2.0], 0)
    rcv = side(1, 0, policy=policy)
    send_const(rcv, [50.0, 50.0], 0)  # large local wave: wvm's min() picks s_last
    rcv.receive(p1.seq, p1.wave, 0.0, 0.01, p1.prev_wave)
    rcv.consume(0.01)
    assert rcv.ledger.available_j == pytest.approx(0.0, abs=1e-18)
    rcv.consume(0.02)  # no packet: the reservoir is empty, so the reconstruction is clipped
    assert rcv.ledger.reservoir_clipped == 1
    assert packet_energy(rcv.s_in, T_N) <= 1e-15
    assert rcv.ledger.used_j <= rcv.ledger.arrived_j
    # partial reservoir: clipping scales the wave (direction kept) down to exactly what is left
    rcv2, p2 = _receiver_with_reservoir(policy)
    send_const(rcv2, [50.0, 50.0], 2)
    for _ in range(10_000):
        before = rcv2.ledger.available_j
        rcv2.consume(0.03)
        if rcv2.ledger.reservoir_clipped:
            break
    assert rcv2.ledger.reservoir_clipped == 1
    assert rcv2.s_in == pytest.approx(p2.wave * math.sqrt(before / p2.energy), rel=1e-9)
    assert rcv2.ledger.available_j == pytest.approx(0.0, abs=1e-12 * p2.energy)
    assert rcv2.ledger.available_j >= 0.0


# =========================================================================== delay gain
def test_delay_gain_reduces_wave_when_delay_grows() -> None:
    snd = side(0, 1)
    p1 = send_const(snd, [1.0, 1.0], 0)  # sent at 0.00
    p2 = send_const(snd, [0.2, 0.2], 1)  # sent at 0.01
    p3 = send_const(snd, [0.2, 0.2], 2)  # sent at 0.02
    rcv = side(1, 0, delay_gain=True)
    # packets are received exactly at the network ticks, so t_recv and the tick time agree
    rcv.receive(p1.seq, p1.wave, 0.00, 0.10, p1.prev_wave)
    rcv.consume(0.10)  # delay 0.100
    assert rcv.last_gain == 1.0
    rcv.receive(p2.seq, p2.wave, 0.01, 0.115, p2.prev_wave)
    rcv.consume(0.115)  # delay 0.105: dT/dt = 0.005/0.01 = 0.5 → f² = 1 − 0.5
    assert rcv.last_gain == pytest.approx(math.sqrt(0.5), rel=1e-9)
    assert rcv.s_in == pytest.approx(math.sqrt(0.5) * p2.wave, rel=1e-9)
    rcv.receive(p3.seq, p3.wave, 0.02, 0.12, p3.prev_wave)
    rcv.consume(0.12)  # delay 0.100 again: shrinking delay never amplifies
    assert rcv.last_gain == 1.0
    assert rcv.s_in == pytest.approx(p3.wave, rel=1e-12)


def test_delay_gain_uses_receive_times() -> None:
    snd = side(0, 1)
    p1 = send_const(snd, [1.0, 1.0], 0)  # sent at 0.00
    p2 = send_const(snd, [0.2, 0.2], 1)  # sent at 0.01
    rcv = side(1, 0, delay_gain=True)
    rcv.receive(p1.seq, p1.wave, 0.00, 0.2099, p1.prev_wave)  # delay 0.2099
    rcv.consume(0.21)
    rcv.receive(p2.seq, p2.wave, 0.01, 0.2201, p2.prev_wave)  # delay 0.2101: dT/dt = 0.02
    rcv.consume(0.23)  # the tick at 0.22 came just before the arrival
    assert rcv.last_gain == pytest.approx(math.sqrt(1.0 - 0.02), rel=1e-6)  # actual: 0.0


def test_delay_gain_off_applies_full_wave() -> None:
    snd = side(0, 1)
    p1 = send_const(snd, [1.0, 1.0], 0)
    p2 = send_const(snd, [0.2, 0.2], 1)
    rcv = side(1, 0, delay_gain=False)
    rcv.receive(p1.seq, p1.wave, 0.00, 0.10, p1.prev_wave)
    rcv.consume(0.10)
    rcv.receive(p2.seq, p2.wave, 0.01, 0.115, p2.prev_wave)
    rcv.consume(0.115)
    assert rcv.last_gain == 1.0
    assert np.allclose(rcv.s_in, p2.wave)


# =========================================================================== sender side
@settings(max_examples=100, deadline=None)
@given(st.integers(min_value=0, max_value=2**32 - 1), st.integers(1, 30))
def test_sender_books_energy_of_what_it_sends(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    s = side(0, 1, dim=3)
    total_true = 0.0
    prev = np.zeros(3)
    for k in range(n):
        block = rng.normal(size=(M, 3)) * 10.0 ** rng.uniform(-2, 2)
        feed(s, block)
        total_true += sum(packet_energy(row, T_N / M) for row in block)
        pkt = s.finish_period(k)
        assert pkt.seq == k + 1 and pkt.period == k
        assert pkt.energy == pytest.approx(packet_energy(pkt.wave, T_N), rel=1e-15)
        assert np.array_equal(pkt.prev_wave, prev)
        prev = pkt.wave
    assert s.ledger.packets_sent == n
    # compression preserves energy unless a component's period sum is exactly zero
    assert s.ledger.sent_j == pytest.approx(total_true, rel=1e-9)


def test_unknown_policy_rejected() -> None:
    with pytest.raises(ValueError, match="unknown reconstruction policy"):
        side(policy="extrapolate")
