"""The world's forward models against analytic cases: ranger, estimator, motion, radio."""

from __future__ import annotations

import math

import numpy as np
import pytest

from protocol.messages import NO_RETURN_MM
from world.medium import Medium, MediumParams
from world.motion import Motion, MotionParams
from world.sensors import RangerParams, read_ranger
from world.sim import Simulation
from world.worldfile import build_world, load_world

BOX4 = np.array([[0, 0, 4, 0], [4, 0, 4, 4], [4, 4, 0, 4], [0, 4, 0, 0]], dtype=float)
BOX10 = BOX4 * 2.5


def _beams(
    walls: np.ndarray, pose: tuple[float, float, float], n: int = 1, seed: int = 0
) -> np.ndarray:
    rng = np.random.default_rng(seed)
    poses = np.repeat(np.array([pose], dtype=float), n, axis=0)
    return read_ranger(walls, poses, np.full(n, 0.5), rng, RangerParams())


def test_that_a_beam_to_a_wall_reads_its_distance_in_mm() -> None:
    r = _beams(BOX4, (1.0, 2.0, 0.0), n=400)
    front, back, left, right = (r[:, k].mean() / 1000 for k in range(4))
    assert front == pytest.approx(3.0, abs=0.01)
    assert back == pytest.approx(1.0, abs=0.005)
    assert left == pytest.approx(2.0, abs=0.01)
    assert right == pytest.approx(2.0, abs=0.01)


def test_that_an_oblique_beam_reads_the_slant_distance() -> None:
    yaw = math.radians(30)
    r = _beams(BOX4, (1.0, 2.0, yaw), n=400)
    assert r[:, 0].mean() / 1000 == pytest.approx(3.0 / math.cos(yaw), abs=0.015)
    # the left beam points at 120°: it meets the wall x = 0 after 1 / cos(60°), before y = 4
    assert r[:, 2].mean() / 1000 == pytest.approx(1.0 / math.cos(math.radians(60)), abs=0.015)


def test_that_nothing_within_four_metres_reads_no_return() -> None:
    r = _beams(BOX10, (5.0, 5.0, 0.0), n=50)
    assert (r[:, :4] == NO_RETURN_MM).all()
    assert (r[:, 5] < NO_RETURN_MM).all()  # the floor is 0.5 m below


def test_that_range_noise_grows_with_distance() -> None:
    near = _beams(BOX4, (0.5, 2.0, math.pi), n=2000)[:, 0]
    far = _beams(BOX4, (0.5, 2.0, 0.0), n=2000)[:, 0]
    assert near.std() < far.std()
    assert far.std() / 1000 == pytest.approx(0.002 + 0.01 * 3.5, rel=0.15)


def _dead_reckon_scaled(seed: int, factor: float) -> float:
    return _dead_reckon(seed, factor=factor)[0]


