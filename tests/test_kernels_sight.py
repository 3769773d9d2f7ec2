"""The sight kernels (``agent/csrc/sight.c``) against their numpy reference, bit for bit: on
random inputs, under property-based generation, and on the inputs a mission gives them."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import agent.avoidance
import agent.coverage
import agent.explorer
import agent.path
import agent.target
import agent.traversable
from agent import coverage, path, traversable
from agent.avoidance import map_obstacle
from agent.params import ExplorationParams
from deploy.local import fly_local
from protocol.geometry import MapFrame
from tests import reference_sight as ref
from world.worldfile import load_world

P = ExplorationParams()  # the values that fly
FREE, OCC = 255, 0


def _random_grid(rng: np.random.Generator, size: int, walls: int) -> np.ndarray:
    """A free map with ``walls`` random wall segments and a few grey cells."""
    g = np.full((size, size), FREE, dtype=np.uint8)
    for _ in range(walls):
        r, c = rng.integers(0, size, 2)
        if rng.random() < 0.5:
            g[r, c : c + rng.integers(1, 15)] = OCC
        else:
            g[r : r + rng.integers(1, 15), c] = OCC
    grey = rng.random((size, size)) < 0.05
    g[grey] = rng.integers(1, 254, int(grey.sum()))  # values on both sides of the threshold
    return g


def _random_poses(rng: np.random.Generator, n: int, half: float) -> np.ndarray:
    poses = np.column_stack(
        [
            rng.uniform(-half - 1.0, half + 1.0, n),
            rng.uniform(-half - 1.0, half + 1.0, n),
            rng.uniform(-math.pi, math.pi, n),
        ]
    )
    # poses exactly on cell edges and axis-aligned headings: the float edge cases
    poses[::5, :2] = np.round(poses[::5, :2], 1)
    poses[::7, 2] = rng.choice([0.0, math.pi / 2, math.pi, -math.pi / 2], len(poses[::7]))
    return poses


def _assert_same_cells(got: tuple[Any, ...], want: tuple[Any, ...]) -> None:
    for a, b in zip(got, want, strict=True):
        assert np.array_equal(a, b)


# --------------------------------------------------------------------------- footprints


def test_that_footprint_cells_are_the_references_on_random_poses() -> None:
    rng = np.random.default_rng(1)
    for i in range(300):
        size = int(rng.integers(1, 80))
        cell = float(rng.choice([0.05, 0.1, 0.2]))
        p = dataclasses.replace(
            P, r_c=float(rng.uniform(0.0, 0.8)), w=float(rng.uniform(0.05, 1.0)),
            l=float(rng.uniform(0.05, 1.2)),
        )  # fmt: skip
        frame = MapFrame(size, cell)
        poses = _random_poses(rng, int(rng.integers(0, 30)), size * cell / 2)
        if i % 10 == 0 and len(poses):  # (an infinite heading: numpy warns, nothing flies so)
            poses[0, 2] = np.nan
            poses[-1, int(rng.integers(0, 2))] = rng.choice([np.nan, np.inf, -np.inf, 1e300])
        got = coverage._footprints_cells(frame, poses, p)
        _assert_same_cells(got, ref.footprints_cells(frame, poses, p))


def test_that_the_occlusion_rays_are_the_references_on_random_maps() -> None:
    rng = np.random.default_rng(2)
    for i in range(200):
        size = int(rng.integers(2, 70))
        cell = float(rng.choice([0.05, 0.1]))
        g = _random_grid(rng, size, int(rng.integers(0, 20)))
        frame = MapFrame(size, cell)
        poses = _random_poses(rng, int(rng.integers(1, 20)), size * cell / 2)
        cells = ref.footprints_cells(frame, poses, P)
        if cells[0].size == 0:
            continue
        if i % 3 == 0:  # owners in any order, not only in runs
            order = rng.permutation(cells[0].size)
            cells = (cells[0][order], cells[1][order], cells[2][order])
        thr = int(rng.choice([P.occupied_threshold, 0, 200]))
        got = coverage._visible_each(g, cell, poses[:, :2], cells, thr)
        assert np.array_equal(got, ref.visible_each(g, cell, poses[:, :2], cells, thr)), i


def test_that_visible_cells_of_any_mask_are_the_references() -> None:
    rng = np.random.default_rng(3)
    for _ in range(150):
        size = int(rng.integers(1, 50))
        g = _random_grid(rng, size, int(rng.integers(0, 12)))
        mask = rng.random((size, size)) < rng.choice([0.01, 0.2, 1.0])
        origin = rng.uniform(-0.6 * size * 0.1, 0.6 * size * 0.1, 2)
        got = coverage.visible_cells(g, 0.1, origin, mask, P.occupied_threshold)
        rows, cols = np.nonzero(mask)
        want = np.zeros_like(mask)
        if rows.size:
            owner = np.zeros(rows.size, dtype=np.intp)
            keep = ref.visible_each(
                g, 0.1, origin[None, :], (rows, cols, owner), P.occupied_threshold
            )
            want[rows[keep], cols[keep]] = True
        assert np.array_equal(got, want)


def test_that_stamping_is_the_references_with_and_without_occlusion() -> None:
    rng = np.random.default_rng(4)
    for _ in range(150):
        size = int(rng.integers(5, 90))
        g = _random_grid(rng, size, int(rng.integers(0, 25)))
        poses = _random_poses(rng, int(rng.integers(0, 64)), size * 0.1 / 2)
        start = rng.integers(0, 50, (size, size)).astype(np.uint8)
        k = int(rng.integers(-3, 300))
        for occlusion in (g, None):
            got, want = start.copy(), start.copy()
            coverage.stamp_poses(got, poses, k, 0.1, P, occlusion)
            ref.stamp_poses(want, poses, k, 0.1, P, occlusion)
            assert np.array_equal(got, want)


def test_that_a_footprint_far_from_any_wall_sees_all_its_cells() -> None:
    # the skipped rays: nothing occupied near the UAV, so the occluded footprint is the
    # whole footprint; one wall cell just beyond it changes nothing, one in it hides cells
    frame = MapFrame(60, 0.1)
    g = np.full((60, 60), FREE, dtype=np.uint8)
    pose = (0.0, 0.0, 0.0)
    whole = coverage.footprint_mask(frame, pose, P)
    assert np.array_equal(coverage.footprint_mask(frame, pose, P, g), whole)
    g[30, 45] = OCC  # 1.5 m ahead: past the footprint's far edge (0.8 m)
    assert np.array_equal(coverage.footprint_mask(frame, pose, P, g), whole)
    g[30, 35] = OCC  # 0.5 m ahead, in the footprint: the cells behind it are hidden
    seen = coverage.footprint_mask(frame, pose, P, g)
    assert seen[30, 35] and not seen[30, 37] and seen.sum() < whole.sum()
    assert np.array_equal(seen, ref_mask(frame, pose, g))


def ref_mask(frame: MapFrame, pose: tuple[float, float, float], g: np.ndarray) -> np.ndarray:
    """The reference's occluded footprint of one pose."""
    poses = np.array([pose])
    rows, cols, owner = ref.footprints_cells(frame, poses, P)
    keep = ref.visible_each(
        g, frame.cell_m, poses[:, :2], (rows, cols, owner), P.occupied_threshold
    )
    out = np.zeros((frame.size, frame.size), dtype=bool)
    out[rows[keep], cols[keep]] = True
    return out


