"""The RSSI tracker's C kernels against their Python reference, exactly: the senders near
and their mean RSSI, in the same order, on random packet streams and on a mission's."""

from __future__ import annotations

from typing import Any
from unittest import mock

import numpy as np
import pytest

import agent.swarm
from agent.neighbours import RssiNear, RssiTracker
from deploy.local import fly_local
from tests.reference_rssi import RssiTracker as ReferenceTracker
from world.worldfile import load_world


def _packet(rng: np.random.Generator, me: int) -> bytes:
    sender = me if rng.random() < 0.05 else int(rng.integers(0, 256))
    size = int(rng.choice([0, 1, 2, 3, 17]))
    return bytes([7, sender, *rng.integers(0, 256, max(size - 2, 0))])[:size]


def test_that_the_tracker_names_the_references_senders_near_with_the_same_means() -> None:
    rng = np.random.default_rng(3)
    for case in range(60):
        me = int(rng.integers(0, 256))
        config = RssiNear(
            window_ticks=int(rng.integers(1, 12)),
            min_packets=int(rng.integers(1, 5)),
            # a whole dBm half the time: means land on the threshold itself
            near_dbm=float(rng.choice([rng.uniform(-80.0, -40.0), rng.integers(-70, -50)])),
        )
        got, want = RssiTracker(me, config), ReferenceTracker(me, config)
        senders = rng.integers(0, 256, int(rng.integers(1, 12)))  # a few neighbours, often heard
        tick = int(rng.integers(0, 1000))
        for _ in range(150):
            tick += int(rng.choice([1, 1, 1, 2, 5]))
            n = int(rng.integers(0, 40))
            packets = tuple(
                bytes([7, int(rng.choice(senders)), 1, 2]) if rng.random() < 0.7
                else _packet(rng, me)
                for _ in range(n)
            )  # fmt: skip
            rssi = tuple(int(v) for v in rng.integers(30, 90, n))
            if rng.random() < 0.05:
                rssi = rssi[:-1]  # not one RSSI byte a packet: nothing taken
            if rng.random() < 0.9:
                got.take(packets, rssi, tick)
                want.take(packets, rssi, tick)
            for _ in range(int(rng.integers(0, 3))):
                assert list(got.near(tick).items()) == list(want.near(tick).items()), case


def test_that_the_tracker_keeps_a_full_window_of_the_most_packets_a_frame_carries() -> None:
    config = RssiNear(window_ticks=3, min_packets=1, near_dbm=-100.0)
    got, want = RssiTracker(0, config), ReferenceTracker(0, config)
    for tick in range(10):
        packets = tuple(bytes([7, 1 + k % 200, 0]) for k in range(64))
        rssi = tuple(40 + (tick * 64 + k) % 50 for k in range(64))
        got.take(packets, rssi, tick)
        want.take(packets, rssi, tick)
        assert got.near(tick) == want.near(tick)


def test_that_a_malformed_call_raises_instead_of_writing_past_the_state() -> None:
    import agent._rssi as k

    t = RssiTracker(0)
    with pytest.raises(ValueError):
        k.take(t._state[:-1], t._queue, (), (), 0, 0, 10)
    with pytest.raises(ValueError):
        k.near(t._state, t._queue[:-16], 0, 10, 3, -47.0)
    with pytest.raises(ValueError):
        k.take(t._state, t._queue, (b"abc",), (), 0, 0, 10)
    with pytest.raises(TypeError):
        k.take(t._state, t._queue, (5,), (40,), 0, 0, 10)


def test_that_the_tracker_agrees_with_the_reference_over_a_mission() -> None:
    checked = [0]

    class Checked(RssiTracker):
        def __init__(self, uav: int, config: RssiNear | None = None) -> None:
            super().__init__(uav, config)
            self.reference = ReferenceTracker(uav, config)

        def take(self, packets: Any, rssi: Any, tick: int) -> None:
            super().take(packets, rssi, tick)
            self.reference.take(packets, rssi, tick)

        def near(self, tick: int) -> dict[int, float]:
            out = super().near(tick)
            assert list(out.items()) == list(self.reference.near(tick).items())
            checked[0] += bool(out)
            return out

    with mock.patch.object(agent.swarm, "RssiTracker", Checked):
        fly_local(load_world("two_rooms"), 3, 0, 40.0)
    assert checked[0] > 50  # ticks at which some neighbour was near
