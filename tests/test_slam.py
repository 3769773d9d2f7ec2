"""tinySLAM core: map update, matcher, scan window, gating, closed loop on a two-room layout."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from agent.slam import FourBeamSlam, SlamConfig
from agent.slam_gating import constrained_direction, grid_phase
from agent.slam_map import Rays, new_map, update_map
from agent.slam_match import Interp, Scorer, match_scan
from agent.slam_scan import BEAM_ANGLES, ScanAccumulator
from protocol.messages import TICK_S
from tests.reference_slam import eq1
from world.geometry import cast_rays

#: the map update and the random walk the agents fly
FLOWN_MAP = SlamConfig().map_update()
FLOWN_MATCH = SlamConfig().match()
ORIGIN = (0.0, 0.0, 0.0)


def _from_origin(hits: np.ndarray) -> Rays:
    """Rays from the body-frame origin to ``hits``."""
    return Rays(np.zeros_like(hits), hits)


# Two 4 m x 4 m rooms side by side with a 1 m door, and a pillar in the first room [m].
TWO_ROOMS = np.array(
    [
        [0, 0, 8, 0],
        [8, 0, 8, 4],
        [8, 4, 0, 4],
        [0, 4, 0, 0],
        [4, 0, 4, 1.5],
        [4, 2.5, 4, 4],
        [1.8, 2.6, 2.4, 2.6],
        [2.4, 2.6, 2.4, 3.0],
        [2.4, 3.0, 1.8, 3.0],
        [1.8, 3.0, 1.8, 2.6],
    ],
    dtype=float,
)
WAYPOINTS = [
    (3.0, 1.0), (3.0, 3.2), (1.0, 3.2), (1.0, 1.0), (3.3, 2.0), (5.0, 2.0), (7.0, 1.0),
    (7.0, 3.0), (5.0, 3.0), (5.0, 1.0), (4.6, 2.0), (3.0, 2.0), (1.0, 2.0),
]  # fmt: skip


def simulate(
    seed: int,
    duration_s: float = 180.0,
    start: tuple[float, float, float] = (3.537, 1.023, 0.0),
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fly a turning waypoint tour at 0.3 m/s; returns (truth, odometry, ranges), start frame.

    Odometry: a 0.5 % scale error, a slowly wandering velocity bias, velocity noise, a
    wandering gyro bias: a few tenths of a metre and a few degrees of drift in 180 s.
    Ranges: cast from the true pose, noise 2 mm + 0.4 % of range, nan beyond 4 m.
    """
    rng = np.random.default_rng(seed)
    dt, n = TICK_S, round(duration_s / TICK_S)
    truth, odom, ranges = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 4))
    x, y, th = start
    o = np.zeros(3)
    bias, gbias = np.zeros(2), 0.0
    scale = 1.0 + rng.normal(0, 0.005)
    wi = 0
    for i in range(n):
        tx, ty = WAYPOINTS[wi % len(WAYPOINTS)]
        if math.hypot(tx - x, ty - y) < 0.15:
            wi += 1
            tx, ty = WAYPOINTS[wi % len(WAYPOINTS)]
        err = math.remainder(math.atan2(ty - y, tx - x) - th, math.tau)
        w = max(-1.0, min(1.0, 2.0 * err))
        v = 0.3 * math.cos(err) ** 2 if abs(err) < math.pi / 2 else 0.0
        v = min(v, 0.5 * math.hypot(tx - x, ty - y) + 0.05)
        x, y, th = x + v * math.cos(th) * dt, y + v * math.sin(th) * dt, th + w * dt
        c, s = math.cos(start[2]), math.sin(start[2])
        dx, dy = x - start[0], y - start[1]
        truth[i] = (c * dx + s * dy, -s * dx + c * dy, th - start[2])
        bias = 0.999 * (bias + rng.normal(0, 0.0004, 2))
        gbias = 0.999 * (gbias + rng.normal(0, 0.00002))
        vm = np.array([v * scale, 0.0]) + bias + rng.normal(0, 0.01, 2)
        wm = w + gbias + rng.normal(0, 0.005)
        o[0] += (math.cos(o[2]) * vm[0] - math.sin(o[2]) * vm[1]) * dt
        o[1] += (math.sin(o[2]) * vm[0] + math.cos(o[2]) * vm[1]) * dt
        o[2] += wm * dt
        odom[i] = o
        r = cast_rays(TWO_ROOMS, np.full((4, 2), (x, y)), th + BEAM_ANGLES)
        r = r + rng.normal(0, 1, 4) * (0.002 + 0.004 * np.minimum(r, 10.0))
        r[~(r <= 4.0)] = np.nan
        ranges[i] = r
    return truth, odom, ranges


