"""Sparse obstacle points of an 8-bit map, and the conversions between map cells and points.

A map is a square ``(size, size)`` uint8 grid (0 occupied, 255 free, 127 unknown) indexed
``grid[row, col]`` in a :class:`protocol.geometry.MapFrame`: origin at the map centre, ``x``
along columns and ``y`` along rows, in metres. Point sets are ``(K, 2)`` float arrays [m] in
such a frame.

:func:`extract_points` is the paper's sparse point extraction: walk the map, keep an obstacle
cell when no kept point lies within the spacing. :func:`distance_within` is the windowed
Euclidean distance transform the alignment's score field is built with.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

import agent._align as _kernels
from protocol.geometry import MapFrame, centres_of

FloatArray = NDArray[np.float64]

#: the spacing's factor per retry of `extract_points` when the walk keeps too many points
SPACING_GROWTH = 1.25


def cells_to_points(rows: ArrayLike, cols: ArrayLike, frame: MapFrame) -> FloatArray:
    """Centres [m] of cells ``(rows, cols)`` of ``frame``, as ``(K, 2)`` (x, y)."""
    r = np.asarray(rows, dtype=np.float64).reshape(-1)
    c = np.asarray(cols, dtype=np.float64).reshape(-1)
    x, y = centres_of(frame, r, c)
    out: FloatArray = np.stack([x, y], axis=1)
    return out


def points_to_cells(
    points: ArrayLike, frame: MapFrame
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.bool_]]:
    """Cell ``(rows, cols)`` containing each point [m], and whether it lies inside the map."""
    r, c = frame.cells_of(points)
    size = frame.size
    inside = (r >= 0) & (r < size) & (c >= 0) & (c < size)
    return r, c, inside


def points_to_indices(points: ArrayLike, frame: MapFrame) -> NDArray[np.int64]:
    """Flat cell indices ``row * size + col`` of points inside the map (others dropped)."""
    r, c, inside = points_to_cells(points, frame)
    idx: NDArray[np.int64] = (r * frame.size + c)[inside]
    return idx


def indices_to_points(indices: ArrayLike, frame: MapFrame) -> FloatArray:
    """Centres [m] of flat cell indices ``row * size + col`` (the radio's point encoding)."""
    idx = np.asarray(indices, dtype=np.int64).reshape(-1)
    return cells_to_points(idx // frame.size, idx % frame.size, frame)


def refine_subcell(points: ArrayLike, grid: NDArray[np.uint8], cell_m: float) -> FloatArray:
    """Move each point to the darkness-weighted centroid of the 3 × 3 cells around it.

    tinySLAM draws a wall as a trough a few cells wide, its darkest line anywhere within a
    cell: the centroid of ``255 − value`` over the cells around an extracted obstacle cell
    recovers that sub-cell position, which quantised points would carry into ICP as a bias of
    up to half a cell. Only darker than unknown counts; the C kernel ``ns_refine_subcell``.
    """
    p = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 2))
    g = np.ascontiguousarray(grid, dtype=np.uint8)
    if g.ndim != 2 or g.shape[0] != g.shape[1]:
        raise ValueError(f"grid must be square 2-D, got shape {g.shape}")
    out = np.empty_like(p)
    _kernels.refine_subcell(p, g, g.shape[0], float(cell_m), out)
    return out


def _greedy_cover(
    grid: NDArray[np.uint8], occupied_below: int, radius_cells: float, limit: int
) -> list[int]:
    """Raster-order greedy selection: the first obstacle cell (``grid < occupied_below``) not
    within ``radius_cells`` of a kept one.

    The paper's sequential walk, without testing every cell against every kept point: the C
    kernel ``ns_greedy_cover`` walks the cells once and marks the rows at and after each kept
    cell's disk in a "covered" byte per cell. Returns flat indices ``row * cols + col``, at
    most ``limit``.
    """
    g = np.asarray(grid)
    if g.dtype != np.uint8:  # any other map: its obstacle mask as 0 (obstacle) and 1
        g, occupied_below = (g >= occupied_below).astype(np.uint8), 1
    g = np.ascontiguousarray(g)
    rows, cols = g.shape
    if limit < 1:
        return []
    covered = _COVERED.get(g.size)
    if covered is None:
        if len(_COVERED) >= 8:  # a few map sizes at most: keep the memory bounded
            _COVERED.clear()
        covered = _COVERED[g.size] = np.empty(g.size, dtype=np.uint8)
    kept = np.empty(limit, dtype=np.int32)
    n = _kernels.greedy_cover(
        g, rows, cols, int(occupied_below), _half_widths(radius_cells), limit, covered, kept
    )
    out: list[int] = kept[:n].tolist()
    return out


