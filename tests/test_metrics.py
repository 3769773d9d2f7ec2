"""The monitor's map metrics: neighbour search and map scores against a known floor plan."""

from __future__ import annotations

import numpy as np

from deploy.metrics import CoverageTruth, map_scores, near_any, wall_samples
from world.geometry import distance_to_walls
from world.worldfile import load_world


def _brute(points: np.ndarray, queries: np.ndarray, radius: float) -> np.ndarray:
    d = queries[:, None, :] - points[None, :, :]
    dist = np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1])
    out: np.ndarray = (dist <= radius).any(axis=1)
    return out


def test_that_near_any_finds_exactly_the_queries_with_a_point_within_the_radius() -> None:
    rng = np.random.default_rng(3)
    for trial in range(200):
        n_p, n_q = int(rng.integers(1, 300)), int(rng.integers(1, 300))
        if trial % 2:  # on a 5 cm lattice: many pairs exactly at the radius
            pts = np.round(rng.uniform(-3, 3, (n_p, 2)) / 0.05) * 0.05
            qs = np.round(rng.uniform(-3, 3, (n_q, 2)) / 0.05) * 0.05
        else:
            pts, qs = rng.uniform(-5, 5, (n_p, 2)), rng.uniform(-5, 5, (n_q, 2))
        radius = (0.05, 0.15, 0.3, 1.0)[trial % 4]
        assert np.array_equal(near_any(pts, qs, radius), _brute(pts, qs, radius)), trial


def test_that_near_any_is_false_for_empty_inputs() -> None:
    assert near_any(np.zeros((0, 2)), np.ones((3, 2)), 0.5).tolist() == [False] * 3
    assert near_any(np.ones((3, 2)), np.zeros((0, 2)), 0.5).shape == (0,)


def _true_map(world_name: str, shift_m: float) -> tuple[object, np.ndarray, np.ndarray]:
    """Agent 0's map drawn from the true walls (cells within 7 cm occupied), moved by shift."""
    world = load_world(world_name)
    start = world.starts[0]
    size, cell = 100, 0.1
    idx = (np.arange(size) - size / 2 + 0.5) * cell
    lx, ly = np.meshgrid(idx, idx)  # [row, col]: x along columns
    c, s = np.cos(start[2]), np.sin(start[2])
    wx = start[0] + c * lx - s * ly + shift_m
    wy = start[1] + s * lx + c * ly
    d = distance_to_walls(world.walls, np.stack([wx.ravel(), wy.ravel()], axis=1))
    grid = np.where(d.reshape(size, size) <= 0.07, 0, 255).astype(np.uint8)
    return world, grid, start


def test_that_a_map_drawn_from_the_true_walls_scores_full_precision_and_coverage() -> None:
    world, grid, start = _true_map("two_rooms", 0.0)
    precision, coverage = map_scores(world, grid, 0.1, start)  # type: ignore[arg-type]
    assert precision == 1.0
    assert coverage is not None and coverage >= 0.95


def test_that_a_map_half_a_metre_off_scores_low() -> None:
    world, grid, start = _true_map("two_rooms", 0.5)
    precision, coverage = map_scores(world, grid, 0.1, start)  # type: ignore[arg-type]
    assert precision is not None and precision < 0.6
    assert coverage is not None and coverage < 0.6


def test_that_wall_samples_keep_only_walls_facing_free_space() -> None:
    world = load_world("two_rooms")
    samples = wall_samples(world)
    assert len(samples) > 100
    assert np.all(distance_to_walls(world.walls, samples) < 1e-9)  # on the walls
    assert near_any(world.free.centres(), samples, 0.15).all()


def test_that_the_map_offset_moves_the_slam_score_s_frame_and_not_the_flow_deck_s() -> None:
    """An agent reporting its exact pose in a map frame shifted by ``map_offset`` scores zero
    SLAM error; not reporting the shift costs exactly it; the flow deck's score is the same."""
    from deploy.metrics import to_frame
    from deploy.scoring import Mission, Scorer
    from protocol.messages import Telemetry
    from world.process import truth_message
    from world.sim import Simulation

    w = load_world("two_rooms")
    offset = (0.03, -0.04)
    scores = []
    for reported in (offset, (0.0, 0.0)):
        sim = Simulation(w, 1, 5)
        scorer = Scorer(Mission(w, 1, 5))
        for tick in range(40):
            reading = sim.sense()
            scorer.on_truth(truth_message(sim, tick, tick == 39, reading.est))
            p = to_frame(np.asarray(w.starts[0]), sim.motion.pose[:1])[0]
            pose = (float(p[0] + offset[0]), float(p[1] + offset[1]), float(p[2]))
            scorer.on_telemetry(Telemetry(tick=tick, uav=0, pose=pose, map_offset=reported))
            sim.command(0, 0.3, 0.1, 0.2, ())
            sim.step()
        a = scorer.summary(0.0).per_agent[0]
        scores.append((a.ate_rmse_m, a.odometry_ate_rmse_m))
    (ate, odo), (ate_unshifted, odo_unshifted) = scores
    assert ate == 0.0
    assert ate_unshifted == np.round(np.hypot(*offset), 4)
    assert odo == odo_unshifted and odo > 0.0