def ate(est: np.ndarray, truth: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((est[:, :2] - truth[:, :2]) ** 2, axis=1))))


def test_that_eq1_is_the_papers_integer_arithmetic_exactly() -> None:
    rng = np.random.default_rng(1)
    n = rng.integers(0, 256, 500).astype(np.uint8)
    y = rng.choice([0, 255], 500).astype(np.uint8)
    for alpha in (0, 1, 50, 128, 255):
        expected = [
            ((255 - alpha) * int(a) + alpha * int(b)) // 255 for a, b in zip(n, y, strict=True)
        ]
        assert eq1(n, y, alpha).tolist() == expected
    assert eq1(np.array([254]), np.array([255]), 50)[0] == 254  # floor: free saturates below 255


def test_that_a_hit_ray_clears_free_cells_and_darkens_the_hit_with_the_hole_profile() -> None:
    g = new_map(20)  # 0.1 m cells, map centre at the corner of cells 9 and 10
    hit = np.array([[0.55, 0.0]])  # at the centre of cell 15
    update_map(g, 0.1, ORIGIN, _from_origin(hit), replace(FLOWN_MAP, alpha=255, hole_width_m=0.4))
    row = g[10].tolist()
    assert row[10:14] == [255, 255, 255, 255]  # free up to hole/2 before the hit
    assert abs(row[14] - 128) <= 1 and row[15] == 0 and abs(row[16] - 128) <= 1  # V trough
    assert row[17] == 255  # hole/2 behind the hit the trough is back to free
    assert row[18:] == [127, 127] and row[:10] == [127] * 10  # beyond the ray: unknown
    assert (g[np.arange(20) != 10] == 127).all()

    g2 = new_map(20)
    update_map(g2, 0.1, ORIGIN, _from_origin(hit), replace(FLOWN_MAP, alpha=50, hole_width_m=0.4))
    assert (g2[10, 10:14] > 127).all() and g2[10, 15] < 127  # one update only moves a little
    assert g2[10, 15] == eq1(np.array([127]), np.array([0]), 50)[0]


def test_that_a_reading_brighter_than_a_settled_wall_moves_it_with_the_low_alpha() -> None:
    """A hit 20 cm beyond a wall the map holds (a pose ahead of the truth) brightens the
    settled wall with the low alpha; a hit 20 cm short of it darkens the settled free cells
    before it, and new cells, with the full alpha; without the low alpha, all get the full."""
    assert FLOWN_MAP.contra is not None
    for params in (FLOWN_MAP, replace(FLOWN_MAP, contra=None)):
        low = params.contra.alpha if params.contra is not None else params.alpha
        g = new_map(20)
        g[10, 10:15] = 250  # settled free
        g[10, 15] = 10  # a settled wall at x = 0.55 m (cell 15)
        update_map(g, 0.1, ORIGIN, _from_origin(np.array([[0.35, 0.0]])), params)
        assert g[10, 13] == eq1(np.array([250]), np.array([0]), params.alpha)[0]  # the ghost
        g[10, 10:15], g[10, 15] = 250, 10
        g[10, 16:] = 127  # behind the wall: unknown
        update_map(g, 0.1, ORIGIN, _from_origin(np.array([[0.75, 0.0]])), params)
        assert g[10, 15] == eq1(np.array([10]), np.array([255]), low)[0]  # the wall, brightened
        assert g[10, 17] == eq1(np.array([127]), np.array([0]), params.alpha)[0]  # new cell


def test_that_a_short_range_is_drawn_not_dropped() -> None:
    g = new_map(20)
    hit = np.array([[0.0, 0.2]])  # 20 cm, under half the 0.6 m hole: cell (10, 12)
    params = replace(FLOWN_MAP, alpha=255, hole_width_m=0.6)
    update_map(g, 0.1, (0.05, 0.05, 0.0), _from_origin(hit), params)
    assert g[12, 10] < 20  # the hit cell is dark
    assert g[10, 10] > 200  # the sensor's own cell stays free