# --------------------------------------------------------------------------- line of sight


def test_that_lines_of_sight_are_the_references_on_random_masks() -> None:
    rng = np.random.default_rng(5)
    for _ in range(400):
        size = int(rng.integers(1, 60))
        cell = float(rng.choice([0.05, 0.1, 0.2]))
        mask = rng.random((size, size)) < rng.choice([0.5, 0.9, 0.99, 1.0])
        half = size * cell / 2
        p0 = rng.uniform(-half * 1.2, half * 1.2, 2)
        pts = rng.uniform(-half * 1.2, half * 1.2, (int(rng.integers(0, 12)), 2))
        if len(pts) and rng.random() < 0.3:
            pts[0] = p0  # a zero-length segment
        got = path.visible_from(mask, cell, p0, pts)
        assert np.array_equal(got, ref.visible_from(mask, cell, p0, pts))


def test_that_a_segment_with_a_non_finite_end_is_refused() -> None:
    mask = np.ones((10, 10), dtype=bool)
    for bad in (np.nan, np.inf):
        with pytest.raises(ValueError):
            path.visible_from(mask, 0.1, (0.0, 0.0), np.array([[bad, 0.0]]))


# --------------------------------------------------------------------------- dilation


def test_that_within_is_the_references_on_random_masks() -> None:
    rng = np.random.default_rng(6)
    for k in range(400):
        shape = (int(rng.integers(0, 45)), int(rng.integers(0, 45)))
        mask = rng.random(shape) < rng.choice([0.0, 0.002, 0.05, 0.3, 0.9])
        cell = float(rng.choice([0.05, 0.1, 0.2]))
        radius = float(rng.uniform(-0.1, 0.6)) if k % 2 else int(rng.integers(0, 5)) * cell + 1e-9
        assert np.array_equal(
            traversable.within(mask, radius, cell), ref.within(mask, radius, cell)
        ), (shape, cell, radius)