_COVERED: dict[int, NDArray[np.uint8]] = {}  # per map size: `_greedy_cover`'s work bytes


def _half_widths(radius_cells: float) -> NDArray[np.int32]:
    """Per row offset dr = 0, 1, …: the largest dc with dr² + dc² < radius² (strictly
    within: too close to a kept point), while there is one."""
    half = _HALF_WIDTHS.get(radius_cells)
    if half is None:
        r2 = radius_cells * radius_cells
        k = math.ceil(radius_cells)
        out = [
            max(dc for dc in range(k + 1) if dr * dr + dc * dc < r2)
            for dr in range(k + 1)
            if dr * dr < r2
        ]
        if len(_HALF_WIDTHS) >= 64:
            _HALF_WIDTHS.clear()
        half = _HALF_WIDTHS[radius_cells] = np.asarray(out, dtype=np.int32)
    return half


_HALF_WIDTHS: dict[float, NDArray[np.int32]] = {}  # per radius [cells]: the disk's half-widths


def extract_points(
    grid: NDArray[np.uint8],
    cell_m: float,
    spacing_m: float,
    occupied_below: int,
    max_points: int,
) -> FloatArray:
    """The paper's sparse obstacle points of a map, ``(K, 2)`` [m] in the map frame.

    Walks the map in raster order (rows, then columns) and keeps an obstacle cell
    (``grid < occupied_below``) when no kept point lies within ``spacing_m`` of its centre, so
    every two kept points are at least ``spacing_m`` apart. When that yields more than
    ``max_points`` (the map has grown), the spacing is multiplied by `SPACING_GROWTH` and the
    walk repeated, so the points stay evenly spread over the whole mapped area instead of
    being truncated to its first rows.

    Args:
        grid: ``(size, size)`` uint8 map, square, 0 = occupied.
        cell_m: cell side [m].
        spacing_m: minimum distance between kept points [m].
        occupied_below: cells with a value below this are obstacles.
        max_points: at most this many points are returned.
    """
    g = np.asarray(grid)
    if g.ndim != 2 or g.shape[0] != g.shape[1]:
        raise ValueError(f"grid must be square 2-D, got shape {g.shape}")
    if spacing_m <= 0 or cell_m <= 0 or max_points < 1:
        raise ValueError("spacing_m, cell_m must be > 0, max_points >= 1")
    spacing = float(spacing_m)
    while True:
        kept = _greedy_cover(g, occupied_below, spacing / cell_m, max_points + 1)
        if len(kept) <= max_points:
            break
        spacing *= SPACING_GROWTH
    idx = np.asarray(kept, dtype=np.int64)
    size = g.shape[0]
    return cells_to_points(idx // size, idx % size, MapFrame(size, cell_m))


def count_points(
    grid: NDArray[np.uint8], cell_m: float, spacing_m: float, occupied_below: int, limit: int
) -> int:
    """How many points `extract_points` keeps at ``spacing_m`` before widening it, counted
    up to ``limit`` (the walk stops there)."""
    return len(_greedy_cover(grid, occupied_below, float(spacing_m) / cell_m, limit))


def distance_within(features: NDArray[np.bool_], radius: int) -> FloatArray:
    """Each cell's exact Euclidean distance [cells] to the nearest ``features`` cell, where
    that is at most ``radius``; ``inf`` farther.

    Two separable passes over a ``2·radius + 1`` window on squared distances (the C kernel
    ``ns_distance_within``): along each row the nearest feature column, then down each column
    the best of those rows. Every squared distance is a small integer: exact in any order.
    """
    f = np.ascontiguousarray(features, dtype=np.uint8)
    rows, cols = f.shape
    g = np.empty((rows, cols))
    d = np.empty((rows, cols))
    _kernels.distance_within(f, rows, cols, int(radius), g, d)
    return d
