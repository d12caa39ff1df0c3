"""Wire packet: roundtrip, every rejection reason, fuzzing (only PacketError ever escapes)."""

from __future__ import annotations

import math
import struct
import threading
import zlib

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rpbc_dist.schemas.packet import (
    HEADER_SIZE,
    REASONS,
    PacketError,
    RejectCounter,
    WavePacket,
    decode,
    encode,
    packet_energy,
    packet_size,
    run_tag,
)

TAG = run_tag("run-1")
T_N = 0.01


def make(wave: tuple[float, ...] = (0.1, -0.2, 0.3), **kw: object) -> WavePacket:
    fields: dict[str, object] = dict(
        run_tag=TAG,
        src=1,
        dst=2,
        seq=7,
        t_send_ns=-123_456_789,
        period=42,
        wave=wave,
        energy=packet_energy(wave, T_N),
    )
    fields.update(kw)
    return WavePacket(**fields)  # type: ignore[arg-type]


def dec(buf: object, dim: int = 3, **kw: object) -> WavePacket:
    args: dict[str, object] = dict(run_tag=TAG, src=1, dst=2, dim=dim, period_s=T_N)
    args.update(kw)
    return decode(buf, **args)  # type: ignore[arg-type]


def test_run_tag_is_crc32() -> None:
    assert run_tag("abc") == zlib.crc32(b"abc")
    assert run_tag("a") != run_tag("b")


def test_layout_and_size() -> None:
    p = make(prev_wave=(1.0, 2.0, 3.0))
    buf = encode(p)
    assert len(buf) == packet_size(3) == HEADER_SIZE + 2 * 3 * 8 + 8 == 82
    assert buf[0] == 1  # version first
    assert struct.unpack_from("<I", buf, 1)[0] == TAG
    assert struct.unpack_from("<HH", buf, 5) == (1, 2)
    assert buf[25] == 3  # dim
    assert struct.unpack_from("<3d", buf, HEADER_SIZE) == p.wave
    assert struct.unpack_from("<3d", buf, HEADER_SIZE + 24) == (1.0, 2.0, 3.0)  # prev_wave
    assert struct.unpack_from("<d", buf, HEADER_SIZE + 48)[0] == p.energy


def test_prev_wave_defaults_to_zeros_and_is_validated() -> None:
    assert make().prev_wave == (0.0, 0.0, 0.0)
    assert _reason(encode(make(prev_wave=(0.0, math.nan, 0.0)))) == "nonfinite"
    assert _reason(encode(make(prev_wave=(0.0, 1e9, 0.0)))) == "magnitude"
    with pytest.raises(ValueError):
        encode(make(prev_wave=(1.0,)))


@settings(max_examples=200, deadline=None)
@given(
    wave=st.lists(st.floats(-1e6, 1e6, allow_nan=False), min_size=0, max_size=8).map(tuple),
    seq=st.integers(0, 2**32 - 1),
    t=st.integers(-(2**63), 2**63 - 1),
    period=st.integers(0, 2**32 - 1),
    src=st.integers(0, 65535),
    dst=st.integers(0, 65535),
)
def test_roundtrip(
    wave: tuple[float, ...], seq: int, t: int, period: int, src: int, dst: int
) -> None:
    p = WavePacket(TAG, src, dst, seq, t, period, wave, packet_energy(wave, T_N))
    q = decode(encode(p), run_tag=TAG, src=src, dst=dst, dim=len(wave), period_s=T_N)
    assert q == p
    assert q.dim == len(wave)


def test_decode_accepts_bytearray_and_memoryview() -> None:
    buf = encode(make())
    assert dec(bytearray(buf)) == make()
    assert dec(memoryview(buf)) == make()


def test_encode_rejects_out_of_range_fields() -> None:
    with pytest.raises(ValueError):
        encode(make(src=70000))
    with pytest.raises(ValueError):
        encode(make(seq=-1))
    with pytest.raises(ValueError):
        encode(make(wave=tuple([0.0] * 256), energy=0.0))


def _reason(buf: object, **kw: object) -> str:
    with pytest.raises(PacketError) as ei:
        dec(buf, **kw)
    assert ei.value.reason in REASONS
    assert ei.value.detail
    return ei.value.reason