def test_that_box_counts_are_the_references_on_random_masks() -> None:
    rng = np.random.default_rng(11)
    for _ in range(400):
        shape = (int(rng.integers(0, 45)), int(rng.integers(0, 45)))
        mask = rng.random(shape) < rng.choice([0.0, 0.05, 0.3, 0.9, 1.0])
        if rng.random() < 0.3 and shape[1] > 2:
            mask = mask[:, ::2]  # not contiguous
        radius = int(rng.integers(0, 6))
        got = traversable.box_count(mask, radius)
        assert got.dtype == np.int32
        assert np.array_equal(got, ref.box_count(mask, radius)), (mask.shape, radius)


# --------------------------------------------------------------------------- plan snapshot


def _both_snapshots(
    grid: np.ndarray, bumps: np.ndarray, walls: np.ndarray | None, p: ExplorationParams
) -> tuple[np.ndarray, np.ndarray, bool]:
    """The kernel's snapshot, the reference's, and whether both left the same walls (each
    on its own copy of ``walls``)."""
    got_walls = None if walls is None else walls.copy()
    want_walls = None if walls is None else walls.copy()
    got = agent.explorer.plan_snapshot(grid, bumps, got_walls, p)
    want = ref.plan_snapshot(grid, bumps, want_walls, p)
    if got_walls is None or want_walls is None:
        return got, want, got_walls is want_walls
    return got, want, np.array_equal(got_walls, want_walls)


def test_that_plan_snapshots_are_the_references_on_random_maps() -> None:
    rng = np.random.default_rng(12)
    variants = [
        P,
        dataclasses.replace(P, wall_release=0),  # walls remembered, never held
        dataclasses.replace(P, wall_guard_m=0.0, wall_release=0),  # no wall memory
        dataclasses.replace(P, wall_memory_threshold=200, wall_release=255),
    ]
    for _ in range(300):
        size = int(rng.integers(1, 50))
        grid = _random_grid(rng, size, int(rng.integers(0, 12)))
        grid[rng.random((size, size)) < 0.2] = rng.integers(0, 256)  # any value
        bumps = rng.random((size, size)) < rng.choice([0.0, 0.05, 0.5])
        walls = None
        if rng.random() < 0.8:
            walls = np.where(rng.random((size, size)) < 0.2, 0, 255).astype(np.uint8)
        p = variants[int(rng.integers(len(variants)))]
        got, want, same_walls = _both_snapshots(grid, bumps, walls, p)
        assert got.dtype == np.uint8 and np.array_equal(got, want) and same_walls


# --------------------------------------------------------------------------- wall ends


