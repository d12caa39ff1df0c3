"""The steady-state receive of the vector engine: packets that are all plain accepted ones
(:meth:`rpbc_dist.wvm.edge.EdgeSide.receive` on an established channel with the fixed-depth
playout, docs/design.md §1.4b), as few numpy calls as possible.

Both functions take a :class:`~rpbc_dist.runner.vector_cmm.VecEdges` that is *warm*
(``VecEdges._is_warm``: every channel has had its first packet, one common playout
configuration without adaptive depth), check first and return None with nothing changed when a
packet is not a plain accepted one (the general path then takes it):

* :func:`receive_round` — one packet per channel (a *round*);
* :func:`receive_tick` — every packet drained at one tick, several on some channels, in the
  per-channel order of the rounds: the checks that need the previous packet's state (the
  lattice minimum o, the highest sequence number) and the ageing minimum
  o ← min(o + ρ·Δt, t_recv − k·T_N) run rank by rank on integers, the rest once for the tick.
  For increasing sequence numbers within a channel the highest one carries the largest E_cum
  (E_cum never decreases), so the ledger's maxima are those of each channel's last packet.
"""

from __future__ import annotations

import numpy as np

from rpbc_dist.runner.vector_ops import I0, _all, _any, _imax, _imin

_MEGA = np.array(1_000_000)  #: drift_ppm · Δt [ns] // 10⁶: the ageing [ns]


def _book(ed, c: np.ndarray, e: np.ndarray, seq: np.ndarray, hi: np.ndarray) -> None:
    """Highest sequence number, its E_cum and start-up energy, and E_arr of edge sides ``e``
    (distinct) after their packet ``seq`` of channel ``c``; ``hi``: their highest before."""
    q = ed._rows(c, seq)
    e_cum, su = ed.ecum_hist.take(q), ed.su_hist.take(q)
    up = seq > hi
    if not _all(up):
        e_cum_h = np.where(up, e_cum, ed.cum_e[e])
        su_h = np.where(up, su, ed.h_startup[e])
        seq_h = np.maximum(seq, hi)
    else:
        e_cum_h, su_h, seq_h = e_cum, su, seq
    ed.highest[e], ed.cum_e[e], ed.h_startup[e] = seq_h, e_cum_h, su_h  # (h_sent is cum_e)
    arrived = e_cum - ed.cum_offset[e]
    ed.arrived[e] = np.maximum(arrived, ed.arrived[e])


def receive_round(ed, c: np.ndarray, seq: np.ndarray, t_recv: np.ndarray) -> np.ndarray | None:
    """``VecEdges.receive`` for a round in which every packet is accepted and on time; status
    codes (all 0), or None with nothing changed."""
    pl, e = ed.playout, ed.peer[c]
    T = ed._wT
    transit = t_recv - seq * T
    o_e, nxt, hi = pl.o[e], pl.next_slot[e], ed.highest[e]
    bad = transit < np.maximum(o_e, I0) - ed._wlead
    bad |= seq == hi
    bad |= seq < nxt
    seq_min = _imin(seq)
    if _any(bad) or ed.seq - seq_min + ed.R + 1 >= ed.Lh:
        return None
    ed._counted.append(e)
    _book(ed, c, e, seq, hi)
    # Playout._observe, established channel, fixed depth
    age = np.maximum(I0, t_recv - pl.t_last[e]) * ed._wdrift // _MEGA
    o_new = np.minimum(o_e + age, transit)
    off = o_new - pl.o_play[e]
    mv = off > ed._wT2
    mv |= off < ed._wTn
    if _any(mv):
        em = e[mv]
        pl.o_play[em] += ((off[mv] + ed._wT2) // T) * T
    pl.o[e] = o_new
    pl.t_last[e] = t_recv
    if _any(pl.late_run):
        pl.late_run[e] = 0
    n = ed._R1 if seq_min > ed.R else np.minimum(seq, ed.R + 1)
    pl._store(e, seq, n, nxt)
    return np.zeros(len(e), dtype=np.int64)


def _observe(ed, eg, start, sizes, transit, t_recv, ranks: int):
    """The lattice state (o, o_play, t_last) of the edge sides ``eg`` after their runs of
    packets (run g: positions start[g] … start[g] + sizes[g] − 1), rank by rank as
    ``Playout._observe`` does; None if a packet is too early for its lattice (the check of
    :func:`receive_round`, against the o left by the channel's previous packet)."""
    pl, T, T2 = ed.playout, ed._wT, ed._wT2
    o, op, tl = pl.o[eg], pl.o_play[eg], pl.t_last[eg]  # copies
    sel = np.arange(len(eg))
    for r in range(ranks):
        if r:
            sel = (sizes > r).nonzero()[0]
        idx = start[sel] + r
        x, tr, og = transit[idx], t_recv[idx], o[sel]
        if _any(x < np.maximum(og, I0) - ed._wlead):
            return None
        age = np.maximum(I0, tr - tl[sel]) * ed._wdrift // _MEGA
        on = np.minimum(og + age, x)
        off = on - op[sel]
        mv = off > T2
        mv |= off < ed._wTn
        if _any(mv):
            m = sel[mv]
            op[m] += ((off[mv] + T2) // T) * T
        o[sel] = on
        tl[sel] = tr
    return o, op, tl


def receive_tick(ed, c, seq, t_recv, order: np.ndarray, rank: np.ndarray) -> np.ndarray | None:
    """``VecEdges.receive`` of every packet drained at one tick (``order``: the packets
    grouped by channel, delivery order within; ``rank``: each packet's place in its channel's
    run), taken round by round's result at once; status codes (all 0), or None with nothing
    changed when a packet is not a plain accepted one or a channel's sequence numbers do not
    increase."""
    pl = ed.playout
    cs, qs, ts, rs = c[order], seq[order], t_recv[order], rank[order]
    es = ed.peer[cs]
    first = rs == 0
    start = first.nonzero()[0]
    n = len(cs)
    last = np.empty(len(start), dtype=np.int64)
    last[:-1] = start[1:] - 1
    last[-1] = n - 1
    sizes = last - start + 1
    eg = es[start]
    lo = pl.next_slot[es]
    bad = qs < lo
    bad |= qs == ed.highest[es]
    bad[1:] |= (qs[1:] <= qs[:-1]) & ~first[1:]  # increasing within a channel
    seq_min = _imin(qs)
    if _any(bad) or ed.seq - seq_min + ed.R + 1 >= ed.Lh:
        return None
    transit = ts - qs * ed._wT
    lattice = _observe(ed, eg, start, sizes, transit, ts, _imax(sizes))
    if lattice is None:
        return None
    ed._counted.append(es)
    _book(ed, cs[last], eg, qs[last], ed.highest[eg])
    pl.o[eg], pl.o_play[eg], pl.t_last[eg] = lattice
    if _any(pl.late_run):
        pl.late_run[eg] = 0
    nw = ed._R1 if seq_min > ed.R else np.minimum(qs, ed.R + 1)
    if not pl.store_runs(es, qs, nw, lo, first, last):
        for r in range(_imax(sizes)):
            sel = (rs == r).nonzero()[0]
            pl._store(es[sel], qs[sel], nw if nw.ndim == 0 else nw[sel], lo[sel])
    return np.zeros(n, dtype=np.int64)