def test_every_reason() -> None:
    good = encode(make())
    seen = set()

    seen.add(_reason(good[:10]))  # size: short
    seen.add(_reason(good + b"\0"))  # size: long
    seen.add(_reason("not bytes"))  # size: not bytes-like
    assert _reason(good[:-1]) == "size"
    bad_version = bytes([2]) + good[1:]
    seen.add(_reason(bad_version))
    assert _reason(bad_version) == "version"
    assert _reason(encode(make(run_tag=run_tag("other")))) == "run"
    assert _reason(encode(make(src=5))) == "src"
    assert _reason(encode(make(dst=5))) == "dst"
    assert _reason(good, dim=2) == "dim"
    assert _reason(encode(make(wave=(0.1, math.nan, 0.3)))) == "nonfinite"
    assert _reason(encode(make(wave=(0.1, 0.2, math.inf)))) == "nonfinite"
    assert _reason(encode(make(energy=math.nan))) == "nonfinite"
    assert _reason(encode(make(wave=(0.1, 2e6, 0.3)))) == "magnitude"
    assert _reason(good, max_abs=0.25) == "magnitude"
    assert _reason(encode(make(energy=-1.0))) == "energy"
    tampered = make()
    tampered = make(energy=tampered.energy * (1 + 1e-6))
    assert _reason(encode(tampered)) == "energy"
    # without period_s only the sign of the energy is checked
    assert dec(encode(tampered), period_s=None) == tampered
    seen |= {"run", "src", "dst", "dim", "nonfinite", "magnitude", "energy"}
    assert seen == set(REASONS)


def test_energy_tolerance_is_relative() -> None:
    p = make()
    ok = make(energy=p.energy * (1 + 1e-11))
    assert dec(encode(ok)) == ok
    zero = make(wave=(0.0, 0.0, 0.0), energy=0.0)
    assert dec(encode(zero)) == zero
    assert _reason(encode(make(wave=(0.0, 0.0, 0.0), energy=1e-300))) == "energy"


# ---- fuzzing -------------------------------------------------------------------------------

_GOOD = [encode(make(wave=tuple(0.1 * i for i in range(d)))) for d in (0, 1, 3)]


def _check_decode(buf: bytes, dim: int, period_s: float | None) -> None:
    try:
        p = decode(buf, run_tag=TAG, src=1, dst=2, dim=dim, max_abs=1e6, period_s=period_s)
    except PacketError as exc:
        assert exc.reason in REASONS
        return
    # whatever got through satisfies every invariant
    assert len(p.wave) == dim
    assert all(math.isfinite(w) and abs(w) <= 1e6 for w in p.wave)
    assert math.isfinite(p.energy) and p.energy >= 0
    if period_s is not None:
        assert math.isclose(p.energy, packet_energy(p.wave, period_s), rel_tol=1e-9)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(buf=st.binary(max_size=200), dim=st.integers(0, 4), use_t=st.booleans())
def test_fuzz_random_bytes(buf: bytes, dim: int, use_t: bool) -> None:
    _check_decode(buf, dim, T_N if use_t else None)


@settings(max_examples=300, deadline=None)
@given(which=st.integers(0, 2), cut=st.integers(0, 100), use_t=st.booleans())
def test_fuzz_truncations(which: int, cut: int, use_t: bool) -> None:
    good = _GOOD[which]
    dim = (0, 1, 3)[which]
    _check_decode(good[: min(cut, len(good))], dim, T_N if use_t else None)


@settings(max_examples=500, deadline=None)
@given(
    which=st.integers(0, 2),
    flips=st.lists(st.integers(0, 8 * 60 - 1), min_size=1, max_size=4),
    use_t=st.booleans(),
)
def test_fuzz_bit_flips(which: int, flips: list[int], use_t: bool) -> None:
    buf = bytearray(_GOOD[which])
    for bit in flips:
        if bit // 8 < len(buf):
            buf[bit // 8] ^= 1 << (bit % 8)
    _check_decode(bytes(buf), (0, 1, 3)[which], T_N if use_t else None)


@settings(max_examples=200, deadline=None)
@given(
    wave=st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=4).map(tuple),
    energy=st.floats(allow_nan=True, allow_infinity=True),
)
def test_fuzz_any_float_values(wave: tuple[float, ...], energy: float) -> None:
    buf = encode(make(wave=wave, energy=energy))
    _check_decode(buf, len(wave), T_N)
    _check_decode(buf, len(wave), None)


# ---- counter -------------------------------------------------------------------------------


def test_reject_counter_threads() -> None:
    c = RejectCounter()
    n = 20_000

    def producer() -> None:
        for i in range(n):
            if i % 2:
                c.add(REASONS[i % len(REASONS)])
            else:
                c.accept()

    t = threading.Thread(target=producer)
    t.start()
    while t.is_alive():
        snap = c.snapshot()
        assert set(snap) == set(REASONS)
        assert all(v >= 0 for v in snap.values())
    t.join()
    assert c.total() == n // 2
    assert c.accepted == n // 2
    c.add(PacketError("dim", "x"))
    assert c["dim"] == c.snapshot()["dim"]
    with pytest.raises(KeyError):
        c.add("bogus")
    assert "accepted" in repr(c)
