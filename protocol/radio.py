"""Compact radio packets for the Crazyflie's P2P link: at most :data:`MTU` = 60 bytes each.

Every packet is ``header | body | crc``:

* byte 0: ``kind << 4 | version`` (kinds: 1 pose, 2 point-set chunk, 3 transform; version 1);
* byte 1: sender id (uint8);
* the body, little-endian, fixed layout per kind (below);
* the last byte: CRC-8 (polynomial 0x07) of everything before it, so that corrupted bytes are
  rejected rather than decoded into a plausible but wrong value.

Bodies:

* pose (:class:`PosePacket`, 17 bytes in all): tick uint32, x and y int32 [mm], heading
  int16 [centi-degrees, (−18000, 18000]] — the sender's pose in its own map frame.
* point-set chunk (:class:`PointsChunk`, 6 + 2 n bytes, n ≤ 27): set id uint8, chunk index
  uint8, chunk count uint8, then n map cell indices uint16 (``row * size + col``, see
  :func:`agent.points.points_to_indices`). Each chunk stands alone: a receiver may use the points
  of any chunk it got; losing the others loses only their points.
* transform (:class:`TransformPacket`, 21 bytes): tick uint32, from id uint8, to id uint8,
  x and y int32 [mm], theta int16 [centi-degrees], residual uint8 [mm, saturated at 255],
  overlap uint8 [percent] — ``T_to<-from`` maps the ``from`` agent's map frame into the
  ``to`` agent's.

:func:`decode_radio` returns one of the three dataclasses or raises :class:`RadioDecodeError`
(a ``ValueError``) for anything malformed: empty, oversized, truncated or padded, unknown kind
or version, bad CRC, out-of-range fields.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import cache

MTU = 60
VERSION = 1
KIND_POSE = 1
KIND_POINTS = 2
KIND_TRANSFORM = 3

_HEAD = struct.Struct("<BB")
_POSE = struct.Struct("<Iiih")
_CHUNK = struct.Struct("<BBB")
_TRANSFORM = struct.Struct("<IBBiihBB")
#: Cells per point-set chunk: (MTU − header 2 − chunk header 3 − CRC 1) / 2.
CELLS_PER_CHUNK = (MTU - _HEAD.size - _CHUNK.size - 1) // 2
#: Bytes of a pose packet: header 2, body, CRC 1.
POSE_BYTES = _HEAD.size + _POSE.size + 1


class RadioDecodeError(ValueError):
    """The bytes are not a valid radio packet."""


@cache
def _crc_table() -> tuple[int, ...]:
    table = []
    for b in range(256):
        c = b
        for _ in range(8):
            c = ((c << 1) ^ 0x07) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        table.append(c)
    return tuple(table)


def crc8(data: bytes) -> int:
    """CRC-8 (polynomial 0x07, initial 0) of ``data``."""
    t = _crc_table()
    c = 0
    for b in data:
        c = t[c ^ b]
    return c


def _seal(kind: int, sender: int, body: bytes) -> bytes:
    if not 0 <= sender <= 255:
        raise ValueError(f"sender id {sender} out of 0..255")
    raw = _HEAD.pack(kind << 4 | VERSION, sender) + body
    out = raw + bytes([crc8(raw)])
    if len(out) > MTU:
        raise ValueError(f"packet of {len(out)} bytes exceeds the {MTU}-byte MTU")
    return out


def _mm(v_m: float) -> int:
    v = round(v_m * 1000.0)
    if not -(2**31) <= v < 2**31:
        raise ValueError(f"{v_m} m out of the int32 mm range")
    return v


def _cdeg(theta_rad: float) -> int:
    """Heading [rad] as centi-degrees wrapped to (−18000, 18000]."""
    c = round(math.degrees(theta_rad) * 100.0) % 36000
    return c - 36000 if c > 18000 else c


def _check_cdeg(c: int) -> None:
    if not -18000 < c <= 18000:
        raise ValueError(f"heading {c} cdeg out of (-18000, 18000]")


@dataclass(frozen=True)
class PosePacket:
    """A sender's pose in its own map frame: x, y [mm], heading [centi-degrees], at ``tick``."""

    sender: int
    tick: int
    x_mm: int
    y_mm: int
    theta_cdeg: int

    @classmethod
    def from_si(cls, sender: int, tick: int, pose: tuple[float, float, float]) -> PosePacket:
        """Built from ``pose = (x [m], y [m], heading [rad])`` (rounded to mm and
        centi-degrees, heading wrapped)."""
        x_m, y_m, theta_rad = pose
        return cls(sender, tick, _mm(x_m), _mm(y_m), _cdeg(theta_rad))

    @property
    def x_m(self) -> float:
        """x [m]."""
        return self.x_mm / 1000.0

    @property
    def y_m(self) -> float:
        """y [m]."""
        return self.y_mm / 1000.0

    @property
    def theta_rad(self) -> float:
        """Heading [rad]."""
        return math.radians(self.theta_cdeg / 100.0)


