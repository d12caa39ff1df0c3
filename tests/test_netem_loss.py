"""Loss processes of the channel emulator (rpbc_dist.netem.loss)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rpbc_dist.netem.loss import (
    BernoulliLossProcess,
    GilbertElliottLossProcess,
    LossProcess,
    NoLossProcess,
)
from rpbc_dist.netem.registry import build_impairment as build_loss
from rpbc_dist.netem.registry import impairment_kinds
from rpbc_dist.netem.rng import UniformSource, channel_rng
from rpbc_dist.schemas.network import BernoulliLoss, GilbertElliottLoss, NoLoss

N = 100_000


def _drops(proc: LossProcess, n: int = N) -> np.ndarray:
    drop = proc.drop
    return np.fromiter((drop(0.01 * k) for k in range(n)), dtype=bool, count=n)


def test_registry_and_build() -> None:
    kinds = impairment_kinds("loss")
    for cfg_type in (NoLoss, BernoulliLoss, GilbertElliottLoss):
        assert kinds[cfg_type.model_fields["kind"].default].params_type is cfg_type
    rng = np.random.default_rng(0)
    assert isinstance(build_loss(NoLoss(), rng), NoLossProcess)
    assert isinstance(build_loss(BernoulliLoss(p=0.1), rng), BernoulliLossProcess)
    assert isinstance(
        build_loss(GilbertElliottLoss(p_gb=0.1, p_bg=0.5), rng), GilbertElliottLossProcess
    )
    with pytest.raises(ValueError, match="unknown impairment kind"):
        build_loss(object(), rng)


def test_no_loss() -> None:
    assert not _drops(build_loss(NoLoss(), np.random.default_rng(0)), 1000).any()


@settings(max_examples=20, deadline=None, derandomize=True)
@given(p=st.floats(0.0, 1.0), seed=st.integers(0, 2**32))
def test_bernoulli_rate(p: float, seed: int) -> None:
    # σ of the rate over 1e5 packets ≤ 0.0016, so ±2 % is > 12 σ.
    rate = _drops(build_loss(BernoulliLoss(p=p), channel_rng(seed, 0, 1, "loss"))).mean()
    assert abs(rate - p) <= 0.02


def test_bernoulli_extremes() -> None:
    rng = np.random.default_rng(0)
    assert not _drops(build_loss(BernoulliLoss(p=0.0), rng), 10_000).any()
    assert _drops(build_loss(BernoulliLoss(p=1.0), rng), 10_000).all()


def ge_asymptotic_variance(p_gb: float, p_bg: float, lg: float, lb: float) -> float:
    """lim n·Var(mean drop rate) of a stationary Gilbert–Elliott process.

    X_k = f(S_k) + ε_k with f = loss probability of the state and ε_k independent noise of
    variance f(1 − f).  The two-state chain has second eigenvalue λ = 1 − p_gb − p_bg, so
    Cov(f(S_0), f(S_k)) = Var_π(f) λ^k and Σ_k over all lags gives Var_π(f)(1 + λ)/(1 − λ).
    """
    pi_b = p_gb / (p_gb + p_bg)
    pi_g = 1.0 - pi_b
    lam = 1.0 - p_gb - p_bg
    var_f = pi_g * pi_b * (lb - lg) ** 2
    noise = pi_g * lg * (1 - lg) + pi_b * lb * (1 - lb)
    return var_f * (1 + lam) / (1 - lam) + noise


@settings(max_examples=25, deadline=None, derandomize=True)
@given(
    p_gb=st.floats(0.01, 1.0),
    p_bg=st.floats(0.01, 1.0),
    lg=st.floats(0.0, 1.0),
    lb=st.floats(0.0, 1.0),
    seed=st.integers(0, 2**32),
)
def test_gilbert_elliott_stationary_rate(
    p_gb: float, p_bg: float, lg: float, lb: float, seed: int
) -> None:
    cfg = GilbertElliottLoss(p_gb=p_gb, p_bg=p_bg, loss_good=lg, loss_bad=lb)
    proc = build_loss(cfg, channel_rng(seed, 2, 1, "loss"))
    assert isinstance(proc, GilbertElliottLossProcess)
    assert proc.stationary_loss == pytest.approx(cfg.stationary_loss)
    rate = _drops(proc).mean()
    # The process starts in its stationary distribution, so the rate is unbiased; 5 σ
    # (CLT for the Markov chain) plus a floor for the nearly deterministic cases.
    sigma = math.sqrt(ge_asymptotic_variance(p_gb, p_bg, lg, lb) / N)
    assert abs(rate - cfg.stationary_loss) <= 5.0 * sigma + 1e-3


def test_gilbert_elliott_bursts() -> None:
    # loss_bad = 1, loss_good = 0: loss bursts are the bad sojourns, geometric with mean 1/p_bg.
    proc = build_loss(GilbertElliottLoss(p_gb=0.02, p_bg=0.25), channel_rng(1, 0, 1, "loss"))
    d = _drops(proc, 200_000).astype(np.int8)
    edges = np.diff(np.concatenate(([0], d, [0])))
    lengths = np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)
    # ~3700 bursts, σ of a geometric(0.25) length ≈ 3.5 → σ of the mean ≈ 0.06
    assert abs(lengths.mean() - 4.0) < 0.3
    assert abs(d.mean() - 0.02 / 0.27) < 0.01


def test_gilbert_elliott_one_transition_per_packet() -> None:
    # p_gb = p_bg = 1: the state flips at every packet, so drops alternate exactly.
    proc = build_loss(GilbertElliottLoss(p_gb=1.0, p_bg=1.0), np.random.default_rng(3))
    d = _drops(proc, 1000)
    assert (d[1:] != d[:-1]).all()


def test_gilbert_elliott_resume_keeps_state() -> None:
    src = UniformSource(np.random.default_rng(0))
    a = GilbertElliottLossProcess(0.1, 0.1, 0.0, 1.0, src, bad=True)
    b = GilbertElliottLossProcess(0.3, 0.3, 0.0, 1.0, src, bad=False)
    b.resume(a)
    assert b.bad
    b.resume(BernoulliLossProcess(0.5, src))  # other kinds: nothing to take over
    assert b.bad


def test_gilbert_elliott_rejects_bad_parameters() -> None:
    src = UniformSource(np.random.default_rng(0))
    with pytest.raises(ValueError):
        GilbertElliottLossProcess(0.0, 0.0, 0.0, 1.0, src)
    with pytest.raises(ValueError):
        GilbertElliottLossProcess(0.1, 1.5, 0.0, 1.0, src)