def test_that_wall_ends_and_their_continuations_are_the_references() -> None:
    rng = np.random.default_rng(8)
    for _ in range(300):
        size = int(rng.integers(1, 60))
        g = _random_grid(rng, size, int(rng.integers(0, 15)))
        if rng.random() < 0.5:  # rectangular grids too
            g = g[:, : int(rng.integers(1, size + 1))].copy()
        occ = g <= P.occupied_threshold
        radius = int(rng.choice([1, 2, 3, 4]))
        (rows, cols), ahead = traversable.wall_ends_and_directions(occ, radius)
        (r_want, c_want), a_want = ref.wall_ends(occ, radius)
        assert np.array_equal(rows, r_want) and np.array_equal(cols, c_want)
        assert np.array_equal(ahead, a_want)
        cells = int(rng.integers(0, 6))
        got = traversable.extend_wall_ends(g, (rows, cols), ahead, P.free_threshold, cells)
        want = ref.extend_wall_ends(g, (rows, cols), ahead, P.free_threshold, cells)
        assert np.array_equal(got, want)


# --------------------------------------------------------------------------- nearest wall


def test_that_the_nearest_occupied_cell_is_the_references() -> None:
    rng = np.random.default_rng(7)
    for _ in range(400):
        size = int(rng.integers(1, 60))
        g = _random_grid(rng, size, int(rng.integers(0, 10)))
        if rng.random() < 0.3:  # ties: a symmetric pair around a cell centre
            g[:] = FREE
            g[size // 2, [max(size // 2 - 2, 0), min(size // 2 + 2, size - 1)]] = OCC
        half = size * 0.1 / 2
        xy = rng.uniform(-half - 0.5, half + 0.5, 2)
        if rng.random() < 0.3:
            xy = (np.floor(xy / 0.1) + 0.5) * 0.1  # on a cell centre
        radius = float(rng.uniform(0.0, 1.0))
        thr = int(rng.choice([P.occupied_threshold, 40]))
        got = map_obstacle(g, 0.1, xy, radius, thr)
        want = ref.nearest_occupied(g, 0.1, xy, radius, thr)
        assert (got is None) == (want is None)
        if got is not None and want is not None:
            assert np.array_equal(got[0], want[0]) and got[1] == want[1]


# --------------------------------------------------------------------------- properties


@settings(max_examples=150, deadline=None)
@given(
    size=st.integers(1, 40),
    seed=st.integers(0, 2**32 - 1),
    x=st.floats(-3.0, 3.0),
    y=st.floats(-3.0, 3.0),
    theta=st.floats(-4.0, 4.0),
)
def test_that_a_stamp_is_the_references_for_any_pose(
    size: int, seed: int, x: float, y: float, theta: float
) -> None:
    rng = np.random.default_rng(seed)
    g = _random_grid(rng, size, int(rng.integers(0, 6)))
    poses = np.array([[x, y, theta], [-y, x, -theta]])
    got, want = np.zeros((size, size), np.uint8), np.zeros((size, size), np.uint8)
    coverage.stamp_poses(got, poses, 9, 0.1, P, g)
    ref.stamp_poses(want, poses, 9, 0.1, P, g)
    assert np.array_equal(got, want)
    # occlusion only takes cells away: never a cell outside the free footprint
    free = np.zeros_like(got)
    coverage.stamp_poses(free, poses, 9, 0.1, P)
    assert not ((got > 0) & (free == 0)).any()


@settings(max_examples=150, deadline=None)
@given(
    size=st.integers(1, 40),
    x0=st.floats(-2.5, 2.5),
    y0=st.floats(-2.5, 2.5),
    ends=st.lists(st.tuples(st.floats(-2.5, 2.5), st.floats(-2.5, 2.5)), max_size=6),
)
def test_that_sight_through_an_open_map_is_clear_exactly_inside_it(
    size: int, x0: float, y0: float, ends: list[tuple[float, float]]
) -> None:
    mask = np.ones((size, size), dtype=bool)
    pts = np.array(ends, dtype=np.float64).reshape(-1, 2)
    got = path.visible_from(mask, 0.1, (x0, y0), pts)
    assert np.array_equal(got, ref.visible_from(mask, 0.1, (x0, y0), pts))
    half = size * 0.1 / 2
    for (ex, ey), clear in zip(ends, got, strict=True):
        if max(abs(x0), abs(y0), abs(ex), abs(ey)) < half - 1e-9:
            assert clear  # a convex open map: every segment inside it is clear


@settings(max_examples=100, deadline=None)
@given(
    rows=st.integers(0, 30),
    cols=st.integers(0, 30),
    seed=st.integers(0, 2**32 - 1),
    radius=st.floats(0.0, 0.5),
)
def test_that_within_grows_with_the_radius_and_holds_the_mask(
    rows: int, cols: int, seed: int, radius: float
) -> None:
    mask = np.random.default_rng(seed).random((rows, cols)) < 0.05
    small, large = (
        traversable.within(mask, radius, 0.1),
        traversable.within(mask, radius + 0.1, 0.1),
    )
    assert np.array_equal(small, ref.within(mask, radius, 0.1))
    assert not (small & ~large).any() and not (mask & ~small).any()


# --------------------------------------------------------------------------- a mission's inputs


@pytest.fixture(scope="module")
def mission_calls() -> Iterator[dict[str, list[tuple[Any, ...]]]]:
    """The calls of a short in-process mission to each kernel's Python function (the first
    200 of each), copied before the call."""
    calls: dict[str, list[tuple[Any, ...]]] = {
        k: []
        for k in (
            "stamp_poses",
            "visible_from",
            "within",
            "map_obstacle",
            "wall_ends",
            "extend",
            "plan_snapshot",
        )
    }

    def record(name: str, fn: Any) -> Any:
        def wrapped(*args: Any) -> Any:
            if len(calls[name]) < 200:
                calls[name].append(
                    tuple(np.copy(a) if isinstance(a, np.ndarray) else a for a in args)
                )
            return fn(*args)

        return wrapped

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(agent.coverage, "stamp_poses", record("stamp_poses", coverage.stamp_poses))
        mp.setattr(agent.path, "visible_from", record("visible_from", path.visible_from))
        wrapped_within = record("within", traversable.within)
        mp.setattr(agent.traversable, "within", wrapped_within)
        mp.setattr(agent.target, "within", wrapped_within)
        mp.setattr(agent.avoidance, "map_obstacle", record("map_obstacle", map_obstacle))
        ends = record("wall_ends", traversable.wall_ends_and_directions)
        mp.setattr(agent.traversable, "wall_ends_and_directions", ends)
        mp.setattr(
            agent.traversable, "extend_wall_ends", record("extend", traversable.extend_wall_ends)
        )
        mp.setattr(
            agent.explorer, "plan_snapshot", record("plan_snapshot", agent.explorer.plan_snapshot)
        )
        fly_local(load_world("two_rooms"), 3, 0, 40.0)
    yield calls


def test_that_a_missions_stamps_are_the_references(
    mission_calls: dict[str, list[tuple[Any, ...]]],
) -> None:
    calls = mission_calls["stamp_poses"]
    assert len(calls) >= 100 and any(len(c[1]) > 1 for c in calls)
    for m, *rest in calls:
        got, want = m.copy(), m.copy()
        coverage.stamp_poses(got, *rest)
        ref.stamp_poses(want, *rest)
        assert np.array_equal(got, want)


def test_that_a_missions_lines_of_sight_are_the_references(
    mission_calls: dict[str, list[tuple[Any, ...]]],
) -> None:
    calls = mission_calls["visible_from"]
    assert len(calls) >= 100
    for args in calls:
        assert np.array_equal(path.visible_from(*args), ref.visible_from(*args))


def test_that_a_missions_dilations_are_the_references(
    mission_calls: dict[str, list[tuple[Any, ...]]],
) -> None:
    calls = mission_calls["within"]
    assert len(calls) >= 50
    for args in calls:
        assert np.array_equal(traversable.within(*args), ref.within(*args))


def test_that_a_missions_nearest_walls_are_the_references(
    mission_calls: dict[str, list[tuple[Any, ...]]],
) -> None:
    calls = mission_calls["map_obstacle"]
    assert len(calls) >= 100
    found = 0
    for args in calls:
        got, want = map_obstacle(*args), ref.nearest_occupied(*args)
        assert (got is None) == (want is None)
        if got is not None and want is not None:
            found += 1
            assert np.array_equal(got[0], want[0]) and got[1] == want[1]
    assert found > 0


def test_that_a_missions_wall_ends_are_the_references(
    mission_calls: dict[str, list[tuple[Any, ...]]],
) -> None:
    assert len(mission_calls["wall_ends"]) >= 50 and len(mission_calls["extend"]) >= 20
    for args in mission_calls["wall_ends"]:
        (rows, cols), ahead = traversable.wall_ends_and_directions(*args)
        (r_want, c_want), a_want = ref.wall_ends(*args)
        assert np.array_equal(rows, r_want) and np.array_equal(cols, c_want)
        assert np.array_equal(ahead, a_want)
    for args in mission_calls["extend"]:
        assert np.array_equal(traversable.extend_wall_ends(*args), ref.extend_wall_ends(*args))


def test_that_a_missions_plan_snapshots_are_the_references(
    mission_calls: dict[str, list[tuple[Any, ...]]],
) -> None:
    calls = mission_calls["plan_snapshot"]
    assert len(calls) >= 100
    held = 0
    for grid, bumps, walls, p in calls:
        got, want, same_walls = _both_snapshots(grid, bumps, walls, p)
        assert np.array_equal(got, want) and same_walls
        held += int(np.count_nonzero((got < grid) & ~bumps))
    assert held > 0  # some remembered walls were held in the snapshot


# --------------------------------------------------------------------------- the binding


def test_that_a_buffer_of_the_wrong_size_is_refused_not_overrun() -> None:
    from agent import _sight

    small = np.empty(3, dtype=np.int32)
    keep = np.empty(8, dtype=bool)
    centres = np.zeros((1, 4))
    with pytest.raises(ValueError, match="rows"):
        _sight.footprint_cells(centres, 1, 10, 0.1, 0.3, 0.4, 0.5, small, small, small, keep)
    with pytest.raises(ValueError, match="too small"):
        one = np.empty(1, dtype=np.int32)
        _sight.footprint_cells(
            centres, 1, 10, 0.1, 0.3, 0.4, 0.5, one, one, one, np.empty(1, dtype=bool)
        )
    with pytest.raises(ValueError, match="mask"):
        _sight.visible_from(
            np.ones(5, dtype=bool), 10, 0.1, 0.0, 0.0, np.zeros((1, 2)), 1, np.empty(1, bool)
        )
    with pytest.raises(ValueError, match="off the map"):
        bad = np.array([50], dtype=np.int32)
        _sight.visible_each(
            np.zeros((10, 10), np.uint8), 10, 0.1, 127, np.zeros((1, 2)), 1, bad, bad,
            np.zeros(1, np.int32), np.empty(1, bool), 1, np.empty(1),
        )  # fmt: skip
    with pytest.raises(ValueError, match="not finite or too far"):
        one = np.zeros((10, 10), dtype=bool)
        one[5, 5] = True
        coverage.visible_cells(np.zeros((10, 10), np.uint8), 0.1, (1e12, 0.0), one, 127)
    with pytest.raises(ValueError, match="walls"):
        g = np.zeros(100, np.uint8)
        _sight.plan_snapshot(g, g, 100, np.zeros(99, np.uint8), 90, 200, 127, np.empty_like(g))
    with pytest.raises(ValueError, match="window"):
        _sight.nearest_occupied(np.zeros((10, 10), np.uint8), 10, 0.1, 0.0, 0.0, (0, 11, 0, 5), 127)