@dataclass(frozen=True)
class PointsChunk:
    """One chunk of a sender's sparse point set: map cell indices ``row * size + col``.

    ``set_id`` (uint8, wrapping) names the extraction the chunk belongs to; ``index`` of
    ``count`` places it; ``cells`` are its points.
    """

    sender: int
    set_id: int
    index: int
    count: int
    cells: tuple[int, ...]


@dataclass(frozen=True)
class TransformPacket:
    """``T_to<-from`` as known by ``sender`` at ``tick``: x, y [mm], theta [centi-degrees],
    ICP residual [mm] (saturated at 255) and overlap [percent]."""

    sender: int
    tick: int
    from_id: int
    to_id: int
    x_mm: int
    y_mm: int
    theta_cdeg: int
    residual_mm: int
    overlap_pct: int

    @classmethod
    def from_si(
        cls,
        sender: int,
        tick: int,
        link: tuple[int, int],
        T: tuple[float, float, float],
        residual_m: float,
        overlap: float,
    ) -> TransformPacket:
        """``T = (x [m], y [m], theta [rad])`` of ``link = (from_id, to_id)``, with its residual
        [m] and overlap fraction (rounded and saturated)."""
        from_id, to_id = link
        x_m, y_m, theta_rad = T
        res = min(255, max(0, round(residual_m * 1000.0))) if math.isfinite(residual_m) else 255
        ov = min(100, max(0, round(overlap * 100.0)))
        return cls(sender, tick, from_id, to_id, _mm(x_m), _mm(y_m), _cdeg(theta_rad), res, ov)

    @property
    def T(self) -> tuple[float, float, float]:  # noqa: N802 - T, as in agent.icp
        """``(x [m], y [m], theta [rad])``."""
        return self.x_mm / 1000.0, self.y_mm / 1000.0, math.radians(self.theta_cdeg / 100.0)

    @property
    def residual_m(self) -> float:
        """ICP residual [m]."""
        return self.residual_mm / 1000.0


RadioPacket = PosePacket | PointsChunk | TransformPacket


def encode_pose(p: PosePacket) -> bytes:
    """:data:`POSE_BYTES` bytes."""
    _check_cdeg(p.theta_cdeg)
    try:
        body = _POSE.pack(p.tick, p.x_mm, p.y_mm, p.theta_cdeg)
    except struct.error as e:
        raise ValueError(f"pose field out of range: {e}") from None
    return _seal(KIND_POSE, p.sender, body)


def encode_chunk(c: PointsChunk) -> bytes:
    """6 + 2 × len(cells) bytes (at most :data:`CELLS_PER_CHUNK` cells)."""
    if not 0 <= c.index < c.count <= 255 or not 0 <= c.set_id <= 255:
        raise ValueError(f"bad chunk numbering: set {c.set_id} index {c.index} of {c.count}")
    if len(c.cells) > CELLS_PER_CHUNK:
        raise ValueError(f"{len(c.cells)} cells exceed {CELLS_PER_CHUNK} per chunk")
    try:
        cells = struct.pack(f"<{len(c.cells)}H", *c.cells)
    except struct.error as e:
        raise ValueError(f"cell index out of uint16: {e}") from None
    return _seal(KIND_POINTS, c.sender, _CHUNK.pack(c.set_id, c.index, c.count) + cells)