def test_that_a_no_return_beam_clears_free_space_up_to_the_clear_range_and_spares_walls() -> None:
    nan = float("nan")
    ranges = np.array([nan, 1.0, nan, nan])  # front: nothing within reach; back: 1 m
    unshifted = replace(SlamConfig(), phase_ticks=0)  # the map frame is the start frame
    slam = FourBeamSlam(replace(unshifted, clear_floor=90), seed=0)
    slam.grid[50, 70] = 40  # a wall the map holds 2 m ahead (x = 2.05 m)
    slam.step(ranges, (0.05, 0.05, 0.0))  # at the centre of cell (50, 50), facing +x
    row = slam.grid[50]
    assert (row[51:70] > 127).all() and (row[71:84] > 127).all()  # x = 0.15 ... 3.35 m
    assert (row[86:] == 127).all()  # beyond 3.5 m: unknown still
    assert row[70] == 40  # the held wall is left as it is
    assert row[40] < 127  # the back beam's hit at x = -0.95 m
    assert (slam.grid[60:84, 50] > 127).all()  # the left beam's no return, along +y
    assert (slam.grid[60, 55:] == 127).all()  # off the beams: untouched

    off = FourBeamSlam(replace(unshifted, clear_no_return=False), seed=0)
    off.step(ranges, (0.05, 0.05, 0.0))
    assert (off.grid[50, 51:] == 127).all()  # without clearing, nothing ahead is mapped

    nofloor = FourBeamSlam(replace(unshifted, clear_floor=0), seed=0)
    nofloor.grid[50, 70] = 40
    nofloor.step(ranges, (0.05, 0.05, 0.0))
    assert nofloor.grid[50, 70] > 40


def _room_scan(pose: tuple[float, float, float], n: int = 360) -> np.ndarray:
    walls = np.array([[-2, -1.5, 3, -1.5], [3, -1.5, 3, 2], [3, 2, -2, 2], [-2, 2, -2, -1.5],
                      [0.5, 0.3, 1.0, 0.3], [1.0, 0.3, 1.0, 0.9]])  # fmt: skip
    ang = np.linspace(-math.pi, math.pi, n, endpoint=False)
    r = cast_rays(walls, np.full((n, 2), pose[:2]), pose[2] + ang)
    return np.stack([r * np.cos(ang), r * np.sin(ang)], axis=1)


@pytest.mark.parametrize(
    ("cell_m", "interp", "tol_m"), [(0.05, "nearest", 0.03), (0.1, "bilinear", 0.03)]
)
def test_that_the_matcher_recovers_a_known_pose_offset(
    cell_m: float, interp: Interp, tol_m: float
) -> None:
    g = new_map(round(8 / cell_m))
    for _ in range(5):
        pts = _room_scan((0.0, 0.0, 0.0))
        update_map(g, cell_m, ORIGIN, _from_origin(pts), replace(FLOWN_MAP, alpha=100))
    true_pose = (0.3, -0.2, math.radians(10.0))
    scan = _room_scan(true_pose)
    start = (0.3 + 0.12, -0.2 - 0.08, math.radians(10.0 + 6.0))  # the odometry's guess
    rng = np.random.default_rng(3)
    walk = replace(
        FLOWN_MATCH, sigma_xy_m=0.1, sigma_theta_rad=math.radians(10), n_steps=1000, interp=interp
    )
    pose, _ = match_scan(g, cell_m, scan, start, rng, walk)
    assert math.hypot(pose[0] - true_pose[0], pose[1] - true_pose[1]) < tol_m
    assert abs(math.degrees(pose[2] - true_pose[2])) < 1.0


def test_that_the_accumulated_scan_is_built_from_the_known_motion() -> None:
    acc = ScanAccumulator(3)
    # Tick 0 at the origin facing +x, tick 1 at (1, 0) facing +y, tick 2 at (1, 1) facing +y.
    acc.push(np.array([2.0, np.nan, np.nan, np.nan]), (0.0, 0.0, 0.0))  # front beam hits (2, 0)
    acc.push(np.array([np.nan, np.nan, 0.5, np.nan]), (1.0, 0.0, math.pi / 2))  # left: (0.5, 0)
    acc.push(np.array([np.nan, 1.0, np.nan, np.nan]), (1.0, 1.0, math.pi / 2))  # back: (1, 0)
    origins, hits = acc.scan()
    # Latest body frame: origin (1, 1), x along world +y, y along world -x.
    world = np.array([[1.0, 0.0], [0.5, 0.0], [2.0, 0.0]])  # newest first
    expected = np.stack([world[:, 1] - 1.0, -(world[:, 0] - 1.0)], axis=1)
    np.testing.assert_allclose(hits, expected, atol=1e-6)
    np.testing.assert_allclose(origins, [[0, 0], [-1, 0], [-1, 1]], atol=1e-6)
    acc.push(np.array([3.0, np.nan, np.nan, np.nan]), (1.0, 1.0, math.pi / 2))
    assert len(acc.scan()[1]) == 3  # the oldest tick fell out of the window