def test_that_truth_coverage_batched_marks_the_cells_of_one_tick_at_a_time() -> None:
    """The monitor stamps ten ticks of poses at once: the cells seen are those of stamping
    each tick on its own, and reading the fraction mid-batch counts the ticks so far."""
    world = load_world("two_rooms")
    rng = np.random.default_rng(3)
    free = world.free
    rows, cols = np.nonzero(free.mask)
    pick = rng.choice(len(rows), size=(37, 3))
    poses = np.stack(
        [
            free.origin[0] + (cols[pick] + 0.5) * free.cell_m,
            free.origin[1] + (rows[pick] + 0.5) * free.cell_m,
            rng.uniform(-np.pi, np.pi, size=(37, 3)),
        ],
        axis=2,
    )  # (ticks, UAVs, 3): UAVs all over the free space, any heading
    alive = rng.random((37, 3)) > 0.2
    one = CoverageTruth(world)
    batched = CoverageTruth(world)
    for t in range(37):
        one.update(poses[t], alive[t])
        one.flush()
        batched.update(poses[t], alive[t])
        if t == 14:  # read mid-batch: what the first 15 ticks saw
            assert batched.fraction == one.fraction
    assert one.fraction > 0.05
    assert np.array_equal(batched.seen, one.seen)


def test_that_the_monitor_waits_for_the_final_pose_but_a_crtp_agent_may_end_two_short() -> None:
    """The last truth tick is 20: a directly linked agent whose last pose is tick 18 is still
    behind (its pose of tick 20 is due); over CRTP, whose ticks follow the Crazyflie's clock,
    18 is the end, and 16 is still behind."""
    from deploy.scoring import Mission, Scorer
    from protocol.messages import Telemetry
    from world.process import truth_message
    from world.sim import Simulation

    w = load_world("two_rooms")
    behind = {}
    for link, last in (("direct", 18), ("direct", 20), ("crtp", 18), ("crtp", 16)):
        sim = Simulation(w, 1, 5)
        scorer = Scorer(Mission(w, 1, 5, link=link))
        scorer.on_truth(truth_message(sim, 20, True, sim.sense().est))
        scorer.on_telemetry(Telemetry(tick=last, uav=0, pose=(0.0, 0.0, 0.0)))
        behind[link, last] = scorer.telemetry_behind()
    assert behind == {
        ("direct", 18): {0: 18},
        ("direct", 20): {},
        ("crtp", 18): {},
        ("crtp", 16): {0: 16},
    }


def test_that_a_room_no_camera_saw_is_one_unseen_region_of_its_area() -> None:
    # two_rooms: two 3.6 m x 4 m rooms joined by a door at x = 3.6 m. Cameras looking all
    # round from every free cell west of the door see the west room, never the east one
    world = load_world("two_rooms")
    free = world.free
    truth = CoverageTruth(world)
    assert truth.unseen_regions() == (1, free.area_m2)  # nothing seen: all of it
    centres = free.centres()
    west = centres[centres[:, 0] < 3.2]
    for yaw in np.linspace(-np.pi, np.pi, 8, endpoint=False):
        poses = np.column_stack([west, np.full(len(west), yaw)])
        truth.update(poses, np.ones(len(poses), dtype=bool))
    regions, area = truth.unseen_regions()
    assert regions == 1
    east_m2 = float((centres[:, 0] > 3.6).sum()) * free.cell_m**2
    assert abs(area - east_m2) < 0.15 * east_m2
    for yaw in np.linspace(-np.pi, np.pi, 8, endpoint=False):
        poses = np.column_stack([centres, np.full(len(centres), yaw)])
        truth.update(poses, np.ones(len(poses), dtype=bool))
    assert truth.unseen_regions() == (0, 0.0)