def encode_points(sender: int, set_id: int, cells: Iterable[int]) -> list[bytes]:
    """A point set (cell indices) split into self-contained chunks of ≤ :data:`MTU` bytes.

    An empty set is one chunk with no cells (so receivers learn it is empty).
    """
    cs = [int(c) for c in cells]
    n = max(1, -(-len(cs) // CELLS_PER_CHUNK))
    if n > 255:
        raise ValueError(f"{len(cs)} cells need {n} chunks (> 255)")
    sid = set_id % 256
    return [
        encode_chunk(
            PointsChunk(
                sender, sid, k, n, tuple(cs[k * CELLS_PER_CHUNK : (k + 1) * CELLS_PER_CHUNK])
            )
        )
        for k in range(n)
    ]


def encode_transform(t: TransformPacket) -> bytes:
    """21 bytes."""
    _check_cdeg(t.theta_cdeg)
    try:
        body = _TRANSFORM.pack(
            t.tick,
            t.from_id,
            t.to_id,
            t.x_mm,
            t.y_mm,
            t.theta_cdeg,
            t.residual_mm,
            t.overlap_pct,
        )
    except struct.error as e:
        raise ValueError(f"transform field out of range: {e}") from None
    if t.overlap_pct > 100:
        raise ValueError(f"overlap {t.overlap_pct} % > 100")
    return _seal(KIND_TRANSFORM, t.sender, body)


def decode_radio(data: bytes) -> RadioPacket:
    """Decode one packet; raises :class:`RadioDecodeError` for anything malformed."""
    if not isinstance(data, bytes | bytearray | memoryview):
        raise RadioDecodeError(f"expected bytes, got {type(data).__name__}")
    raw = bytes(data)
    if len(raw) > MTU:
        raise RadioDecodeError(f"{len(raw)} bytes exceed the {MTU}-byte MTU")
    if len(raw) < _HEAD.size + 1:
        raise RadioDecodeError(f"truncated: {len(raw)} bytes")
    if crc8(raw[:-1]) != raw[-1]:
        raise RadioDecodeError("CRC mismatch")
    kv, sender = _HEAD.unpack_from(raw)
    kind, version = kv >> 4, kv & 0x0F
    if version != VERSION:
        raise RadioDecodeError(f"unsupported version {version}")
    body = raw[_HEAD.size : -1]
    if kind == KIND_POSE:
        if len(body) != _POSE.size:
            raise RadioDecodeError(f"pose body of {len(body)} bytes, expected {_POSE.size}")
        tick, x, y, th = _POSE.unpack(body)
        if not -18000 < th <= 18000:
            raise RadioDecodeError(f"heading {th} cdeg out of range")
        return PosePacket(sender, tick, x, y, th)
    if kind == KIND_POINTS:
        if len(body) < _CHUNK.size or (len(body) - _CHUNK.size) % 2:
            raise RadioDecodeError(f"chunk body of {len(body)} bytes")
        sid, idx, cnt = _CHUNK.unpack_from(body)
        if not idx < cnt:
            raise RadioDecodeError(f"chunk index {idx} of {cnt}")
        n = (len(body) - _CHUNK.size) // 2
        cells = struct.unpack_from(f"<{n}H", body, _CHUNK.size)
        return PointsChunk(sender, sid, idx, cnt, tuple(cells))
    if kind == KIND_TRANSFORM:
        if len(body) != _TRANSFORM.size:
            raise RadioDecodeError(f"transform body of {len(body)} bytes")
        tick, fi, ti, x, y, th, res, ov = _TRANSFORM.unpack(body)
        if not -18000 < th <= 18000 or ov > 100:
            raise RadioDecodeError("transform field out of range")
        return TransformPacket(sender, tick, fi, ti, x, y, th, res, ov)
    raise RadioDecodeError(f"unknown kind {kind}")


class PointSetAssembler:
    """Collects point-set chunks per sender; any subset of a set's chunks is usable.

    :meth:`add` keeps, per sender, the chunks of its newest set id (a different set id
    replaces the held set: ids wrap, so "different" rather than "greater" means newer).
    :meth:`cells` returns the union of the cells received so far for a sender's current set.
    """

    def __init__(self) -> None:
        self._sets: dict[int, tuple[int, int, dict[int, tuple[int, ...]]]] = {}
        self._n_cells: dict[int, int] = {}  # per sender: the cells its held chunks carry
        self._senders: tuple[int, ...] = ()

    def add(self, chunk: PointsChunk) -> None:
        """Record one chunk."""
        s = chunk.sender
        held = self._sets.get(s)
        if held is None or held[0] != chunk.set_id or held[1] != chunk.count:
            held = (chunk.set_id, chunk.count, {})
            self._sets[s] = held
            self._n_cells[s] = 0
        old = held[2].get(chunk.index)
        held[2][chunk.index] = chunk.cells
        self._n_cells[s] += len(chunk.cells) - (0 if old is None else len(old))

    def cells(self, sender: int) -> list[int]:
        """The sender's received cells, in chunk order."""
        held = self._sets.get(sender)
        if held is None:
            return []
        return [c for k in sorted(held[2]) for c in held[2][k]]

    def n_cells(self, sender: int) -> int:
        """How many cells :meth:`cells` would return, without building the list."""
        return self._n_cells.get(sender, 0)

    def total_cells(self) -> int:
        """The cells held of every sender (the sum of :meth:`n_cells`)."""
        return sum(self._n_cells.values())

    def set_id(self, sender: int) -> int | None:
        """The sender's current set id, if any."""
        held = self._sets.get(sender)
        return None if held is None else held[0]

    def senders(self) -> Sequence[int]:
        """Senders with a set held, in order (senders are only ever added: the sorted list
        is kept until one is)."""
        if len(self._senders) != len(self._sets):
            self._senders = tuple(sorted(self._sets))
        return self._senders
