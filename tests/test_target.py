"""Coverage map, next camera point and path planning on constructed maps."""

from __future__ import annotations

import dataclasses
import itertools
import math
from typing import Any

import numpy as np
import pytest

from agent.coverage import (
    footprint_mask,
    in_footprint,
    new_coverage_map,
    stamp_poses,
    time_step,
)
from agent.params import ExplorationParams
from agent.path import line_of_sight, next_waypoint, plan_path, steer_point
from agent.target import (
    Vantage,
    candidate_mask,
    choose_target,
    frontier_mask,
    geodesic_distance,
    needs_retarget,
)
from agent.traversable import (
    extend_wall_ends,
    traversable_mask,
    wall_ends_and_directions,
    within,
)
from agent.window import known_window
from protocol.geometry import MapFrame
from protocol.messages import TICK_S

SIZE, CELL = 100, 0.1
FRAME = MapFrame(SIZE, CELL)
FREE, OCC, UNKNOWN = 255, 0, 127
P = ExplorationParams()  # the values that fly


def _with(**changes: Any) -> ExplorationParams:
    """The flown parameters with ``changes``."""
    return dataclasses.replace(P, **changes)


def _choose(
    m: np.ndarray,
    g: np.ndarray,
    t_step: int,
    cam: Any,
    uav: Any,
    lam: float,
    sigma1: float,
    sigma2: float,
    **changes: Any,
) -> tuple[float, float] | None:
    """`choose_target` with no previous target, and λ, σ1, σ2 (and ``changes``) set."""
    p = _with(lam=lam, sigma1=sigma1, sigma2=sigma2, **changes)
    return choose_target(m, g, CELL, Vantage(t_step, uav, cam), p)


def _xy(row: int, col: int) -> tuple[float, float]:
    return ((col - SIZE / 2 + 0.5) * CELL, (row - SIZE / 2 + 0.5) * CELL)


def _cell(x: float, y: float) -> tuple[int, int]:
    return math.floor(y / CELL + SIZE / 2), math.floor(x / CELL + SIZE / 2)


def _box_room(r0: int = 30, r1: int = 70, c0: int = 30, c1: int = 70) -> np.ndarray:
    """Unknown map with a free room [r0, r1) × [c0, c1) walled by one ring of occupied cells."""
    g = np.full((SIZE, SIZE), UNKNOWN, dtype=np.uint8)
    g[r0 - 1 : r1 + 1, c0 - 1 : c1 + 1] = OCC
    g[r0:r1, c0:c1] = FREE
    return g


def test_that_time_step_is_floor_and_clipped() -> None:
    assert time_step(0.0, 1.0) == 1
    assert time_step(3.7, 1.0) == 3
    assert time_step(7.9, 0.5) == 15
    assert time_step(1e6, 1.0) == 255


@pytest.mark.parametrize("theta", [0.0, 0.4, 1.0, math.pi / 2, 2.7])
def test_that_footprint_mask_area_is_w_times_l(theta: float) -> None:
    m = footprint_mask(FRAME, (0.13, -0.21, theta), P)
    assert m.sum() * CELL**2 == pytest.approx(P.w * P.l, rel=0.15)


def test_that_footprint_is_centred_r_c_ahead_along_heading() -> None:
    m = footprint_mask(FRAME, (0.0, 0.0, math.pi / 2), P)
    rows, cols = np.nonzero(m)
    cx = ((cols - SIZE / 2 + 0.5) * CELL).mean()
    cy = ((rows - SIZE / 2 + 0.5) * CELL).mean()
    assert cx == pytest.approx(0.0, abs=0.02) and cy == pytest.approx(0.5, abs=0.02)
    # along the heading (here y) the extent is w = 0.6, across it l = 0.8
    assert (P.r_c, P.w, P.l) == (0.5, 0.6, 0.8)
    assert np.ptp(rows) + 1 == 6 and np.ptp(cols) + 1 == 8
    assert in_footprint((0.0, 0.5), (0.0, 0.0, math.pi / 2), P)
    assert not in_footprint((0.0, -0.5), (0.0, 0.0, math.pi / 2), P)


def test_that_occlusion_hides_cells_behind_a_wall() -> None:
    g = np.full((SIZE, SIZE), FREE, dtype=np.uint8)
    _, c = _cell(0.3, 0.0)
    g[:, c] = OCC  # a wall across x = 0.3
    pose = (0.0, 0.0, 0.0)
    m = footprint_mask(FRAME, pose, P, g)
    cols = np.nonzero(m)[1]
    assert cols.max() <= c  # the wall itself is seen, nothing beyond
    assert m.sum() > 0


def test_that_stamping_self_and_others_marks_their_footprints() -> None:
    m = new_coverage_map(SIZE)
    stamp_poses(m, np.array([[0.0, 0.0, 0.0]]), 7, CELL, P)
    stamp_poses(m, np.array([[-2.0, -2.0, 0.0], [2.0, 2.0, 1.0]]), 9, CELL, P)
    assert m[_cell(0.5, 0.0)] == 7
    assert m[_cell(-1.5, -2.0)] == 9
    assert float((m > 0).mean()) == pytest.approx(3 * 48 / SIZE**2, rel=0.2)


