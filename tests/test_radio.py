"""Radio packets: round trips, the 60-byte MTU, chunk loss, malformed bytes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol.radio import (
    CELLS_PER_CHUNK,
    MTU,
    PointsChunk,
    PointSetAssembler,
    PosePacket,
    RadioDecodeError,
    RadioPacket,
    TransformPacket,
    crc8,
    decode_radio,
    encode_chunk,
    encode_points,
    encode_pose,
    encode_transform,
)
from tests.reference_align import pose_columns


def _encode(p: RadioPacket) -> bytes:
    """Any one packet's bytes."""
    if isinstance(p, PosePacket):
        return encode_pose(p)
    if isinstance(p, PointsChunk):
        return encode_chunk(p)
    return encode_transform(p)


poses = st.builds(
    PosePacket,
    sender=st.integers(0, 255),
    tick=st.integers(0, 2**32 - 1),
    x_mm=st.integers(-(2**31), 2**31 - 1),
    y_mm=st.integers(-(2**31), 2**31 - 1),
    theta_cdeg=st.integers(-17999, 18000),
)
transforms = st.builds(
    TransformPacket,
    sender=st.integers(0, 255),
    tick=st.integers(0, 2**32 - 1),
    from_id=st.integers(0, 255),
    to_id=st.integers(0, 255),
    x_mm=st.integers(-(2**31), 2**31 - 1),
    y_mm=st.integers(-(2**31), 2**31 - 1),
    theta_cdeg=st.integers(-17999, 18000),
    residual_mm=st.integers(0, 255),
    overlap_pct=st.integers(0, 100),
)


@given(poses)
def test_that_every_pose_round_trips_within_the_mtu(p: PosePacket) -> None:
    data = encode_pose(p)
    assert len(data) <= MTU
    assert decode_radio(data) == p


@given(transforms)
def test_that_every_transform_round_trips_within_the_mtu(t: TransformPacket) -> None:
    data = encode_transform(t)
    assert len(data) <= MTU
    assert decode_radio(data) == t


@given(
    st.integers(0, 255),
    st.integers(0, 1000),
    st.lists(st.integers(0, 9999), min_size=0, max_size=200),
)
def test_that_a_point_set_round_trips_in_chunks_within_the_mtu(
    sender: int, set_id: int, cells: list[int]
) -> None:
    chunks = encode_points(sender, set_id, cells)
    assert all(len(c) <= MTU for c in chunks)
    decoded = [decode_radio(c) for c in chunks]
    assert all(isinstance(d, PointsChunk) for d in decoded)
    got = [x for d in decoded if isinstance(d, PointsChunk) for x in d.cells]
    assert got == cells
    assert {d.set_id for d in decoded if isinstance(d, PointsChunk)} == {set_id % 256}


def test_that_a_pose_from_metres_keeps_millimetres_and_centidegrees() -> None:
    p = PosePacket.from_si(3, 1234, (1.23456, -0.0015, math.radians(190.0)))
    q = decode_radio(encode_pose(p))
    assert isinstance(q, PosePacket)
    assert q.x_mm == 1235 and q.y_mm in (-1, -2)
    assert q.theta_cdeg == -17000  # wrapped into (-180, 180]
    assert abs(q.x_m - 1.23456) <= 0.0005
    assert abs(q.theta_rad - math.radians(-170.0)) < 1e-9


def test_that_a_transform_from_si_saturates_residual_and_overlap() -> None:
    t = TransformPacket.from_si(1, 7, (2, 0), (0.5, -0.25, 0.1), residual_m=0.9, overlap=0.734)
    d = decode_radio(encode_transform(t))
    assert isinstance(d, TransformPacket)
    assert d.residual_mm == 255 and d.overlap_pct == 73
    assert pytest.approx((0.5, -0.25, 0.1), abs=1e-4) == d.T


def test_that_48_points_take_two_chunks_of_at_most_60_bytes() -> None:
    chunks = encode_points(0, 5, range(48))
    assert len(chunks) == 2
    assert max(len(c) for c in chunks) == 6 + 2 * CELLS_PER_CHUNK <= MTU


def test_that_each_received_chunk_is_usable_when_others_are_lost() -> None:
    rng = np.random.default_rng(0)
    cells = [int(c) for c in rng.choice(10000, 100, replace=False)]
    chunks = encode_points(4, 9, cells)
    assert len(chunks) == 4
    keep = [0, 2]  # chunks 1 and 3 lost
    asm = PointSetAssembler()
    for k in keep:
        d = decode_radio(chunks[k])
        assert isinstance(d, PointsChunk)
        asm.add(d)
    expected = cells[0:CELLS_PER_CHUNK] + cells[2 * CELLS_PER_CHUNK : 3 * CELLS_PER_CHUNK]
    assert asm.cells(4) == expected
    assert asm.n_cells(4) == len(expected)
    for k in (1, 3):
        d = decode_radio(chunks[k])
        assert isinstance(d, PointsChunk)
        asm.add(d)
    assert asm.n_cells(4) == len(cells) and asm.cells(4) == cells