def test_that_four_beam_slam_beats_drifting_odometry_in_two_rooms() -> None:
    errs, odom_errs = [], []
    for seed in (0, 1):
        truth, odom, ranges = simulate(seed)
        slam = FourBeamSlam(SlamConfig(), seed=seed)
        est = np.array([slam.step(ranges[i], tuple(odom[i])) for i in range(len(truth))])
        est[:, :2] -= slam.offset  # the map frame is the start frame shifted by it
        errs.append(ate(est, truth))
        odom_errs.append(ate(odom, truth))
        assert slam.state_bytes() < 29_000
        assert slam.grid.dtype == np.uint8 and slam.grid.shape == (100, 100)
    assert min(odom_errs) > 0.12  # the flow deck alone drifts tens of centimetres
    for e, o in zip(errs, odom_errs, strict=True):
        assert e < 0.07 and e < 0.4 * o


def test_that_the_bilinear_score_is_the_mean_of_per_point_bilinear_reads() -> None:
    rng = np.random.default_rng(4)
    g = rng.integers(0, 256, (20, 20)).astype(np.uint8)
    gp = np.pad(g, 2, constant_values=127).astype(np.float64)  # the scorer's unknown border
    pts = rng.uniform(-0.5, 0.5, (7, 2))  # inside the map: no clipping
    poses = rng.normal(0.0, 0.1, (5, 3))
    got = Scorer(g, 0.1, pts, "bilinear")(poses)
    for pose, s in zip(poses, got, strict=True):
        c, sn = math.cos(pose[2]), math.sin(pose[2])
        vals = []
        for px, py in pts:  # cell coordinates of the padded map, centres at +0.5
            x = (pose[0] + c * px - sn * py) / 0.1 + 10 + 2 - 0.5
            y = (pose[1] + sn * px + c * py) / 0.1 + 10 + 2 - 0.5
            x0, y0 = math.floor(x), math.floor(y)
            fx, fy = x - x0, y - y0
            v0 = gp[y0, x0] * (1 - fx) + gp[y0, x0 + 1] * fx
            v1 = gp[y0 + 1, x0] * (1 - fx) + gp[y0 + 1, x0 + 1] * fx
            vals.append(v0 * (1 - fy) + v1 * fy)
        assert abs(s - float(np.mean(vals))) < 1e-3  # float32 reads: ~1e-5 of a level


def _wall_map(
    walls_rows: list[int] | None = None, walls_cols: list[int] | None = None
) -> np.ndarray:
    """A 100 x 100 map, free, with full-length walls along the given rows / columns."""
    g = np.full((100, 100), 255, dtype=np.uint8)
    for r in walls_rows or []:
        g[r - 1 : r + 2, :] = 0
    for c in walls_cols or []:
        g[:, c - 1 : c + 2] = 0
    return g


def test_that_hits_on_one_wall_constrain_only_the_direction_across_it() -> None:
    # a wall along row 60 (y = 1.0 m): hits on its near face, spread along x
    g = _wall_map(walls_rows=[60])
    hits = np.stack([np.linspace(-2.0, 2.0, 30), np.full(30, 0.88)], axis=1)
    u = constrained_direction(g, 0.1, hits, 0.2)
    assert u is not None
    assert abs(u[1]) == pytest.approx(1.0, abs=1e-6)  # across the wall: y


def test_that_hits_in_a_one_cell_trough_uneven_along_the_wall_constrain_only_across_it() -> None:
    # the trough as an agent's map held one wall (4debe413, seed 2, agent 1 at 31 s): one cell
    # dark, its depth and its flanks uneven along the wall, so the gradient at a hit's own cell
    # points along the wall as often as across it
    g = np.full((100, 100), 249, dtype=np.uint8)
    g[:, :62] = 127
    g[:, 63] = np.resize([177, 199, 177, 163, 147, 163, 147, 177, 147, 127], 100)
    g[:, 64] = np.resize([21, 21, 22, 39, 42, 41, 58, 68, 74, 60, 40, 30], 100)
    g[:, 65] = np.resize([174, 221, 199, 208, 193, 200, 207, 190, 195, 209], 100)
    hits = np.stack([np.full(20, 1.45), np.linspace(0.8, 1.4, 20)], axis=1)  # in that cell
    u = constrained_direction(g, 0.1, hits, 0.2)
    assert u is not None
    assert abs(u[0]) == pytest.approx(1.0, abs=1e-3)  # across the wall: x