@pytest.mark.parametrize("seed", range(6))
def test_that_stamping_many_poses_at_once_marks_each_ones_visible_footprint(seed: int) -> None:
    # random walls and 40 poses, some across the map's edge, some off it (their origin too);
    # together, the cells of each pose's own occluded `footprint_mask`, no more, no fewer
    rng = np.random.default_rng(seed)
    g = np.full((SIZE, SIZE), FREE, dtype=np.uint8)
    for _ in range(12):
        r, c = rng.integers(0, SIZE, 2)
        if rng.random() < 0.5:
            g[r, c : c + rng.integers(3, 20)] = OCC
        else:
            g[r : r + rng.integers(3, 20), c] = OCC
    half = SIZE * CELL / 2
    poses = np.column_stack(
        [
            rng.uniform(-half - 1.0, half + 1.0, 40),
            rng.uniform(-half - 1.0, half + 1.0, 40),
            rng.uniform(-np.pi, np.pi, 40),
        ]
    )
    # without occlusion, every cell centre of the map against every rectangle, written out
    cx, cy = np.meshgrid(*[(np.arange(SIZE) - SIZE / 2 + 0.5) * CELL] * 2)
    literal = np.zeros((SIZE, SIZE), dtype=bool)
    for x, y, th in poses:
        dx, dy = cx - (x + 0.5 * np.cos(th)), cy - (y + 0.5 * np.sin(th))
        a1, a2 = dx * np.cos(th) + dy * np.sin(th), -dx * np.sin(th) + dy * np.cos(th)
        literal |= (np.abs(a1) <= 0.3 + 1e-9) & (np.abs(a2) <= 0.4 + 1e-9)
    for occlusion in (g, None):
        expected = np.zeros((SIZE, SIZE), dtype=bool)
        for pose in poses:
            expected |= footprint_mask(FRAME, pose, P, occlusion)
        if occlusion is None:
            np.testing.assert_array_equal(expected, literal)
        m = new_coverage_map(SIZE)
        stamp_poses(m, poses, 12, CELL, P, occlusion)
        np.testing.assert_array_equal(m > 0, expected)
        assert set(np.unique(m)) <= {0, 12}
    assert expected.sum() > 500  # the footprints are not all off the map


def test_that_a_pose_with_a_non_finite_number_stamps_nothing() -> None:
    g = np.full((SIZE, SIZE), FREE, dtype=np.uint8)
    good = np.array([[0.0, 0.0, 0.3]])
    bad = np.array([[np.nan, 0.0, 0.0], [np.inf, 0.0, 0.0], [1e300, 0.0, 0.0], [0.0, 0.0, np.nan]])
    alone, mixed = new_coverage_map(SIZE), new_coverage_map(SIZE)
    stamp_poses(alone, good, 5, CELL, P, g)
    stamp_poses(mixed, np.vstack([bad[:2], good, bad[2:]]), 5, CELL, P, g)
    np.testing.assert_array_equal(mixed, alone)
    assert alone.sum() > 0


def test_that_the_stalest_reachable_cell_wins() -> None:
    g = _box_room()
    m = np.full((SIZE, SIZE), 50, dtype=np.uint8)
    m[g != FREE] = 0  # walls and unknown: never seen, but never candidates
    m[40, 60] = 5  # stale cell inside the room
    m[35, 35] = 20  # less stale
    tgt = _choose(m, g, 60, (0.0, 0.0), (0.0, 0.0), 1.0, 0.5, 0.5)
    assert tgt == pytest.approx(_xy(40, 60))


def test_that_proximity_breaks_ties_between_equally_stale_cells() -> None:
    g = _box_room()
    m = np.zeros((SIZE, SIZE), dtype=np.uint8)  # everything equally unseen
    cam = _xy(45, 62)
    # the paper's straight distance from the camera centre
    tgt = _choose(m, g, 10, cam, _xy(50, 50), 0.1, 1.0, 0.0, geodesic=False)
    assert tgt == pytest.approx(cam)


def test_that_unreachable_or_occupied_cells_never_win() -> None:
    g = _box_room(30, 70, 30, 50)
    # a second, sealed room to the right: free but unreachable
    g[29:71, 51:71] = OCC
    g[30:70, 52:70] = FREE
    m = np.full((SIZE, SIZE), 200, dtype=np.uint8)
    m[30:70, 52:70] = 0  # the sealed room is the stalest
    m[g == OCC] = 0  # so are the walls
    m[g == UNKNOWN] = 0  # and unknown space
    rng = np.random.default_rng(4)
    cand = candidate_mask(g, CELL, _xy(50, 40), P)
    for _ in range(20):
        cam = rng.uniform(-2.0, 2.0, 2)
        lam = float(rng.uniform(0.0, 1.0))
        tgt = _choose(m, g, 210, cam, _xy(50, 40), lam, 0.5, 0.5)
        assert tgt is not None
        r, c = _cell(*tgt)
        assert g[r, c] == FREE and 30 <= c < 50 and cand[r, c]


def test_that_no_target_when_nothing_is_reachable() -> None:
    g = np.full((SIZE, SIZE), UNKNOWN, dtype=np.uint8)
    m = new_coverage_map(SIZE)
    assert _choose(m, g, 3, (0.0, 0.0), (0.0, 0.0), 0.5, 1.0, 1.0) is None


def test_that_lambda_one_with_shared_maps_gives_every_agent_the_same_point() -> None:
    g = _box_room()
    rng = np.random.default_rng(5)
    m = rng.integers(1, 100, size=(SIZE, SIZE)).astype(np.uint8)
    points = set()
    for _ in range(5):
        uav = np.array(_xy(50, 50)) + rng.uniform(-1.0, 1.0, 2)
        cam = uav + 0.5 * np.array([1.0, 0.0])
        prev = rng.uniform(-1.5, 1.5, 2)
        p = _with(lam=1.0, sigma1=2.0, sigma2=2.0)
        points.add(choose_target(m, g, CELL, Vantage(120, uav, cam, prev), p))
    assert len(points) == 1


