"""Radio RSSI: log-distance path loss with shadowing, packets stamped, holds for the unplaced."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from agent.neighbours import heard_no_farther
from agent.onboard import AgentParams
from agent.rssi_fix import FloatArray, RssiFix
from agent.swarm import Swarm
from deploy.local import fly_local
from protocol.geometry import MapFrame
from protocol.messages import MAX_MAP_SIDE, SensorFrame, decode_as
from protocol.radio import PosePacket, encode_pose
from world.rssi import RssiConfig, RssiModel, rssi_byte
from world.sim import SimConfig, Simulation
from world.worldfile import load_world

DATA = Path(__file__).parent / "data" / "worlds" / "houseexpo"


def test_that_the_mean_rssi_falls_by_ten_n_db_a_decade_of_distance() -> None:
    for n in (2.0, 3.0):
        model = RssiModel(np.random.default_rng(3), RssiConfig(exponent=n, sigma_db=4.0))
        at = {d: model.draw_dbm(np.full(20_000, d)).mean() for d in (0.5, 1.0, 5.0, 10.0)}
        # 4 dB over 20 000 draws: the mean within 0.03 dB, rounding to a whole dBm within 0.5
        assert at[1.0] - at[10.0] == pytest.approx(10.0 * n, abs=0.3)
        assert at[0.5] - at[5.0] == pytest.approx(10.0 * n, abs=0.3)
        assert at[1.0] == pytest.approx(-45.0, abs=0.3)
    spread = RssiModel(np.random.default_rng(4)).draw_dbm(np.full(20_000, 2.0)).std()
    assert spread == pytest.approx(4.0, abs=0.15)
    assert rssi_byte(-61) == 61 and rssi_byte(5) == 0 and rssi_byte(-300) == 255


def _two_in_open_hall(d_m: float, config: SimConfig | None = None) -> Simulation:
    sim = Simulation(load_world("open_hall"), 2, seed=1, params=config)
    sim.motion.pose[:] = [[2.0, 5.0, 0.0], [2.0 + d_m, 5.0, 0.0]]
    return sim


def _heard_by_1(sim: Simulation, ticks: int) -> tuple[list[bytes], list[int]]:
    """UAV 0's pose packets as UAV 1 received them over ``ticks``, and their RSSI bytes."""
    got: list[bytes] = []
    rssi: list[int] = []
    for k in range(ticks):
        reading = sim.sense()
        got += reading.inbox[1]
        rssi += reading.rssi[1]
        sim.command(0, 0.0, 0.0, 0.0, (encode_pose(PosePacket.from_si(0, k, (0.0, 0.0, 0.0))),))
        sim.command(1, 0.0, 0.0, 0.0)
        sim.step()
    return got, rssi


def test_that_every_delivered_packet_is_stamped_with_its_rssi() -> None:
    near, far = (_heard_by_1(_two_in_open_hall(d), 400) for d in (1.0, 6.0))
    for got, rssi in (near, far):
        assert len(got) > 350 and len(rssi) == len(got)
    # P0 −45 dBm, n = 2: 6 m is 15.6 dB below 1 m
    assert -np.mean(near[1]) == pytest.approx(-45.0, abs=1.0)
    assert np.mean(far[1]) - np.mean(near[1]) == pytest.approx(15.6, abs=1.0)
    # on the wire to the agent: a byte a packet, as the Crazyflie's P2P packet has it
    frame = SensorFrame(1, 0.1, 1, (100,) * 6, (0.0, 0.0, 0.0), tuple(near[0][:3]), (45, 46, 44))
    assert decode_as(frame.encode(), SensorFrame).radio_rssi == (45, 46, 44)
    # stamping takes nothing from the run's other draws: the same packets get through
    unstamped, _ = _heard_by_1(_two_in_open_hall(1.0, SimConfig(rssi=None)), 400)
    assert unstamped == near[0]


def test_that_an_agent_holds_for_an_unplaced_neighbour_of_lower_id_its_rssi_says_is_near() -> None:
    sim = _two_in_open_hall(5.0)
    swarms = [Swarm(i, MapFrame(100, 0.1)) for i in range(2)]
    held_at: list[list[float]] = [[], []]
    for k in range(200):  # UAV 1 flies at UAV 0 at 0.3 m/s, from 5 m to 0.2 m, and stays
        reading = sim.sense()
        for i, swarm in enumerate(swarms):
            swarm.receive(tuple(reading.inbox[i]), k, tuple(reading.rssi[i]))
            if swarm.hold_for_rssi(k, placed={}):
                held_at[i].append(float(sim.motion.pose[1, 0] - sim.motion.pose[0, 0]))
        for i, swarm in enumerate(swarms):
            sim.command(i, 0.0, 0.0, 0.0, tuple(swarm.outgoing(k, (0.0, 0.0, 0.0))))
        sim.motion.pose[1, 0] = 7.0 - min(0.03 * k, 4.8)
        sim.step()
    assert held_at[0] and held_at[1], "no hold"
    # the mean over a second of −47 dBm: about 1.25 m, give or take the shadowing's draws
    assert 0.7 < held_at[1][0] < 1.9 and 0.7 < held_at[0][0] < 1.9
    # the higher id holds as long as the other is near (from about 1.25 m, k = 126, to the
    # end, less the second its mean takes to rise); the lower one for 5 s, then flies on
    assert swarms[1].rssi_hold_ticks > 60
    # (from its first tick near, flickers in the mean about its threshold included)
    assert 40 <= swarms[0].rssi_hold_ticks <= 50 and swarms[0].rssi_holds == 1
    # once it has placed its neighbour it keeps clear by the field instead: no hold
    assert not swarms[1].hold_for_rssi(160, placed={0: (0.0, 0.0, 0.0)})