def test_that_hits_on_two_walls_at_a_corner_constrain_both_directions() -> None:
    g = _wall_map(walls_rows=[60], walls_cols=[70])
    along_row = np.stack([np.linspace(-2.0, 1.5, 20), np.full(20, 0.88)], axis=1)
    along_col = np.stack([np.full(20, 1.88), np.linspace(-2.0, 0.5, 20)], axis=1)
    assert constrained_direction(g, 0.1, np.vstack([along_row, along_col]), 0.2) is None


def test_that_the_grid_phase_puts_the_walls_met_head_on_at_cell_centres() -> None:
    nan = float("nan")
    # facing +x at the origin: a wall 0.60 m ahead (on a cell boundary), one 1.23 m to the left
    ox, oy = grid_phase(np.array([0.60, nan, 1.23, nan]), (0.0, 0.0, 0.0), 0.1)
    assert abs(ox) == pytest.approx(0.05, abs=1e-9)
    assert ((0.60 + ox) / 0.1) % 1.0 == pytest.approx(0.5, abs=1e-9)
    assert ((1.23 + oy) / 0.1) % 1.0 == pytest.approx(0.5, abs=1e-9)
    assert abs(oy) <= 0.05 + 1e-12
    # walls ahead and behind at x = 1.02 and -0.98, both at phase 0.2 of a cell: to 0.5
    ox, _ = grid_phase(np.array([1.0, 1.0, nan, nan]), (0.02, 0.0, 0.0), 0.1)
    assert ox == pytest.approx(0.03, abs=1e-9)
    # at phases 0.2 and 0.4 (x = 1.02 and -0.96): a shift between the two each would want
    ox, _ = grid_phase(np.array([1.02, 0.96, nan, nan]), (0.0, 0.0, 0.0), 0.1)
    assert 0.01 < ox < 0.03  # between the shifts each would want (0.03 and 0.01)
    # beams 45 degrees off both axes say nothing about either: no shift
    assert grid_phase(np.array([1.0, 1.0, 1.0, 1.0]), (0.0, 0.0, math.pi / 4), 0.1) == (0.0, 0.0)
    # the reading's pose counts: 0.3 m ahead of x = 0.27 is a wall at 0.57
    ox, _ = grid_phase(np.array([0.3, nan, nan, nan]), (0.27, 0.0, 0.0), 0.1)
    assert ((0.57 + ox) / 0.1) % 1.0 == pytest.approx(0.5, abs=1e-9)


def test_that_a_start_turn_against_walls_on_cell_boundaries_is_not_pulled_half_a_cell() -> None:
    """A 4.6 m x 4.6 m room and a start 0.6 m from two walls (cell boundaries of an unshifted
    grid): turning in place for 20 s, the SLAM pose stays within 2 cm of the truth."""
    room = np.array([[0, 0, 4.6, 0], [4.6, 0, 4.6, 4.6], [4.6, 4.6, 0, 4.6], [0, 4.6, 0, 0]])
    rng = np.random.default_rng(3)
    start = np.array([0.6, 0.6])
    worst = {}
    for phase in (True, False):
        slam = FourBeamSlam(SlamConfig() if phase else replace(SlamConfig(), phase_ticks=0), 3)
        errs = []
        for k in range(200):
            th = 0.5 * k * TICK_S  # 0.5 rad/s, as the start turn
            r = cast_rays(room, np.tile(start, (4, 1)), th + BEAM_ANGLES)
            r = r + rng.normal(0, 1, 4) * (0.002 + 0.01 * r)
            r[~(r <= 4.0)] = np.nan
            pose = slam.step(r, (0.0, 0.0, th))  # the flow deck, still, exact
            errs.append(math.hypot(pose[0] - slam.offset[0], pose[1] - slam.offset[1]))
        worst[phase] = max(errs[40:])
    assert worst[True] < 0.02
    assert worst[False] > 0.03  # the unshifted grid: the flat-floored trough lets it slide