def test_that_geodesic_distance_prefers_the_room_you_are_in() -> None:
    # two rooms split by a wall with a door far away at the top
    g = _box_room(30, 70, 30, 70)
    g[30:62, 50] = OCC  # door: rows 62…69
    m = np.full((SIZE, SIZE), 100, dtype=np.uint8)
    m[g != FREE] = 0
    m[40, 53] = 0  # stale cell just across the wall (right room)
    m[40, 38] = 0  # equally stale cell in our room, farther in straight line
    uav = _xy(40, 47)
    cam = (uav[0] + 0.5, uav[1])  # facing +x: the camera looks over the wall
    straight = _choose(m, g, 110, cam, uav, 0.0, 1.0, 0.0, geodesic=False)
    geo = _choose(m, g, 110, cam, uav, 0.0, 1.0, 0.0, geodesic=True)
    assert straight == pytest.approx(_xy(40, 53))  # the paper's straight distance
    assert geo == pytest.approx(_xy(40, 38))  # through free space the door is far


def test_that_cells_along_a_wall_get_the_geodesic_distance_of_the_free_cells_beside_them() -> None:
    g = _box_room(30, 70, 30, 70)
    uav = _xy(50, 50)
    d = geodesic_distance(g, CELL, uav, P)
    trav = traversable_mask(g, CELL, P)
    # inside the traversable set: the path length; beside it (the wall's margin, where the
    # camera may look): the least of a reachable cell's length plus the straight offset
    assert d[50, 50] == 0.0
    assert np.isfinite(d[trav]).all()
    margin = ~trav & (g == FREE)
    assert np.isfinite(d[margin]).all()
    r, c = 50, 30  # beside the left wall, two cells from the first traversable one
    assert not trav[r, c] and not trav[r, 31] and trav[r, 32]
    assert d[r, c] == pytest.approx(d[r, 32] + 2 * CELL, abs=1e-9)
    assert np.isinf(d[10, 10])  # far outside the room


def test_that_retarget_when_point_enters_footprint_or_becomes_invalid() -> None:
    g = _box_room()
    pose = (0.0, 0.0, 0.0)
    cand = candidate_mask(g, CELL, pose[:2], P)
    assert needs_retarget((0.5, 0.1), pose, cand, CELL, P)  # inside footprint
    assert not needs_retarget((1.5, 1.0), pose, cand, CELL, P)  # valid, far
    g2 = g.copy()
    g2[_cell(1.5, 1.0)] = OCC
    cand2 = candidate_mask(g2, CELL, pose[:2], P)
    assert needs_retarget((1.5, 1.0), pose, cand2, CELL, P)  # now occupied
    assert needs_retarget((3.0, 3.0), pose, cand, CELL, P)  # outside the known room
    assert P.retarget_timeout_s == 25.0
    assert not needs_retarget((1.5, 1.0), pose, cand, CELL, P, elapsed_s=20.0)
    assert needs_retarget((1.5, 1.0), pose, cand, CELL, P, elapsed_s=30.0)  # timed out
    assert needs_retarget(None, pose, cand, CELL, P)


def test_that_path_goes_around_a_wall_through_the_gap() -> None:
    g = _box_room()
    g[30:62, 50] = OCC  # wall from the bottom, gap at rows 62…69 (top)
    start, goal = _xy(40, 40), _xy(40, 60)
    assert not line_of_sight(traversable_mask(g, CELL, P), CELL, start, goal)
    path = plan_path(g, CELL, start, goal, P)
    assert path is not None
    np.testing.assert_allclose(path[0], start)
    np.testing.assert_allclose(path[-1], goal)
    trav = traversable_mask(g, CELL, P)
    for a, b in itertools.pairwise(path[1:-1]):
        assert line_of_sight(trav, CELL, a, b)
    # it must pass the wall's end, whose wider clearance leaves the gap's rows 65-67 ...
    assert path[:, 1].max() >= _xy(64, 0)[1]
    # ... and be about as short as the way around: 2·hypot(1.0, 2.5) ≈ 5.4 m
    length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
    assert 5.0 < length < 6.0


def test_that_no_path_into_a_sealed_room() -> None:
    g = _box_room()
    g[30:70, 50] = OCC
    assert plan_path(g, CELL, _xy(40, 40), _xy(40, 60), P) is None


GREY = 160  # neither free nor occupied: a thin jamb's cells brightened by grazing beams


def _path_samples(path: np.ndarray, step_m: float = 0.01) -> np.ndarray:
    out = [path[:1]]
    for a, b in itertools.pairwise(path):
        n = max(int(np.linalg.norm(b - a) / step_m), 1)
        out.append(a + (b - a) * np.linspace(0.0, 1.0, n + 1)[1:, None])
    return np.vstack(out)


def _distance_to_cells(points: np.ndarray, cells: np.ndarray) -> np.ndarray:
    centres = np.array([_xy(int(r), int(c)) for r, c in cells])
    return np.linalg.norm(points[:, None, :] - centres[None, :, :], axis=2).min(axis=1)


def test_that_a_grey_clearance_keeps_the_path_off_a_grey_jamb_end() -> None:
    g = _box_room()
    g[30:56, 50] = GREY  # a jamb from the bottom wall, its end at row 55; 1.4 m gap above
    start, goal = _xy(40, 40), _xy(40, 60)
    grey = np.argwhere(g == GREY)
    plain = plan_path(g, CELL, start, goal, _with(grey_clear_m=0.0))
    soft = plan_path(g, CELL, start, goal, _with(grey_cost=5.0))
    assert P.grey_clear_m == 0.2
    assert plain is not None and soft is not None
    # without a clearance the path hugs the end of the grey line (a cell's side from it) ...
    assert _distance_to_cells(_path_samples(plain[1:-1]), grey).min() < 0.15
    # ... with one it keeps the clearance, the start and goal legs aside
    assert _distance_to_cells(_path_samples(soft[1:-1]), grey).min() >= 0.2 - 1e-9
    # the sight lines to the target keep it too: hidden behind the jamb, it is not steered at
    sp = steer_point(g, CELL, start, goal, soft, _with(r_c=0.3))
    assert sp != pytest.approx(goal)
    assert sp[1] > _xy(55, 0)[1]  # up past the jamb's end


