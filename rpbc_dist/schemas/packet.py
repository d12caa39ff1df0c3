"""Wire format of the wave-variable packets exchanged between agents (and through netem).

Fixed, compact, little-endian layout built with :mod:`struct` (no pickling, no self-describing
serialisation; ``zenoh.ext.z_serialize`` is slower and encodes ints as int32, DESIGN §3)::

    offset size  field       type     meaning
    0      1     version     u8       wire version, currently 1
    1      4     run_tag     u32      zlib.crc32 of the run id string (see :func:`run_tag`)
    5      2     src         u16      sending agent id
    7      2     dst         u16      receiving agent id
    9      4     seq         u32      per-channel sequence number
    13     8     t_send_ns   i64      sender's clock at transmission [ns]
    21     4     period      u32      network period index
    25     1     dim         u8       number of wave components
    26     8*dim wave        f64[dim] wave values s
    26+8d  8*dim prev_wave   f64[dim] the sender's wave of the previous period (seq − 1)
    26+16d 8     energy      f64      claimed packet energy e = ½|s|²·T_N

Total size ``34 + 16*dim`` bytes.  ``prev_wave`` is redundancy: when packet seq − 1 is lost,
the receiver credits its energy to the reservoir from this copy (each sequence number at most
once), so isolated losses no longer starve the reservoir (README, "Energy recovery").

:func:`decode` validates everything against what the receiver expects and raises only
:class:`PacketError` (for *any* bytes input), whose ``reason`` is one of :data:`REASONS`:

``"size"``       buffer too short / not exactly the size implied by ``dim`` / not bytes-like
``"version"``    unknown wire version
``"run"``        run tag of another run (stale process, replayed capture)
``"src"``        source id is not the expected peer
``"dst"``        destination id is not this agent
``"dim"``        number of wave components differs from the edge's dimension
``"nonfinite"``  NaN or ±inf in a (previous) wave component or in the energy
``"magnitude"``  a (previous) wave component exceeds ``max_abs`` in absolute value
``"energy"``     negative energy, or (when ``period_s`` is given) energy that is not
                 ½|s|²·period_s within 1e-9 relative
"""

from __future__ import annotations

import math
import struct
import threading
import zlib
from dataclasses import dataclass
from functools import lru_cache

__all__ = [
    "HEADER_SIZE",
    "REASONS",
    "VERSION",
    "PacketError",
    "RejectCounter",
    "WavePacket",
    "decode",
    "encode",
    "packet_energy",
    "packet_size",
    "run_tag",
]

VERSION = 1
"""Current wire version."""

REASONS: tuple[str, ...] = (
    "size",
    "version",
    "run",
    "src",
    "dst",
    "dim",
    "nonfinite",
    "magnitude",
    "energy",
)
"""The fixed set of rejection reasons, in the order the checks are applied."""

_HEADER = struct.Struct("<BIHHIqIB")
HEADER_SIZE = _HEADER.size  # 26
_TRAILER_SIZE = 8  # energy f64
ENERGY_REL_TOL = 1e-9
"""Relative tolerance of the energy check when ``period_s`` is given."""


@lru_cache(maxsize=64)
def _struct_for(dim: int) -> struct.Struct:
    return struct.Struct(f"<BIHHIqIB{2 * dim}dd")


def packet_size(dim: int) -> int:
    """Size in bytes of a packet carrying ``dim`` wave components."""
    return HEADER_SIZE + 16 * dim + _TRAILER_SIZE


def run_tag(run_id: str) -> int:
    """The 32-bit run tag of a run id: ``zlib.crc32(run_id.encode("utf-8"))``."""
    return zlib.crc32(run_id.encode("utf-8")) & 0xFFFFFFFF


def packet_energy(wave: tuple[float, ...] | list[float], period_s: float) -> float:
    """Energy carried by a packet: e = ½ |s|² · T_N (DESIGN §1.4).

    Senders should use this function so that receivers checking with ``period_s`` agree.
    """
    return 0.5 * math.fsum(w * w for w in wave) * period_s


class PacketError(ValueError):
    """A received buffer was rejected.

    Attributes:
        reason: one of :data:`REASONS` (stable, use it for counting).
        detail: human-readable detail (not stable).
    """

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


@dataclass(frozen=True, slots=True)
class WavePacket:
    """One wave-variable packet of the directed channel ``src → dst``.

    Attributes:
        run_tag: :func:`run_tag` of the run id.
        src: sending agent id (u16).
        dst: receiving agent id (u16).
        seq: per-channel sequence number (u32).
        t_send_ns: sender's clock at transmission, ns (i64).
        period: network period index (u32).
        wave: the transmitted wave vector s (len ≤ 255).
        energy: claimed energy ½|s|²·T_N (see :func:`packet_energy`).
        prev_wave: the sender's wave of the previous period (zeros if none; default: zeros).
    """

    run_tag: int
    src: int
    dst: int
    seq: int
    t_send_ns: int
    period: int
    wave: tuple[float, ...]
    energy: float
    prev_wave: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if not self.prev_wave:
            object.__setattr__(self, "prev_wave", (0.0,) * len(self.wave))

    @property
    def dim(self) -> int:
        """Number of wave components."""
        return len(self.wave)