def test_that_a_new_set_replaces_the_held_one() -> None:
    asm = PointSetAssembler()
    for b in encode_points(1, 1, [1, 2, 3]) + encode_points(1, 2, [7]):
        d = decode_radio(b)
        assert isinstance(d, PointsChunk)
        asm.add(d)
    assert asm.cells(1) == [7] and asm.set_id(1) == 2


def test_that_encoding_out_of_range_fields_raises_value_error() -> None:
    with pytest.raises(ValueError):
        encode_pose(PosePacket(256, 0, 0, 0, 0))
    with pytest.raises(ValueError):
        encode_pose(PosePacket(0, 0, 0, 0, 18001))
    with pytest.raises(ValueError):
        encode_points(0, 0, [70000])


def _valid_packets() -> list[bytes]:
    return [
        encode_pose(PosePacket(1, 10, 100, -200, 4500)),
        *encode_points(2, 3, range(40)),
        encode_transform(TransformPacket(3, 11, 2, 1, 5, 6, -700, 20, 80)),
    ]


@pytest.mark.parametrize("k", range(4))
def test_that_truncated_or_padded_packets_raise(k: int) -> None:
    data = _valid_packets()[k]
    for n in range(len(data)):
        with pytest.raises(RadioDecodeError):
            decode_radio(data[:n])
    with pytest.raises(RadioDecodeError):
        decode_radio(data + b"\x00")


def _reseal(raw: bytes) -> bytes:
    return raw + bytes([crc8(raw)])


def test_that_wrong_kind_wrong_version_and_oversize_raise() -> None:
    data = _valid_packets()[0]
    body = data[1:-1]
    with pytest.raises(RadioDecodeError, match="kind"):
        decode_radio(_reseal(bytes([(9 << 4) | 1]) + body))
    with pytest.raises(RadioDecodeError, match="version"):
        decode_radio(_reseal(bytes([(1 << 4) | 2]) + body))
    with pytest.raises(RadioDecodeError, match="MTU"):
        decode_radio(_reseal(bytes([(2 << 4) | 1, 0, 0, 0, 1]) + bytes(2 * 28)))
    with pytest.raises(RadioDecodeError, match="CRC"):
        decode_radio(data[:-1] + bytes([data[-1] ^ 0xFF]))
    with pytest.raises(RadioDecodeError, match="index"):
        decode_radio(_reseal(bytes([(2 << 4) | 1, 0, 0, 3, 3])))


def test_that_a_flipped_bit_anywhere_is_rejected() -> None:
    for data in _valid_packets():
        for i in range(len(data)):
            for bit in range(8):
                bad = bytearray(data)
                bad[i] ^= 1 << bit
                with pytest.raises(RadioDecodeError):
                    decode_radio(bytes(bad))


@settings(max_examples=500)
@given(st.binary(min_size=0, max_size=80))
def test_that_random_bytes_decode_or_raise_only_radio_decode_error(data: bytes) -> None:
    try:
        p = decode_radio(data)
    except RadioDecodeError:
        return
    assert _encode(p) == data  # whatever decodes re-encodes to the same bytes


@given(st.binary(min_size=3, max_size=59))
def test_that_garbage_with_a_valid_crc_decodes_or_raises_only_radio_decode_error(
    data: bytes,
) -> None:
    sealed = _reseal(data)
    try:
        p = decode_radio(sealed)
    except RadioDecodeError:
        return
    assert _encode(p) == sealed


def test_that_poses_decoded_at_once_are_exactly_what_one_by_one_decoding_gives() -> None:
    rng = np.random.default_rng(7)
    packets: list[bytes] = []
    for _ in range(3000):
        x, y = rng.uniform(-60.0, 60.0, 2)
        pose = PosePacket.from_si(
            int(rng.integers(256)),
            int(rng.integers(2**32)),
            (float(x), float(y), float(rng.uniform(-4.0, 4.0))),
        )
        data = bytearray(encode_pose(pose))
        if rng.random() < 0.3:  # a flipped bit anywhere: the CRC or the fields reject it
            data[rng.integers(len(data))] ^= 1 << int(rng.integers(8))
        packets.append(bytes(data))
    packets += [encode_transform(TransformPacket.from_si(1, 2, (3, 4), (0.1, 0.2, 0.3), 0.01, 0.5))]
    packets += [b"", b"\x11" * 17, encode_pose(PosePacket(5, 1, 0, 0, 0))[:-2]]

    expected = []
    for data in packets:
        try:
            p = decode_radio(data)
        except RadioDecodeError:
            p = None
        expected.append(
            (p.sender, p.x_m, p.y_m, p.theta_rad) if isinstance(p, PosePacket) else None
        )
    valid, sender, x, y, th = pose_columns(packets)
    got = [
        (j, px, py, pt) if ok else None
        for ok, j, px, py, pt in zip(valid, sender, x, y, th, strict=True)
    ]
    assert got == expected
    assert 1800 < sum(g is not None for g in got) < 2500