def test_that_a_grey_clearance_stops_steering_straight_past_a_grey_jamb_end() -> None:
    g = _box_room()
    g[30:56, 50] = GREY
    # the straight line crosses the jamb's column 0.15 m above its end cell's centre: no
    # grey cell on it, so without a clearance the UAV is steered straight at the target
    uav, goal = _xy(54, 40), _xy(59, 60)
    path = plan_path(g, CELL, uav, goal, P)
    blind = _with(r_c=0.3, grey_clear_m=0.0)
    assert steer_point(g, CELL, uav, goal, path, blind) == pytest.approx(goal)
    sp = steer_point(g, CELL, uav, goal, path, _with(r_c=0.3))
    assert sp != pytest.approx(goal)
    # it follows the path instead, whose legs keep the clearance
    grey = np.argwhere(g == GREY)
    assert path is not None
    assert _distance_to_cells(_path_samples(path[1:-1]), grey).min() >= 0.2 - 1e-9


def test_that_a_grey_clearance_still_lets_the_path_through_a_narrow_door() -> None:
    g = _box_room()
    g[30:47, 50] = GREY
    g[51:70, 50] = GREY  # a door of rows 47-50 (0.4 m): every cell in it within 0.2 m of grey
    start, goal = _xy(48, 40), _xy(48, 60)
    soft = plan_path(g, CELL, start, goal, _with(grey_cost=5.0))
    assert soft is not None
    crossing = _path_samples(soft)
    at_door = crossing[np.abs(crossing[:, 0] - _xy(0, 50)[0]) < 0.05]
    assert len(at_door) and (at_door[:, 1] > _xy(46, 0)[1]).all()
    assert (at_door[:, 1] < _xy(51, 0)[1]).all()
    # and the way through it is straight: no wiggle round the grey cells at its sides
    length = float(np.linalg.norm(np.diff(soft, axis=0), axis=1).sum())
    assert length < 2.3
    # steered along it from before the door, the UAV heads into the door, not aside
    sp = steer_point(g, CELL, start, goal, soft, _with(r_c=0.3))
    assert sp[0] > start[0] + 0.2
    assert _xy(46, 0)[1] < sp[1] < _xy(51, 0)[1]


def test_that_steer_point_follows_the_path_when_target_is_hidden() -> None:
    g = _box_room()
    g[30:62, 50] = OCC
    uav, goal = _xy(40, 40), _xy(40, 60)
    path = plan_path(g, CELL, uav, goal, P)
    sp = steer_point(g, CELL, uav, goal, path, P)
    assert sp != pytest.approx(goal)
    assert sp[1] > uav[1] + 0.5  # heads up towards the gap
    g_open = _box_room()
    assert steer_point(g_open, CELL, uav, goal, None, P) == pytest.approx(goal)


def test_that_a_waypoint_the_uav_is_already_at_is_passed() -> None:
    # the UAV, pushed just outside the traversable set beside a wall, sees no vertex; the
    # first vertex (the snapped start) is 2 cm away: its bearing would be noise
    g = _box_room()
    g[30:62, 50] = OCC
    trav = traversable_mask(g, CELL, P)
    uav = np.array(_xy(45, 48))  # 0.25 m inflation: cols 48-52 are out
    path = np.array([uav, uav + np.array([0.0, 0.02]), _xy(64, 46), _xy(64, 54), _xy(45, 60)])
    assert not trav[_cell(*uav)]
    wp = next_waypoint(path, trav, CELL, uav)
    np.testing.assert_allclose(wp, path[2])
    # a vertex more than a cell away is kept as it was
    path2 = np.array([uav, uav + np.array([0.0, 0.3]), _xy(64, 46)])
    np.testing.assert_allclose(next_waypoint(path2, trav, CELL, uav), path2[1])


def test_that_a_target_hidden_behind_a_wall_in_the_footprint_is_given_up() -> None:
    from agent.explorer import Explorer

    g = _box_room()
    g[30:70, 55] = OCC  # a wall the footprint reaches across
    ex = Explorer(SIZE, CELL)
    pose = np.array([*_xy(50, 51), 0.0])  # camera centre 0.5 m ahead: col 56, behind it
    hidden = _xy(50, 56)
    assert in_footprint(hidden, pose, ex.p)
    ex.target = hidden
    assert ex._occluded_in_view(pose, g)
    g_open = _box_room()
    assert not ex._occluded_in_view(pose, g_open)
    # in a step, the hidden target is excluded and another chosen
    ex.step(1.0, pose, np.full(4, 2.0), g, np.zeros((0, 2)))
    assert ex._exclude[_cell(*hidden)]
    assert ex.target != hidden


def test_that_wall_ends_are_found_at_the_ends_of_a_wall_and_not_along_it() -> None:
    occ = np.zeros((40, 40), dtype=bool)
    occ[20, 5:30] = True  # a wall of one cell, columns 5..29
    (rows, cols), ahead = wall_ends_and_directions(occ)
    assert sorted(zip(rows.tolist(), cols.tolist(), strict=True)) == [(20, 5), (20, 29)]
    # each pointing away from the wall's body
    np.testing.assert_allclose(ahead[np.argsort(cols)], [[0.0, -1.0], [0.0, 1.0]], atol=1e-12)