def encode(p: WavePacket) -> bytes:
    """Serialise a packet (see the module docstring for the layout).

    Raises:
        ValueError: a field does not fit its wire type (e.g. ``src`` > 65535, ``dim`` > 255).
    """
    dim = len(p.wave)
    if len(p.prev_wave) != dim:
        raise ValueError(f"prev_wave has {len(p.prev_wave)} components, wave has {dim}")
    if dim > 255:
        raise ValueError(f"wave has {dim} components, at most 255 fit the wire format")
    try:
        return _struct_for(dim).pack(
            VERSION,
            p.run_tag,
            p.src,
            p.dst,
            p.seq,
            p.t_send_ns,
            p.period,
            dim,
            *p.wave,
            *p.prev_wave,
            p.energy,
        )
    except struct.error as exc:
        raise ValueError(f"cannot encode {p!r}: {exc}") from None


def decode(
    buf: bytes | bytearray | memoryview,
    *,
    run_tag: int,
    src: int,
    dst: int,
    dim: int,
    max_abs: float = 1e6,
    period_s: float | None = None,
) -> WavePacket:
    """Parse and validate a received packet.

    Args:
        buf: the received payload.
        run_tag: expected run tag (``run_tag(run_id)``).
        src: expected sender id.
        dst: expected receiver id (this agent).
        dim: expected number of wave components.
        max_abs: largest admissible absolute value of a wave component.
        period_s: if given, the network period T_N; the claimed energy must then equal
            ½|s|²·T_N within :data:`ENERGY_REL_TOL` relative.

    Returns:
        The decoded packet.

    Raises:
        PacketError: for any invalid input (never any other exception); ``reason`` is one of
            :data:`REASONS`.
    """
    if not isinstance(buf, bytes | bytearray | memoryview):
        raise PacketError("size", f"expected a bytes-like object, got {type(buf).__name__}")
    n = len(buf) if not isinstance(buf, memoryview) else buf.nbytes
    if n < HEADER_SIZE + _TRAILER_SIZE:
        raise PacketError("size", f"{n} bytes, shorter than the minimum {HEADER_SIZE + 8}")
    try:
        version, tag, p_src, p_dst, seq, t_send, period, p_dim = _HEADER.unpack_from(buf, 0)
    except (struct.error, TypeError, ValueError) as exc:  # e.g. a non-contiguous memoryview
        raise PacketError("size", f"unreadable header: {exc}") from None
    if version != VERSION:
        raise PacketError("version", f"wire version {version}, expected {VERSION}")
    if tag != run_tag:
        raise PacketError("run", f"run tag {tag:#010x}, expected {run_tag:#010x}")
    if p_src != src:
        raise PacketError("src", f"source {p_src}, expected {src}")
    if p_dst != dst:
        raise PacketError("dst", f"destination {p_dst}, expected {dst}")
    if p_dim != dim:
        raise PacketError("dim", f"{p_dim} wave components, expected {dim}")
    expected_size = packet_size(p_dim)
    if n != expected_size:
        raise PacketError("size", f"{n} bytes, expected {expected_size} for dim={p_dim}")
    try:
        values = struct.unpack_from(f"<{2 * p_dim + 1}d", buf, HEADER_SIZE)
    except (struct.error, TypeError, ValueError) as exc:
        raise PacketError("size", f"unreadable body: {exc}") from None
    wave = values[:p_dim]
    prev = values[p_dim : 2 * p_dim]
    energy = values[2 * p_dim]
    for name, vec in (("wave", wave), ("prev_wave", prev)):
        for i, w in enumerate(vec):
            if not math.isfinite(w):
                raise PacketError("nonfinite", f"{name}[{i}] = {w}")
    if not math.isfinite(energy):
        raise PacketError("nonfinite", f"energy = {energy}")
    for name, vec in (("wave", wave), ("prev_wave", prev)):
        for i, w in enumerate(vec):
            if abs(w) > max_abs:
                raise PacketError("magnitude", f"|{name}[{i}]| = {abs(w):g} > {max_abs:g}")
    if energy < 0.0:
        raise PacketError("energy", f"negative energy {energy:g}")
    if period_s is not None:
        expected = packet_energy(wave, period_s)
        if not math.isclose(energy, expected, rel_tol=ENERGY_REL_TOL, abs_tol=0.0):
            raise PacketError(
                "energy", f"claimed {energy!r}, ½|s|²·T = {expected!r} (T = {period_s} s)"
            )
    return WavePacket(tag, p_src, p_dst, seq, t_send, period, wave, energy, prev)


class RejectCounter:
    """Counts rejected packets per reason, plus accepted ones.

    Safe for one (or more) writer threads (the Zenoh callback thread) and reader threads: the
    counters are updated under a lock, :meth:`snapshot` returns a consistent copy.
    """

    __slots__ = ("_lock", "_counts", "_accepted")

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._counts: dict[str, int] = dict.fromkeys(REASONS, 0)
        self._accepted = 0

    def add(self, reason: str | PacketError) -> None:
        """Count one rejection (a reason string or the :class:`PacketError` itself)."""
        key = reason.reason if isinstance(reason, PacketError) else reason
        if key not in self._counts:
            raise KeyError(f"unknown reject reason {key!r}; expected one of {REASONS}")
        with self._lock:
            self._counts[key] += 1

    def accept(self) -> None:
        """Count one accepted packet."""
        with self._lock:
            self._accepted += 1

    @property
    def accepted(self) -> int:
        """Number of accepted packets."""
        return self._accepted

    def __getitem__(self, reason: str) -> int:
        return self._counts[reason]

    def total(self) -> int:
        """Total number of rejected packets."""
        with self._lock:
            return sum(self._counts.values())

    def snapshot(self) -> dict[str, int]:
        """Copy of the per-reason counts (every reason present, zeros included)."""
        with self._lock:
            return dict(self._counts)

    def __repr__(self) -> str:
        nz = {k: v for k, v in self.snapshot().items() if v}
        return f"RejectCounter(accepted={self._accepted}, rejected={nz})"