def _plausible(track: list[tuple[float, float]], q: tuple[float, float], seed: int) -> FloatArray:
    """Where `RssiFix` says a sender held still at ``q`` [m] may be, from one packet heard at
    each point of ``track`` (one a tick), its RSSI drawn by the world's radio model."""
    model = RssiModel(np.random.default_rng(seed))
    fix = RssiFix(0)
    for k, (x, y) in enumerate(track):
        dbm = int(model.draw_dbm(np.array([math.hypot(q[0] - x, q[1] - y)]))[0])
        fix.take((bytes([0, 1, 0, 0]),), (rssi_byte(dbm),), k, (x, y), senders=(1,))
    where = fix.where(1, len(track), track[-1])
    assert where is not None
    return where


def _line(a: tuple[float, float], b: tuple[float, float], ticks: int) -> list[tuple[float, float]]:
    return [(a[0] + (b[0] - a[0]) * s, a[1] + (b[1] - a[1]) * s) for s in np.linspace(0, 1, ticks)]


def test_that_standing_still_a_held_neighbour_may_be_anywhere_on_a_ring_of_its_distance() -> None:
    q = (0.8, 0.5)  # 0.94 m away
    ring = _plausible([(0.0, 0.0)] * 150, q, seed=1)
    d = np.hypot(ring[:, 0], ring[:, 1])
    # 150 packets of 4 dB: the mean within 0.33 dB, the distance within 4 %, and the ring one
    # grid cell thick either way
    assert np.all(np.abs(d - math.hypot(*q)) < 0.2)
    bearings = np.sort(np.degrees(np.arctan2(ring[:, 1], ring[:, 0])))
    assert np.max(np.diff(np.r_[bearings, bearings[0] + 360.0])) < 30.0, "a gap in the ring"


def test_that_the_ring_shrinks_to_arcs_once_this_uav_turns_a_corner() -> None:
    q = (0.8, 0.5)
    still = [(0.0, 0.0)] * 100
    corner = still + _line((0.0, 0.0), (0.4, 0.0), 40) + _line((0.4, 0.0), (0.4, -0.4), 40)
    for seed in range(20):
        ring, arc = _plausible(still, q, seed), _plausible(corner, q, seed)
        # the truth stays plausible on (nearly) every draw: a 95 % bound, and no gap between
        # grid points
        for where in (ring, arc):
            gap = np.min(np.hypot(where[:, 0] - q[0], where[:, 1] - q[1]))
            assert gap < 0.1, f"seed {seed}: the neighbour {gap:.2f} m from every plausible point"
        assert len(arc) < len(ring) / 2, f"seed {seed}: {len(arc)} points of the ring's {len(ring)}"


def test_that_the_lowest_id_flying_on_keeps_clear_of_the_unplaced_uavs_in_its_start_row() -> None:
    # four UAVs put down in a row 0.5 m apart that cannot place each other for the first
    # minute: agent 0 flies on after its 5 s hold, beside the three still holding
    world = load_world(str(DATA / "houseexpo_4b85e003.json"))
    params = AgentParams(map_size=min(world.map_cells_needed(4), MAX_MAP_SIDE))
    run = fly_local(world, 4, seed=1, duration_s=50.0, agent_params=params)
    safety = run.summary["safety"]
    assert safety["uav_contacts"] == 0
    assert safety["uav_min_distance_m"] >= 0.2
    # it flew on slowly beside them, and the summary says for how long
    first = run.summary["per_agent"][0]
    assert first["rssi_holds"] >= 1 and 1.0 < first["rssi_slow_s"] < 45.0