def test_that_a_jamb_mapped_short_is_continued_through_grey_cells_up_to_the_door() -> None:
    # a jamb along row 20 from column 5; its true end at column 29, but the map holds its last
    # three cells grey (beams seldom meet a jamb edge-on); beyond, the door maps free
    g = np.full((40, 40), 255, dtype=np.uint8)
    g[20, 5:27] = 0
    g[20, 27:30] = 140
    occ = g <= P.occupied_threshold
    cells, ahead = wall_ends_and_directions(occ)
    assert sorted(zip(*cells, strict=True)) == [(20, 5), (20, 26)]
    ext = extend_wall_ends(g, cells, ahead, free_threshold=P.free_threshold, max_cells=5)
    # continued exactly over the grey cells, not into the free door, not off the other end
    assert sorted(zip(*np.nonzero(ext), strict=True)) == [(20, 27), (20, 28), (20, 29)]
    # planning keeps its clearance from the true end: a free cell 0.1 m past it and 0.1 m to
    # the side is no longer traversable
    trav = traversable_mask(g, 0.1, P)
    assert not trav[21, 29] and not trav[19, 30]
    assert trav[21, 33]  # 0.4 m past the true end: open
    # a wall ending in free space is not continued
    g2 = np.full((40, 40), 255, dtype=np.uint8)
    g2[20, 5:27] = 0
    cells2, ahead2 = wall_ends_and_directions(g2 <= P.occupied_threshold)
    assert not extend_wall_ends(g2, cells2, ahead2, P.free_threshold, 5).any()


def test_that_within_is_the_distance_transform_thresholded() -> None:
    # the inflation is a disk dilation; it must pick exactly the cells the Euclidean
    # distance transform puts within the radius, float edge cases at whole cells included
    ndimage = pytest.importorskip("scipy.ndimage")
    rng = np.random.default_rng(7)
    for k in range(400):
        shape = (int(rng.integers(1, 40)), int(rng.integers(1, 40)))
        mask = rng.random(shape) < rng.choice([0.002, 0.02, 0.1, 0.5])
        if not mask.any():
            continue
        cell = float(rng.choice([0.05, 0.1, 0.2]))
        radius = float(rng.uniform(0.0, 0.5)) if k % 2 else (int(rng.integers(0, 4)) * cell + 1e-9)
        truth = ndimage.distance_transform_edt(~mask) * cell <= radius
        assert np.array_equal(within(mask, radius, cell), truth), (shape, cell, radius)
    one = np.zeros((9, 9), dtype=bool)
    one[4, 4] = True
    assert int(within(one, 0.2 + 1e-9, 0.1).sum()) == 13  # the disk of radius 2 cells


def test_that_planning_on_the_known_window_gives_the_whole_maps_result() -> None:
    g = _box_room(r0=12, r1=40, c0=55, c1=90)  # an off-centre room, the rest unknown
    g[12:34, 72] = OCC  # a wall with a gap at the top
    uav, goal = _xy(20, 60), _xy(20, 85)
    win = known_window(g, CELL, [uav])
    assert win.side < SIZE and win.holds(uav)
    wg = win.crop(g)
    # the same candidate cells, the same path, the same target
    np.testing.assert_array_equal(
        win.crop(candidate_mask(g, CELL, uav, P)), candidate_mask(wg, CELL, win.to_window(uav), P)
    )
    outside = np.ones_like(g, dtype=bool)
    outside[win.r0 : win.r0 + win.side, win.c0 : win.c0 + win.side] = False
    assert not candidate_mask(g, CELL, uav, P)[outside].any()
    full = plan_path(g, CELL, uav, goal, P)
    part = plan_path(wg, CELL, win.to_window(uav), win.to_window(goal), P)
    assert full is not None and part is not None
    np.testing.assert_allclose(win.to_map(part), full, atol=1e-9)
    cov = np.zeros_like(g)
    cov[20:30, 60:70] = 5  # seen at step 5; the rest never
    t_full = choose_target(cov, g, CELL, Vantage(7, uav, uav), P)
    uav_w = win.to_window(uav)
    t_win = choose_target(win.crop(cov), wg, CELL, Vantage(7, uav_w, uav_w), P)
    assert t_full is not None and t_win is not None
    assert win.cell_to_map(t_win) == t_full  # the exact cell centre


def test_that_the_window_holds_every_known_cell_and_round_trips_points() -> None:
    g = np.full((SIZE, SIZE), UNKNOWN, dtype=np.uint8)
    g[70, 10] = FREE
    g[75, 30] = OCC
    win = known_window(g, CELL, [], margin=2)
    assert win.r0 <= 68 and win.r0 + win.side >= 78
    assert win.c0 <= 8 and win.c0 + win.side >= 33
    assert (win.crop(g) != UNKNOWN).sum() == 2
    for rc in ((70, 10), (75, 30)):
        p = np.array(_xy(*rc))
        assert win.cell_to_map(win.to_window(p)) == _xy(*rc)
        np.testing.assert_allclose(win.to_map(win.to_window(p)), p, atol=1e-12)


def test_that_the_explorer_remembers_a_wall_the_map_later_erases() -> None:
    from agent.explorer import Explorer

    g = _box_room()
    g[40:50, 60] = OCC  # a jamb whose end cell (49, 60) grazing beams will erase
    ex = Explorer(SIZE, CELL)
    pose = np.array([*_xy(45, 50), 0.0])
    ex.step(TICK_S, pose, np.full(4, 2.0), g, np.zeros((0, 2)))
    erased = g.copy()
    erased[49, 60] = 255
    for k in range(2, 12):  # past a map snapshot refresh
        ex.step(TICK_S * k, pose, np.full(4, 2.0), erased, np.zeros((0, 2)))
    assert ex._walls_grid is not None
    assert ex._walls_grid[49, 60] == 0 and ex._walls_grid[45, 50] == 255
    ex_off = Explorer(SIZE, CELL, dataclasses.replace(ex.p, wall_guard_m=0.0, wall_release=0))
    ex_off.step(TICK_S, pose, np.full(4, 2.0), g, np.zeros((0, 2)))
    assert ex_off._walls_grid is None


