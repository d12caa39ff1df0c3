"""Helpers that build wire packets for tests (valid v2 packets unless told otherwise)."""

from __future__ import annotations

import numpy as np

from rpbc_dist.schemas.packet import WavePacket, wave_energies

T_N = 0.01


def packet(
    tag: int,
    src: int,
    dst: int,
    seq: int,
    waves,
    *,
    t_send_ns: int = 0,
    period: int | None = None,
    incarnation: int = 1,
    e_cum: float | None = None,
    period_s: float = T_N,
) -> WavePacket:
    """A packet of ``src → dst`` whose waves are the rows of ``waves`` (own wave first) and
    whose E_cum is, unless given, the energy of exactly those waves (a consistent packet for
    a receiver that has seen nothing of the channel before)."""
    w = np.atleast_2d(np.asarray(waves, dtype=float))
    if e_cum is None:
        e_cum = float(wave_energies(w, period_s).sum()) if np.isfinite(w).all() else 0.0
    return WavePacket(
        tag, src, dst, incarnation, seq, t_send_ns, seq if period is None else period, e_cum, w
    )