def test_that_a_neighbour_heard_much_nearer_than_it_is_placed_counts_as_not_placed() -> None:
    swarm = Swarm(0, MapFrame(100, 0.1))
    swarm.outgoing(0, (0.0, 0.0, 0.0))  # this UAV's own pose, at the origin
    model = RssiModel(np.random.default_rng(5))
    for k in range(10):  # a second of packets from UAV 1, 0.3 m away
        dbm = int(model.draw_dbm(np.array([0.3]))[0])
        swarm.receive(
            (encode_pose(PosePacket.from_si(1, k, (0.3, 0.0, 0.0))),), k, (rssi_byte(dbm),)
        )
    right, wrong = {1: (0.35, 0.0, 0.0)}, {1: (1.4, 0.0, 0.0)}
    assert swarm.trusted(9, right) == right
    # placed 1.4 m away, heard about 0.3 m away: a wrong alignment, kept clear of by RSSI
    assert swarm.trusted(9, wrong) == {}
    assert swarm.hold_for_rssi(9, swarm.trusted(9, wrong)) and not swarm.hold_for_rssi(9, right)


def _heard_at(d_m: float, seed: int) -> Swarm:
    """Agent 0 at the origin after a second of UAV 1's pose packets from ``d_m`` [m]."""
    swarm = Swarm(0, MapFrame(100, 0.1))
    swarm.outgoing(0, (0.0, 0.0, 0.0))
    model = RssiModel(np.random.default_rng(seed))
    for k in range(10):
        dbm = int(model.draw_dbm(np.array([d_m]))[0])
        swarm.receive(
            (encode_pose(PosePacket.from_si(1, k, (d_m, 0.0, 0.0))),), k, (rssi_byte(dbm),)
        )
    return swarm


def test_that_a_neighbour_heard_close_and_nearer_than_placed_slows_this_uav() -> None:
    placed_far = {1: (0.75, 0.0, 0.0)}  # placed 0.75 m off: too little to contradict 0.5 m
    placed_right = {1: (0.5, 0.0, 0.0)}
    for seed in range(5):
        close, far = _heard_at(0.5, seed), _heard_at(1.2, seed)
        assert close.trusted(9, placed_far) == placed_far
        assert close.sensed(9, placed_far).close and close.sensed(9, {}).close
        # placed where it is heard (a second's mean: 1.3 dB of shadowing against 2 dB)
        assert not close.sensed(9, placed_right).close
        assert not far.sensed(9, placed_far).close and not far.sensed(9, {}).close
    off = _heard_at(0.5, 0)
    off.rssi.config = replace(off.rssi.config, slow_within_m=0.0)
    assert not off.sensed(9, placed_far).close


def test_that_a_placed_neighbour_heard_nearer_is_kept_clear_of_at_the_heard_distance() -> None:
    # placed 0.45 m away along +x, heard about 0.2 m away: 3.5 dB apart, not a contradiction
    # at 5 dB, but the guard of 0.25 m must act on the 0.2 m
    swarm = _heard_at(0.2, 3)
    swarm.placement.own_pose = (0.0, 0.0, 0.0)
    heard_m = swarm.rssi.config.law.distance_m(swarm.rssi.near(9)[1])
    assert 0.12 < heard_m < 0.3
    pulled = heard_no_farther((0.0, 0.0), (0.45, 0.0, 1.0), heard_m, 0.6)
    assert pulled == pytest.approx((heard_m, 0.0, 1.0))
    # never pushed away, and left alone beyond the reach or when placed nearer than heard
    assert heard_no_farther((0.0, 0.0), (0.1, 0.0, 0.0), heard_m, 0.6) == (0.1, 0.0, 0.0)
    assert heard_no_farther((1.0, 1.0), (1.0, 3.0, 0.0), 0.7, 0.6) == (1.0, 3.0, 0.0)
    diag = heard_no_farther((1.0, 1.0), (1.3, 1.4, 0.0), 0.25, 0.6)
    assert math.hypot(diag[0] - 1.0, diag[1] - 1.0) == pytest.approx(0.25)
    assert math.atan2(diag[1] - 1.0, diag[0] - 1.0) == pytest.approx(math.atan2(0.4, 0.3))


def test_that_the_others_kept_clear_of_are_placed_no_farther_than_they_are_heard() -> None:
    # UAV 1 put down 0.45 m from UAV 0 by the start layout, but truly 0.2 m away
    layout = [(0.0, 0.0, 0.0), (0.45, 0.0, 0.0)]
    swarm = Swarm(0, MapFrame(100, 0.1), layout=layout)
    swarm.outgoing(0, (0.0, 0.0, 0.0))
    model = RssiModel(np.random.default_rng(3))
    for k in range(10):
        dbm = int(model.draw_dbm(np.array([0.2]))[0])
        pkt = encode_pose(PosePacket.from_si(1, k, (0.0, 0.0, 0.0)))
        swarm.receive((pkt,), k, (rssi_byte(dbm),))
    assert swarm.others(9)[1][:2] == pytest.approx((0.45, 0.0), abs=0.02)
    x, y, _ = swarm.in_the_air(9)[1]
    assert 0.12 < x < 0.3 and y == pytest.approx(0.0, abs=0.01)
    swarm.rssi.config = replace(swarm.rssi.config, pull_within_m=0.0)
    assert swarm.in_the_air(9)[1][:2] == pytest.approx((0.45, 0.0), abs=0.02)