def test_that_a_remembered_jamb_end_greyed_out_of_the_map_is_still_planned_around() -> None:
    from agent.explorer import Explorer

    g = _box_room()
    g[40:50, 60] = OCC  # a jamb; beams grazing its line grey its last 0.5 m out of the map
    ex = Explorer(SIZE, CELL)
    pose = np.array([*_xy(56, 57), 0.0])
    ex.step(TICK_S, pose, np.full(4, 2.0), g, np.zeros((0, 2)))
    greyed = g.copy()
    greyed[45:50, 60] = 190  # above free_threshold: the map now believes them free
    for k in range(2, 12):  # past a map snapshot refresh
        ex.step(TICK_S * k, pose, np.full(4, 2.0), greyed, np.zeros((0, 2)))
    end = np.array(_xy(49, 60))
    p = ex.p

    def clearance(grid: np.ndarray) -> float:
        path = plan_path(grid, CELL, _xy(56, 57), _xy(43, 63), p, simplify=False)
        assert path is not None
        return float(np.hypot(*(path - end).T).min())

    assert clearance(greyed) < 0.15  # planned on the map alone, the path grazes the true end
    assert ex._plan_grid is not None
    assert clearance(ex._plan_grid) >= p.inflate_m - CELL
    # a remembered wall the map has since seen clearly free is planned through again
    cleared = g.copy()
    cleared[45:50, 60] = 249
    for k in range(12, 22):
        ex.step(TICK_S * k, pose, np.full(4, 2.0), cleared, np.zeros((0, 2)))
    assert ex._plan_grid is not None and ex._plan_grid[49, 60] == 249
    off = Explorer(SIZE, CELL, dataclasses.replace(p, wall_release=0))
    for k in range(1, 12):
        off.step(TICK_S * k, pose, np.full(4, 2.0), g if k == 1 else greyed, np.zeros((0, 2)))
    assert off._plan_grid is not None and clearance(off._plan_grid) < 0.15


def _room_with_open_door() -> np.ndarray:
    """The box room with a 1 m door in its east wall (rows 45-54) into unknown map."""
    g = _box_room()
    g[45:55, 70] = FREE
    return g


def _frontier_at_the_door(g: np.ndarray) -> np.ndarray:
    """The frontier of ``g`` seen from the room's centre, checked to lie at its east door
    only (rows 45-54 of column 70)."""
    front = frontier_mask(g, candidate_mask(g, CELL, _xy(50, 50), P), CELL, P)
    rows, cols = np.nonzero(front)
    assert front.any()
    assert cols.min() >= 68 and rows.min() >= 43 and rows.max() <= 56  # at the door only
    return front


def test_that_frontier_cells_are_at_the_door_not_along_walls_or_at_stray_cells() -> None:
    g = _room_with_open_door()
    g[40, 40] = UNKNOWN  # a stray unswept cell inside the room
    g[60, 69] = 140  # a wall cell half erased: one unexplored cell against the wall
    front = _frontier_at_the_door(g)
    assert not front[38:43, 38:43].any() and not front[57:63, 66:70].any()
    closed = _box_room()
    uav = _xy(50, 50)
    assert not frontier_mask(closed, candidate_mask(closed, CELL, uav, P), CELL, P).any()


def test_that_a_fully_seen_room_sends_the_explorer_to_its_door() -> None:
    from agent.explorer import Explorer

    g = _room_with_open_door()
    ex = Explorer(SIZE, CELL)
    ex.coverage[:] = 5  # every cell seen at step 5; now step 60: the paper's score alone
    pose = np.array([*_xy(50, 40), math.pi])  # would pick whatever is near, facing west
    ex.step(60.0, pose, np.full(4, 2.0), g, np.zeros((0, 2)))
    assert ex.target is not None and ex.frontier_targets == 1
    row, col = _cell(*ex.target)
    assert col >= 68 and 43 <= row <= 56
    # once reached (in the footprint), the spot is not a frontier target again
    first = ex.target
    at_door = np.array([first[0] - 0.5, first[1], 0.0])
    for k in range(1, 1 + 5):  # the target is checked with each map snapshot (5 ticks)
        ex.step(60.0 + TICK_S * k, at_door, np.full(4, 2.0), g, np.zeros((0, 2)))
    assert ex._frontier_done[_cell(*first)]
    assert ex.target != first
    # with a never-seen candidate left, the paper's rule chooses as before
    ex2 = Explorer(SIZE, CELL)
    ex2.coverage[:] = 5
    ex2.coverage[35, 35] = 0
    ex2.step(60.0, pose, np.full(4, 2.0), g, np.zeros((0, 2)))
    assert ex2.frontier_targets == 0


def _room_with_a_narrow_door() -> np.ndarray:
    """The box room with a 0.6 m door (rows 46-51) in its east wall, and beyond it a patch of
    free map (columns 71-75) bordering unknown map: a frontier only the door leads to."""
    g = _box_room()
    g[46:52, 70] = FREE
    g[40:58, 71:76] = FREE
    return g


def test_that_a_uav_with_nothing_left_to_explore_squeezes_through_a_narrow_door() -> None:
    from agent.explorer import Explorer

    g = _room_with_a_narrow_door()
    pose = np.array([*_xy(50, 40), math.pi])
    # at the flown clearance the door is closed (its jambs' ends keep 0.3 m): no candidate
    # at the frontier
    room = candidate_mask(g, CELL, pose[:2], P)
    assert not room[:, 74:].any() and not frontier_mask(g, room, CELL, P).any()
    for squeeze, beyond in ((P.squeeze_inflate_m, True), (P.inflate_m, False)):
        ex = Explorer(SIZE, CELL, _with(squeeze_inflate_m=squeeze))
        ex.coverage[:] = 5  # the room seen: nothing in it left to explore
        ex.step(5.0, pose, np.full(4, 2.0), g, np.zeros((0, 2)))
        # not yet a stall (P.squeeze_after_s): a point in the room, by the paper's score
        assert ex.target is not None and _cell(*ex.target)[1] < 70
        assert ex.squeeze_targets == 0
        t = 5.0 + P.retarget_timeout_s + 1.0  # that point given up: the stall is long enough
        for k in range(1, round((t - 5.0) / TICK_S)):
            ex.step(5.0 + TICK_S * k, pose, np.full(4, 2.0), g, np.zeros((0, 2)))
        assert ex.target is not None
        assert (_cell(*ex.target)[1] > 70) is beyond, (squeeze, ex.target)
        assert ex.squeeze_targets == int(beyond) and ex.frontier_targets == int(beyond)
        if beyond:  # planned through the door
            assert ex._path is not None
            cells = np.array([_cell(float(x), float(y)) for x, y in _path_samples(ex._path)])
            in_wall = cells[cells[:, 1] == 70, 0]
            assert len(in_wall) and np.all((in_wall >= 46) & (in_wall <= 51))