def _dead_reckon(
    seed: int, seconds: float = 180.0, speed: float = 0.3, factor: float = 1.0
) -> tuple[float, float]:
    """Fly a 3 m square at ``speed`` under the estimator; return (position, yaw) drift."""
    from world.estimator import EstimatorParams, FlowDeckEstimator

    dt = 0.1
    est = FlowDeckEstimator(1, np.random.default_rng(seed), EstimatorParams().scaled(factor))
    pose = np.zeros(3)
    side_ticks = int(3.0 / speed / dt)
    for k in range(int(seconds / dt)):
        turning = (k // side_ticks) % 2 == 1 and (k % side_ticks) < 16
        rate = (math.pi / 2) / 1.6 if turning else 0.0
        v = 0.0 if turning else speed
        est.step(np.array([[v, 0.0]]), np.array([rate]), dt)
        pose[2] += 0.5 * rate * dt
        pose[0] += math.cos(pose[2]) * v * dt
        pose[1] += math.sin(pose[2]) * v * dt
        pose[2] += 0.5 * rate * dt
    e = est.pose[0]
    yaw_err = math.atan2(math.sin(e[2] - pose[2]), math.cos(e[2] - pose[2]))
    return math.hypot(e[0] - pose[0], e[1] - pose[1]), abs(math.degrees(yaw_err))


def test_that_dead_reckoning_drifts_a_few_decimetres_in_three_minutes() -> None:
    from world.estimator import EstimatorParams

    drifts = np.array([_dead_reckon(s) for s in range(40)])
    assert 0.25 <= np.median(drifts[:, 0]) <= 0.6
    # The yaw error after T is the gyro bias times T plus the sum of the per-tick rate noise:
    # normal, sigma = hypot(bias * T, noise * dt * sqrt(T / dt)), so |error| has the median
    # 0.6745 sigma (2.6 deg with the defaults). The median of 40 flights has a standard error
    # of about 18 % of that: allow 35 %.
    p, seconds, dt = EstimatorParams(), 180.0, 0.1
    sigma = math.hypot(p.gyro_bias_dps * seconds, p.gyro_noise_dps * dt * math.sqrt(seconds / dt))
    assert np.median(drifts[:, 1]) == pytest.approx(0.6745 * sigma, rel=0.35)


def test_that_flow_drift_scales_the_dead_reckoning_drift_in_proportion() -> None:
    """``--flow-drift 2``: every error of the model doubled, the same random draws, so the
    drift of each flight doubles (to the yaw's small nonlinearity)."""
    for seed in range(5):
        one, two = _dead_reckon_scaled(seed, 1.0), _dead_reckon_scaled(seed, 2.0)
        assert two == pytest.approx(2.0 * one, rel=0.1)
    assert _dead_reckon_scaled(0, 0.0) < 1e-9  # no error: no drift


def test_that_setpoints_are_saturated_and_lagged() -> None:
    m = Motion(np.array([[2.0, 2.0, 0.0]]), MotionParams())
    m.step(BOX4, np.array([[5.0, 0.0, 3.0]]), np.array([True]), 0.1)
    assert 0.0 < m.body_vel[0, 0] < 0.3  # a first-order lag towards the saturated 0.3 m/s
    for _ in range(30):
        m.step(BOX4, np.array([[5.0, 0.0, 3.0]]), np.array([True]), 0.1)
    assert m.body_vel[0, 0] == pytest.approx(0.3, abs=1e-3)
    assert m.yaw_rate[0] == pytest.approx(1.0, abs=1e-3)


def test_that_a_wall_stops_a_uav_and_counts_one_contact() -> None:
    m = Motion(np.array([[3.5, 2.0, 0.0]]), MotionParams())
    for _ in range(60):
        m.step(BOX4, np.array([[0.3, 0.0, 0.0]]), np.array([True]), 0.1)
    assert m.wall_contacts == 1
    assert 3.9 < m.pose[0, 0] < 4.0 - 0.05 + 1e-9


def test_that_two_close_uavs_count_a_uav_contact() -> None:
    m = Motion(np.array([[1.0, 2.0, 0.0], [1.4, 2.0, math.pi]]), MotionParams())
    for _ in range(20):
        m.step(BOX4, np.array([[0.2, 0.0, 0.0], [0.2, 0.0, 0.0]]), np.array([True, True]), 0.1)
    assert m.uav_contacts == 1
    assert m.min_distance < 0.15


def test_that_a_missing_setpoint_is_held_half_a_second_then_the_uav_hovers() -> None:
    sim = Simulation(load_world("two_rooms"), 1, seed=0)
    sim.sense()
    sim.command(0, 0.0, 0.0, 0.5)
    sim.step()
    yaws = []
    for _ in range(15):
        sim.sense()
        sim.step()  # no answer
        yaws.append(sim.motion.pose[0, 2])
    rates = np.diff(yaws) / 0.1
    assert rates[:3].min() > 0.1  # still turning on the held setpoint
    assert abs(rates[-1]) < 0.01  # hovering after the watchdog
    assert sim.missed_setpoints[0] == 15


def test_that_the_same_seed_gives_the_same_sensor_stream() -> None:
    w = load_world("two_rooms")
    a, b = Simulation(w, 3, seed=7), Simulation(w, 3, seed=7)
    for _ in range(20):
        ra, rb = a.sense(), b.sense()
        assert (ra.ranges_mm == rb.ranges_mm).all() and (ra.est == rb.est).all()
        for s in (a, b):
            for i in range(3):
                s.command(i, 0.2, 0.0, 0.3)
            s.step()


def test_that_the_medium_enforces_mtu_budget_capacity_and_latency() -> None:
    med = Medium(3, 0.1, np.random.default_rng(0), MediumParams(base_loss=0.0))
    med.send(0, [b"x" * 61, b"y" * 60])
    assert med.oversize == 1
    inbox = med.deliver(np.ones(3, dtype=bool), 1)
    assert inbox[0] == [] and inbox[1] == [b"y" * 60] and inbox[2] == [b"y" * 60]
    # a flood is held to its budget of 100 packets/s (10 a tick, plus one)
    med.send(1, [b"z"] * 50)
    assert med.budget == 50 - 11
    # channel capacity: 500 packets/s shared, 50 a tick
    med2 = Medium(10, 0.1, np.random.default_rng(0), MediumParams(base_loss=0.0))
    for i in range(10):
        med2.send(i, [bytes([i])] * 10)
    med2.deliver(np.ones(10, dtype=bool), 1)
    assert med2.collided == 100 - 50
    assert med2.delivered == 50 * 9


def test_that_loss_drops_about_the_asked_share() -> None:
    med = Medium(2, 0.1, np.random.default_rng(1), MediumParams(base_loss=0.0, loss=0.3))
    for t in range(2000):
        med.send(0, [b"p"])
        med.deliver(np.ones(2, dtype=bool), t)
    assert med.lost / (med.lost + med.delivered) == pytest.approx(0.3, abs=0.03)


def test_that_two_rooms_free_space_spans_both_rooms_through_the_door() -> None:
    w = load_world("two_rooms")
    assert w.free.contains(np.array([[1.0, 1.0], [6.0, 3.0], [3.6, 2.0]])).all()
    assert 26.0 < w.free.area_m2 < 28.8


@pytest.mark.parametrize("name", ["two_rooms", "corridor", "office", "open_hall"])
def test_that_every_builtin_world_is_closed_and_has_eight_free_starts(name: str) -> None:
    w = load_world(name)
    assert len(w.starts) >= 8
    assert w.free.contains(w.starts[:, :2]).all()


@pytest.mark.parametrize(("name", "n"), [("warehouse", 64), ("depot", 100)])
def test_that_the_large_plans_hold_their_swarm_apart_and_off_the_walls(name: str, n: int) -> None:
    from world.geometry import distance_to_walls

    w = load_world(name)
    xy = w.starts[:n, :2]
    assert len(w.starts) >= n and w.free.contains(xy).all()
    gaps = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1)) + 9.0 * np.eye(n)
    assert gaps.min() >= 0.55
    assert distance_to_walls(w.walls, xy).min() >= 0.5


