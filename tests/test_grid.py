"""The planner's grid algorithms: components and shortest path lengths (`agent.grid`)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from agent.grid import STEPS, descend, label, path_lengths


def _random_masks(seed: int, count: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        shape = (int(rng.integers(1, 45)), int(rng.integers(1, 45)))
        out.append(rng.random(shape) < rng.choice([0.05, 0.3, 0.55, 0.7, 0.95]))
    return out


def test_that_labelling_numbers_components_exactly_as_scipy_does() -> None:
    ndimage = pytest.importorskip("scipy.ndimage")
    for mask in _random_masks(1, 300):
        for conn, structure in ((4, ndimage.generate_binary_structure(2, 1)), (8, np.ones((3, 3)))):
            want, n_want = ndimage.label(mask, structure=structure)
            got, n_got = label(mask, conn)
            assert n_got == n_want
            assert np.array_equal(got, want), (mask.shape, conn)


def test_that_cells_touching_at_a_corner_join_only_with_eight_connectivity() -> None:
    mask = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 0], [1, 1, 1]], dtype=bool)
    four, n4 = label(mask, 4)
    eight, n8 = label(mask, 8)
    assert n4 == 3 and four[0, 0] != four[1, 1]
    assert n8 == 2 and eight[0, 0] == eight[1, 1] != eight[3, 0]
    assert (four[3] == 3).all() and (eight[3] == 2).all()
    assert label(np.zeros((3, 3), dtype=bool), 8)[1] == 0
    with pytest.raises(ValueError, match="connectivity"):
        label(mask, 6)


def test_that_path_lengths_in_an_open_grid_are_the_octile_distances() -> None:
    lengths = path_lengths(np.ones((30, 20), dtype=bool), (7, 12))
    r, c = np.mgrid[0:30, 0:20]
    a, b = np.abs(r - 7), np.abs(c - 12)
    octile = np.maximum(a, b) + (math.sqrt(2) - 1) * np.minimum(a, b)
    assert np.allclose(lengths, octile, atol=1e-9)


def test_that_a_path_never_squeezes_between_cells_touching_at_a_corner() -> None:
    mask = np.array([[1, 1, 0], [1, 0, 1], [0, 1, 1]], dtype=bool)
    lengths = path_lengths(mask, (0, 0))
    assert lengths[0, 1] == 1.0 and lengths[1, 0] == 1.0
    assert np.isinf(lengths[1, 2]) and np.isinf(lengths[2, 2]) and np.isinf(lengths[2, 1])
    # off the mask, the start reaches nothing
    assert np.isinf(path_lengths(mask, (1, 1))).all()


def _dijkstra_reference(
    mask: np.ndarray, start: tuple[int, int], weights: np.ndarray | None = None
) -> np.ndarray:
    """SciPy's Dijkstra on the same graph: 8 neighbours, a diagonal needs both cut cells; a
    step costs its length times ``weights`` of the cell it enters (1 without)."""
    sparse = pytest.importorskip("scipy.sparse")
    csgraph = pytest.importorskip("scipy.sparse.csgraph")
    rows, cols = mask.shape
    ids = np.arange(mask.size).reshape(mask.shape)
    src, dst, wts = [], [], []
    for r in range(rows):
        for c in range(cols):
            for dr, dc in STEPS:
                pr, pc = r + dr, c + dc
                if not (0 <= pr < rows and 0 <= pc < cols and mask[r, c] and mask[pr, pc]):
                    continue
                if dr and dc and not (mask[r + dr, c] and mask[r, c + dc]):
                    continue
                src.append(ids[r, c])
                dst.append(ids[pr, pc])
                enter = 1.0 if weights is None else float(weights[pr, pc])
                wts.append(math.hypot(dr, dc) * enter)
    g = sparse.csr_matrix((wts, (src, dst)), shape=(mask.size, mask.size))
    out: np.ndarray = csgraph.dijkstra(g, indices=int(ids[start])).reshape(mask.shape)
    return out


def test_that_path_lengths_are_dijkstras_on_random_masks() -> None:
    rng = np.random.default_rng(3)
    for mask in _random_masks(2, 120):
        cells = np.argwhere(mask)
        if not len(cells):
            continue
        start = tuple(int(v) for v in cells[rng.integers(len(cells))])
        want = _dijkstra_reference(mask, start)
        got = path_lengths(mask, start)
        assert np.array_equal(np.isfinite(got), np.isfinite(want))
        fin = np.isfinite(want)
        assert np.abs(got[fin] - want[fin]).max() < 1e-9


def test_that_weighted_path_lengths_are_dijkstras_with_the_entered_cells_cost() -> None:
    rng = np.random.default_rng(6)
    checked = 0
    for mask in _random_masks(7, 80):
        cells = np.argwhere(mask)
        if not len(cells):
            continue
        start = tuple(int(v) for v in cells[rng.integers(len(cells))])
        # bands of costly cells (as near grey ones) among cells of cost 1
        weights = np.where(rng.random(mask.shape) < 0.3, rng.uniform(1.0, 8.0, mask.shape), 1.0)
        want = _dijkstra_reference(mask, start, weights)
        got = path_lengths(mask, start, weights)
        assert np.array_equal(np.isfinite(got), np.isfinite(want))
        fin = np.isfinite(want)
        assert np.abs(got[fin] - want[fin]).max() < 1e-9
        checked += int(fin.sum()) > 1
    assert checked > 40
    with pytest.raises(ValueError, match="at least 1"):
        path_lengths(np.ones((3, 3), dtype=bool), (0, 0), np.full((3, 3), 0.5))


def test_that_a_search_stopped_at_a_goal_gives_its_path_and_every_shorter_length() -> None:
    rng = np.random.default_rng(8)
    checked = stopped = 0
    for mask in _random_masks(9, 120):
        cells = np.argwhere(mask)
        if len(cells) < 2:
            continue
        start = tuple(int(v) for v in cells[0])
        weights = np.where(rng.random(mask.shape) < 0.3, 2.0, 1.0)
        full = path_lengths(mask, start, weights)
        reached = np.argwhere(np.isfinite(full))
        goal = tuple(int(v) for v in reached[rng.integers(len(reached))])
        part = path_lengths(mask, start, weights, stop_at=goal)
        shorter = full <= full[goal]
        assert np.array_equal(part[shorter], full[shorter])
        assert (part[~shorter] >= full[~shorter]).all()  # upper bounds, or not reached
        assert descend(mask, part, goal, 1.0, weights) == descend(mask, full, goal, 1.0, weights)
        checked += 1
        stopped += bool((part != full).any())  # it ended before the farthest cells
    assert checked > 60
    assert stopped > checked // 2


def test_that_a_costly_band_is_walked_round_when_the_detour_is_cheaper() -> None:
    mask = np.ones((9, 9), dtype=bool)
    weights = np.ones((9, 9))
    weights[4, :8] = 30.0  # a costly row with a cheap gap at its end (column 8)
    lengths = path_lengths(mask, (0, 0), weights)
    path = descend(mask, lengths, (8, 0), 1.0, weights)
    assert path[0] == (8, 0) and path[-1] == (0, 0)
    assert (4, 8) in path  # through the gap, not across the band
    # the descent adds up to the weighted length: each step's length times its cell's cost
    total = sum(
        math.hypot(r0 - r1, c0 - c1) * weights[r0, c0]
        for (r0, c0), (r1, c1) in itertools.pairwise(path)
    )
    assert total == pytest.approx(lengths[8, 0], abs=1e-9)
    assert lengths[8, 0] < 8.0 + 29.0  # cheaper than straight across (7 steps + one at 30)


def test_that_descend_walks_a_shortest_path_of_legal_steps_back_to_the_start() -> None:
    rng = np.random.default_rng(4)
    walked = 0
    for mask in _random_masks(5, 150):
        cells = np.argwhere(mask)
        if len(cells) < 2:
            continue
        start = tuple(int(v) for v in cells[0])
        cell_m = 0.1
        lengths = path_lengths(mask, start) * cell_m
        reached = np.argwhere(np.isfinite(lengths))
        goal = tuple(int(v) for v in reached[rng.integers(len(reached))])
        path = descend(mask, lengths, goal, cell_m)
        assert path[0] == goal and path[-1] == start
        total = 0.0
        for (r0, c0), (r1, c1) in itertools.pairwise(path):
            dr, dc = r0 - r1, c0 - c1
            assert (dr, dc) in STEPS and mask[r1, c1]
            if dr and dc:
                assert mask[r1 + dr, c1] and mask[r1, c1 + dc]
            total += math.hypot(dr, dc) * cell_m
        assert total == pytest.approx(lengths[goal], abs=1e-9)
        walked += len(path) > 1
    assert walked > 50
    assert descend(np.zeros((3, 3), dtype=bool), np.full((3, 3), np.inf), (1, 1)) == []