def test_that_a_door_wide_enough_gives_no_squeezed_target() -> None:
    from agent.explorer import Explorer

    ex = Explorer(SIZE, CELL)
    ex.coverage[:] = 5
    ex.step(60.0, np.array([*_xy(50, 40), math.pi]), np.full(4, 2.0), _room_with_open_door(),
            np.zeros((0, 2)))  # fmt: skip
    assert ex.frontier_targets == 1 and ex.squeeze_targets == 0


def test_that_a_uav_with_nothing_left_to_explore_tries_again_the_door_it_gave_up_on() -> None:
    # a UAV that does not move (held in place) gives up the frontier at its room's door after
    # retarget_timeout_s, then re-covers the room; stalled for squeeze_after_s, it forgets
    # the door it gave up on and is bound for it again, unless forgetting is off
    from agent.explorer import Explorer

    g = _room_with_open_door()
    pose = np.array([*_xy(50, 40), math.pi])
    for retry in (P.forget_retry_s, 0.0):
        ex = Explorer(SIZE, CELL, _with(forget_retry_s=retry))
        ex.coverage[:] = 5  # the room seen: only the door is left to explore
        bound: list[tuple[float, bool]] = []  # (when, whether for the door) at each change
        for k in range(round(110.0 / TICK_S)):
            t = 5.0 + TICK_S * k
            ex.step(t, pose, np.full(4, 2.0), g, np.zeros((0, 2)))
            door = ex.target is not None and _cell(*ex.target)[1] >= 68
            if not bound or bound[-1][1] != door:
                bound.append((t, door))
        assert bound[0] == (5.0, True) and not bound[1][1]  # the door, then given up
        given_up = bound[1][0]
        assert given_up >= 5.0 + P.retarget_timeout_s
        if retry:
            assert len(bound) >= 3 and bound[2][1]  # the door again, once stalled long enough
            assert bound[2][0] >= given_up + P.squeeze_after_s - TICK_S
            assert ex.forgets >= 1
        else:
            assert len(bound) == 2 and ex.forgets == 0


def _held_in_place(right_of_way: bool) -> tuple[Any, tuple[float, float], float, float]:
    """An explorer bound east along a 0.8 m wide corridor, flying in closed loop (the pose
    follows its setpoints), meets a neighbour hovering in the corridor 1 m ahead, given as
    having the right of way or not, for 15 s. Returns it, its first target, the farthest east
    it came [m] and where it ended (x [m])."""
    from agent.explorer import Explorer

    g = np.full((SIZE, SIZE), UNKNOWN, dtype=np.uint8)
    g[45:55, 15:85] = OCC
    g[46:54, 16:84] = FREE  # rows 46-53: 0.8 m wide
    g[40:60, 16:30] = OCC
    g[41:59, 16:29] = FREE  # a room at the west end, 1.8 m x 1.3 m
    ex = Explorer(SIZE, CELL)
    ex.coverage[:] = 150
    ex.coverage[46:54, 70:84] = 1  # the east end: stalest by far
    pose = np.array([*_xy(50, 30), 0.0])
    other = np.array([[pose[0] + 1.0, pose[1]]])
    first = None
    dt = TICK_S
    east = -math.inf
    for k in range(150):
        t = 160.0 + dt * k
        vx, vy, wz = ex.step(t, pose, np.full(4, 2.0), g, other, other if right_of_way else None)
        if first is None:
            first = ex.target
        c, s = math.cos(pose[2]), math.sin(pose[2])
        pose = pose + dt * np.array([c * vx - s * vy, s * vx + c * vy, wz])
        east = max(east, float(pose[0]))
    assert first is not None and _cell(*first)[1] >= 70
    assert east < float(other[0, 0]) - 0.3  # it never reached the neighbour
    return ex, first, east, float(pose[0])


def test_that_a_uav_held_by_a_neighbour_with_the_right_of_way_gives_way() -> None:
    ex, _first, east, end = _held_in_place(right_of_way=True)
    assert ex.gave_way >= 1
    assert ex.target is not None and _cell(*ex.target)[1] < 40  # now bound west, not east
    assert end < east - 0.15  # and it has backed out of the neighbour's way


def test_that_a_uav_with_the_right_of_way_keeps_its_target_when_held() -> None:
    ex, first, east, end = _held_in_place(right_of_way=False)
    assert ex.gave_way == 0
    assert ex.target == first
    assert end > east - 0.05  # still in the corridor, waiting


def test_that_a_swarms_explorers_take_their_map_snapshots_on_different_ticks() -> None:
    # agents sharing cores: the snapshot and target check (a large part of a tick's work)
    # of agents 0-4 fall on five different ticks of every five, and each on every fifth tick
    from agent.explorer import CANDIDATE_EVERY
    from agent.onboard import AgentParams, Onboard

    g = _room_with_open_door()
    pose = np.array([*_xy(50, 40), math.pi])
    taken: dict[int, list[int]] = {}
    for uav in range(CANDIDATE_EVERY):
        ex = Onboard(uav, 0, AgentParams(map_size=SIZE, cell_m=CELL)).explorer
        ex.coverage[:] = 5
        seen: list[int] = []
        last = None
        for k in range(4 * CANDIDATE_EVERY):
            ex.step(5.0 + TICK_S * k, pose, np.full(4, 2.0), g, np.zeros((0, 2)))
            if ex._plan_grid is not last:
                seen.append(k)
                last = ex._plan_grid
        taken[uav] = seen[1:]  # the first step always takes one
    for uav, ticks in taken.items():
        assert len(ticks) >= 3 and np.all(np.diff(ticks) == CANDIDATE_EVERY), (uav, ticks)
    assert len({ticks[0] % CANDIDATE_EVERY for ticks in taken.values()}) == CANDIDATE_EVERY