def test_that_a_world_with_a_gap_in_its_walls_is_not_enclosed() -> None:
    from world.worldfile import WorldError

    walls = BOX4.tolist()[:3]
    with pytest.raises(WorldError, match="not enclosed"):
        build_world({"name": "open", "walls": walls, "starts": [[1, 1, 0]]}, "open.json")


def test_that_a_thick_wall_is_met_at_its_face_and_its_end() -> None:
    # a 10 cm wall along x = 2 from y = 0 to y = 3 (a door above it, to y = 4)
    walls = np.vstack([BOX4, [[2.0, 0.0, 2.0, 3.0]]])
    world = build_world(
        {"name": "jamb", "walls": walls.tolist(), "starts": [[1, 1, 0]], "wall_thickness_m": 0.1},
        "jamb.json",
    )
    front = _beams(world.walls, (1.0, 1.0, 0.0), n=400)[:, 0].mean() / 1000
    assert front == pytest.approx(0.95, abs=0.01)  # the face, 5 cm before the centre line
    # a beam along the wall, 3 cm beside its centre line, meets the end cap at y = 3
    up = _beams(world.walls, (2.03, 3.5, -math.pi / 2), n=400)[:, 0].mean() / 1000
    assert up == pytest.approx(0.5, abs=0.01)
    # the door between the wall's end and the outer wall keeps its width (butt ends)
    assert world.free.contains(np.array([[2.0, 3.5]])).all()
    assert not world.free.contains(np.array([[2.0, 1.5]])).any()  # inside the wall


def test_that_a_bad_wall_thickness_is_refused_by_name() -> None:
    from world.worldfile import WorldError

    for bad in (-0.1, "thick", 2.0, True):
        with pytest.raises(WorldError, match="wall_thickness_m"):
            build_world(
                {"walls": BOX4.tolist(), "starts": [[1, 1, 0]], "wall_thickness_m": bad}, "w.json"
            )


def test_that_a_start_inside_a_thick_wall_is_refused() -> None:
    from world.worldfile import WorldError

    walls = np.vstack([BOX4, [[2.0, 0.0, 2.0, 3.0]]]).tolist()
    with pytest.raises(WorldError, match=r"starts\[0\] lies inside a wall"):
        build_world({"walls": walls, "starts": [[2.08, 1, 0]], "wall_thickness_m": 0.1}, "w.json")


def test_that_a_large_swarm_flies_in_height_levels_under_the_ceiling() -> None:
    """Neighbours in id fly 10 cm apart from 0.4 m up, and the levels start again below
    2.0 m: 64 UAVs must not fly through a 2.5 m ceiling (nor read the up beam as 0 mm)."""
    starts = [[1.0 + 0.1 * (i % 64), 1.0 + 0.2 * (i // 16), 0.0] for i in range(64)]
    w = build_world({"name": "box", "walls": BOX10.tolist(), "starts": starts}, "box.json")
    sim = Simulation(w, 64, 0)
    assert sim.heights[:3].tolist() == pytest.approx([0.4, 0.5, 0.6])
    assert sim.heights.max() == pytest.approx(2.0)
    assert (np.abs(np.diff(sim.heights)) >= 0.1 - 1e-9).all()
    up = sim.sense().ranges_mm[:, 4] / 1000.0
    assert up.min() == pytest.approx(0.5, abs=0.02)


def test_that_the_bridge_keeps_its_crazyflies_below_max_height(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from deploy.bridge import main as bridge_main
    from world.sim import flight_heights

    assert flight_heights(5, 0.4, 0.3, 1.0).tolist() == pytest.approx([0.4, 0.7, 1.0, 0.4, 0.7])
    assert flight_heights(3, 0.4, 1e-320, 2.0).tolist() == pytest.approx([0.4] * 3)
    link = ["--uri", "udp://127.0.0.1:1", "--connect", "tcp/127.0.0.1:1", "--run", "r"]
    code = bridge_main([*link, "--height", "1.0", "--max-height", "0.8"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "--max-height 0.8" in err[0], err
    code = bridge_main([*link, "--height-step", "0.001"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "--height-step 0.001" in err[0], err
