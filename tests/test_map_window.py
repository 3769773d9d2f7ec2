"""Telemetry's maps cut to the part that holds anything (`protocol.map_window`): whole again
byte for byte at the other end, from any one message."""

from __future__ import annotations

import numpy as np
import pytest

from protocol.map_window import COVERAGE_FILL, SLAM_FILL, crop, full_maps
from protocol.messages import MessageError, Telemetry, decode_as


def _maps(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """A new SLAM and coverage map of side ``n`` with a few random blobs written in each."""
    slam = np.full((n, n), SLAM_FILL, dtype=np.uint8)
    cov = np.full((n, n), COVERAGE_FILL, dtype=np.uint8)
    for grid in (slam, cov):
        for _ in range(int(rng.integers(0, 4))):
            r, c = rng.integers(0, n, 2)
            h, w = rng.integers(1, max(2, n // 3), 2)
            grid[r : r + h, c : c + w] = rng.integers(0, 256, (min(h, n - r), min(w, n - c)))
    return slam, cov


def _telemetry(n: int, slam: np.ndarray | None, cov: np.ndarray | None) -> Telemetry:
    return Telemetry(
        40,
        2,
        (0.5, -0.25, 0.1),
        slam_map=None if slam is None else slam.tobytes(),
        coverage_map=None if cov is None else cov.tobytes(),
        map_size=n,
    )


def test_that_cut_maps_come_back_whole_byte_for_byte_through_the_wire() -> None:
    rng = np.random.default_rng(3)
    for _ in range(200):
        n = int(rng.integers(1, 60))
        slam, cov = _maps(rng, n)
        keep = int(rng.integers(3))  # both maps, the SLAM map alone, the coverage map alone
        tel = _telemetry(n, None if keep == 2 else slam, None if keep == 1 else cov)

        sent = crop(tel)
        back = decode_as(sent.encode(), Telemetry)
        got_slam, got_cov = full_maps(back)

        assert back.map_window is not None
        assert (got_slam is None) == (tel.slam_map is None)
        assert (got_cov is None) == (tel.coverage_map is None)
        if got_slam is not None:
            np.testing.assert_array_equal(got_slam, slam)
        if got_cov is not None:
            np.testing.assert_array_equal(got_cov, cov)


def test_that_a_window_holds_exactly_the_cells_other_than_the_fills() -> None:
    n = 400
    slam = np.full((n, n), SLAM_FILL, dtype=np.uint8)
    cov = np.zeros((n, n), dtype=np.uint8)
    slam[150:180, 200:260] = 255  # a room seen free
    cov[170:190, 190:210] = 9  # seen, partly beyond the SLAM map's known cells

    sent = crop(_telemetry(n, slam, cov))

    assert sent.map_window == (150, 190, 40, 70)
    assert sent.slam_map is not None and len(sent.slam_map) == 40 * 70
    assert len(sent.encode()) < 2 * 40 * 70 + 500  # against 320 kB for the whole maps


def test_that_untouched_maps_go_as_an_empty_window() -> None:
    n = 50
    slam = np.full((n, n), SLAM_FILL, dtype=np.uint8)
    sent = crop(_telemetry(n, slam, np.zeros((n, n), dtype=np.uint8)))

    assert sent.map_window == (0, 0, 0, 0) and sent.slam_map == b"" and sent.coverage_map == b""
    got_slam, got_cov = full_maps(sent)
    assert got_slam is not None and got_cov is not None
    assert (got_slam == SLAM_FILL).all() and (got_cov == COVERAGE_FILL).all()


def test_that_whole_maps_without_a_window_are_read_as_they_are() -> None:
    rng = np.random.default_rng(5)
    slam, cov = _maps(rng, 30)
    tel = _telemetry(30, slam, cov)  # an onboard's own, as an in-process monitor gets it

    got_slam, got_cov = full_maps(tel)

    assert crop(crop(tel)) == crop(tel)  # cut once
    assert got_slam is not None and got_cov is not None
    np.testing.assert_array_equal(got_slam, slam)
    np.testing.assert_array_equal(got_cov, cov)


def test_that_maps_that_do_not_fill_their_window_or_map_are_not_read() -> None:
    n = 20
    whole = _telemetry(n, np.zeros((n, n), np.uint8), None)
    short = Telemetry(1, 0, (0.0, 0.0, 0.0), slam_map=bytes(n * n - 1), map_size=n)
    beyond = Telemetry(
        1, 0, (0.0, 0.0, 0.0), slam_map=bytes(10 * 10), map_size=n, map_window=(15, 0, 10, 10)
    )
    wrong = Telemetry(
        1, 0, (0.0, 0.0, 0.0), slam_map=bytes(99), map_size=n, map_window=(0, 0, 10, 10)
    )

    assert full_maps(whole)[0] is not None
    assert full_maps(short) == (None, None)
    assert full_maps(beyond) == (None, None)
    assert full_maps(wrong) == (None, None)
    assert crop(short) == short  # not a whole map: sent as it is


@pytest.mark.parametrize("window", [(0, 0, 0), (0, 0, 0, -1), (0, 0, 0, 2000), (0.5, 0, 1, 1)])
def test_that_a_malformed_window_is_refused_on_the_wire(window: tuple[float, ...]) -> None:
    good = Telemetry(1, 0, (0.0, 0.0, 0.0), slam_map=b"", map_size=10, map_window=(0, 0, 0, 0))
    data = good.encode()
    forged = data.replace(bytes([0x94, 0, 0, 0, 0]), _packed(window))

    assert forged != data
    with pytest.raises(MessageError):
        decode_as(forged, Telemetry)


def _packed(values: tuple[float, ...]) -> bytes:
    import msgpack

    packed: bytes = msgpack.packb(list(values))
    return packed