def test_that_only_a_new_target_starts_a_scan_turn_at_most_once_per_interval() -> None:
    # an explorer flying east along a 6 m corridor in closed loop for 45 s turns in place at
    # the scan rate at its first target, then only at a later one, scan_interval_s after
    from agent.explorer import Explorer

    g = np.full((SIZE, SIZE), UNKNOWN, dtype=np.uint8)
    g[45:55, 15:85] = OCC
    g[46:54, 16:84] = FREE
    ex = Explorer(SIZE, CELL, dataclasses.replace(P, scan_interval_s=20.0))
    ex.coverage[:] = 150
    ex.coverage[46:54, 78:84] = 1  # the east end: stalest by far
    x0 = _xy(50, 18)[0]
    pose = np.array([x0, _xy(50, 18)[1], 0.0])
    starts: list[float] = []
    turning = False
    for k in range(450):
        vx, vy, wz = ex.step(160.0 + TICK_S * k, pose, np.full(4, 2.0), g, np.zeros((0, 2)))
        now = math.hypot(vx, vy) < 0.1 and wz == P.scan_turn_rate_rad_s
        if now and not turning:
            starts.append(float(pose[0]))
        turning = now
        c, s = math.cos(pose[2]), math.sin(pose[2])
        pose = pose + TICK_S * np.array([c * vx - s * vy, s * vx + c * vy, wz])
    assert pose[0] > _xy(50, 70)[0]  # it got there
    assert starts and starts[0] < _xy(50, 19)[0]  # the turn at the start
    later = starts[1:]
    assert len(later) <= 1 and all(x > x0 + 4.5 for x in later)


def test_that_a_doors_light_grey_fan_is_a_frontier_and_a_walls_grey_fringe_is_not() -> None:
    # the east door opens onto a fan of cells that a few rays crossed (160: not yet believed
    # free); along the north wall a fringe of the same grey lies between the room and the wall
    g = _room_with_open_door()
    g[40:60, 71:80] = 160  # the fan beyond the door
    g[69, 30:70] = 160  # the fringe: one row along the inside of the north wall
    front = _frontier_at_the_door(g)
    assert not front[60:70, 30:66].any()


def _explorer_in_two_room_corridor() -> tuple[Any, np.ndarray]:
    """An explorer in a free 6 m × 0.8 m east-west corridor, everything seen at step 5 but
    its two ends (cols 16-21 and 78-83), never seen."""
    from agent.explorer import Explorer

    g = np.full((SIZE, SIZE), UNKNOWN, dtype=np.uint8)
    g[45:55, 15:85] = OCC
    g[46:54, 16:84] = FREE
    ex = Explorer(SIZE, CELL)
    ex.coverage[:] = 5
    ex.coverage[46:54, 16:22] = 0
    ex.coverage[46:54, 78:84] = 0
    return ex, g


def test_that_a_never_seen_cell_comes_before_a_stale_one_nearby() -> None:
    # at step 200 every seen cell is 195 steps stale, as good as never seen to the paper's
    # score, which then picks the stale cell beside the camera; exploring first picks an end
    ex, g = _explorer_in_two_room_corridor()
    pose = np.array([*_xy(50, 50), 0.0])
    ex.step(200.0, pose, np.full(4, 2.0), g, np.zeros((0, 2)))
    assert ex.target is not None
    assert not 22 <= _cell(*ex.target)[1] < 78
    paper = type(ex)(SIZE, CELL, _with(unseen_first=False))
    paper.coverage[:] = ex.coverage
    paper.step(200.0, pose, np.full(4, 2.0), g, np.zeros((0, 2)))
    assert paper.target is not None and 22 <= _cell(*paper.target)[1] < 78


def test_that_an_explorer_leaves_the_unseen_end_nearer_a_neighbour_to_it() -> None:
    # the UAV is nearer the west end, a placed neighbour sits at the west end: east it goes
    ex, g = _explorer_in_two_room_corridor()
    pose = np.array([*_xy(50, 40), math.pi])
    neighbour = np.array([_xy(50, 20)])
    ex.step(200.0, pose, np.full(4, 2.0), g, neighbour)
    assert ex.target is not None and _cell(*ex.target)[1] >= 78
    alone = type(ex)(SIZE, CELL, _with(share_by_distance=False))
    alone.coverage[:] = ex.coverage
    alone.step(200.0, pose, np.full(4, 2.0), g, neighbour)
    assert alone.target is not None and _cell(*alone.target)[1] < 22


def test_that_marking_a_disc_sets_exactly_the_cells_the_whole_map_would() -> None:
    from agent.explorer import Explorer

    rng = np.random.default_rng(21)
    for size in (1, 7, 100, 131):
        ex = Explorer(size, 0.1)
        half = size * 0.05
        for _ in range(150):
            x, y = rng.uniform(-half - 1.0, half + 1.0, 2)
            if rng.random() < 0.2:  # on a cell centre or edge
                x, y = round(x, 1) + rng.choice([0.0, 0.05]), round(y, 1)
            radius = float(rng.choice([0.0, 0.05, 0.1, 0.3, 0.45, 2.5, 30.0]))
            got = rng.random((size, size)) < 0.1
            want = got.copy()

            ex._mark_within(got, (x, y), radius)
            want |= np.hypot(ex._gx - x, ex._gy - y) <= radius

            assert np.array_equal(got, want), (size, x, y, radius)
