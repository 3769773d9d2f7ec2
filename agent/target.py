"""The next camera point: which reachable free cell to look at next.

Grids are the SLAM map's ``uint8`` ``grid[row, col]`` and the coverage map ``m`` on the same
grid (`agent.coverage`), in the cells of `protocol.geometry.MapFrame`; points are (x, y) [m]
in the agent's map frame; the thresholds those of `agent.params.ExplorationParams`.

Coupling to SLAM: a cell is a *candidate* camera point only when the SLAM map believes it
free and the UAV can reach it through known free space. The UAV's *reachable* set is the
8-connected component of the traversable set (`agent.traversable`) that holds the UAV
(`agent.grid.label`). Candidates are the free cells of the UAV's 4-connected free component
lying within ``inflate_m`` plus one cell of the reachable set, so cells along walls, which
the camera sees from the reachable set, count too. Unknown space is never a candidate: the
swarm moves into what it has mapped, and from there SLAM maps further. Where the mapped
space has all been seen, `frontier_mask` says which candidates border unexplored map (a
door, the end of the beams' reach): the explorer then looks there (see `agent.explorer`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

import agent._grid as _grid
from agent.coverage import in_footprint
from agent.grid import label
from agent.params import ExplorationParams
from agent.path import distance_field
from agent.traversable import (
    XY,
    BoolGrid,
    FloatArray,
    U8Grid,
    box_count,
    grid_key,
    memo_get,
    memo_put,
    snap_to_mask,
    traversable_mask,
    within,
)
from protocol.geometry import MapFrame


def candidate_mask(grid: U8Grid, cell_m: float, uav_xy: XY, p: ExplorationParams) -> BoolGrid:
    """Cells that may be chosen as camera points (see the module docstring).

    The result depends on the UAV only through the component it snaps into (within
    ``p.snap_m``): it is memoised on the map, the thresholds and that component.
    """
    trav = traversable_mask(grid, cell_m, p)
    seed = snap_to_mask(trav, uav_xy, cell_m, p.snap_m)
    if seed is None:
        return np.zeros_like(trav)
    gk = (grid_key(grid), cell_m, p.free_threshold, p.occupied_threshold, p.inflate_m)
    labels8 = memo_get(("label8", *gk))
    if labels8 is None:
        labels8, _ = label(trav, 8)
        memo_put(("label8", *gk), labels8)
    assert isinstance(labels8, np.ndarray)
    comp = int(labels8[seed])
    key = ("cand", *gk, comp)
    hit = memo_get(key)
    if hit is not None:
        assert isinstance(hit, np.ndarray)
        return hit.copy()  # callers may edit the mask in place
    reachable = labels8 == comp
    free = grid >= p.free_threshold
    labels, _ = label(free, 4)
    # the free components holding a reachable cell (label 0 is off the free set)
    holds = np.zeros(int(labels.max()) + 1, dtype=bool)
    holds[labels[reachable]] = True
    holds[0] = False
    near = within(reachable, p.inflate_m + cell_m + 1e-9, cell_m)
    out: BoolGrid = free & holds[labels] & near
    memo_put(key, out.copy())
    return out


def frontier_mask(
    grid: U8Grid, candidates: BoolGrid, cell_m: float, p: ExplorationParams
) -> BoolGrid:
    """Candidate cells where the known free space meets unexplored map: where to look next.

    A cell is *unexplored* when the map holds it neither free nor a wall (its value lies
    strictly between ``p.occupied_threshold`` and ``p.free_threshold``: never crossed by a
    beam, or crossed by too few to be believed free, as in the fan a door lets through or
    where the beams' reach ended) and it lies farther than ``p.frontier_wall_clear_m`` from
    the map's walls (the grey fringe along a wall is not a way on). An unexplored cell is on
    the frontier when it touches a free cell (8-neighbourhood) and at least
    ``p.frontier_min_unexplored`` cells of its 5 × 5 square are unexplored too, so a stray
    unswept cell inside a mapped room is not a frontier; the result is the ``candidates``
    cells 8-adjacent to a frontier cell.
    """
    wall = grid <= p.occupied_threshold
    free = grid >= p.free_threshold
    unexplored = ~wall & ~free
    if wall.any():
        unexplored &= ~within(wall, p.frontier_wall_clear_m, cell_m)
    if not unexplored.any():
        return np.zeros_like(candidates)
    edge = unexplored & (box_count(free, 1) > 0)
    edge &= box_count(unexplored, 2) >= p.frontier_min_unexplored
    out: BoolGrid = candidates & (box_count(edge, 1) > 0)
    return out


def _spill(dist: FloatArray, radius_m: float, cell_m: float) -> FloatArray:
    """``dist`` [m] carried off its finite cells: a cell within ``radius_m`` of finite cells
    gets the value of the nearest one (straight distance; of equally near ones the first by
    row, then column offset) plus the straight offset to it, as a Euclidean feature
    transform would give; finite cells keep theirs, cells farther away stay ``inf``.
    The C kernel ``ns_spill`` walks the disk's offsets, sorted, for the cells that need it
    (its numpy reference is in ``tests/reference_grid.py``)."""
    dr, dc, dd = _disk_offsets(radius_m, cell_m)
    out = np.array(dist, dtype=np.float64, order="C")
    finite = np.isfinite(out)
    if not dd.size or not finite.any():
        return out
    rows, cols = out.shape
    cells = np.flatnonzero(~finite & within(finite, radius_m, cell_m)).astype(np.int32)
    _grid.spill(out.copy(), rows, cols, cells, cells.size, dr, dc, dd, dd.size, out)
    return out


def _disk_offsets(
    radius_m: float, cell_m: float
) -> tuple[NDArray[np.int32], NDArray[np.int32], FloatArray]:
    """`_spill`'s offsets (dr, dc) within ``radius_m`` and their lengths [m], sorted by
    length, then row, then column offset; kept per radius and cell side."""
    key = (radius_m, cell_m)
    hit = _OFFSETS.get(key)
    if hit is None:
        reach = int(radius_m / cell_m)
        offs = sorted(
            (math.hypot(dr, dc) * cell_m, dr, dc)
            for dr in range(-reach, reach + 1)
            for dc in range(-reach, reach + 1)
            if (dr or dc) and math.hypot(dr, dc) * cell_m <= radius_m
        )
        hit = (
            np.array([o[1] for o in offs], dtype=np.int32),
            np.array([o[2] for o in offs], dtype=np.int32),
            np.array([o[0] for o in offs], dtype=np.float64),
        )
        if len(_OFFSETS) >= 16:
            _OFFSETS.clear()
        _OFFSETS[key] = hit
    return hit


_OFFSETS: dict[tuple[float, float], tuple[NDArray[np.int32], NDArray[np.int32], FloatArray]] = {}


def geodesic_distance(grid: U8Grid, cell_m: float, from_xy: XY, p: ExplorationParams) -> FloatArray:
    """Distance [m] through traversable space from ``from_xy`` to every cell.

    Cells outside the traversable set within ``p.inflate_m`` plus one cell of it (the cells
    along walls that may be camera points, see `candidate_mask`) get the distance of their
    nearest reachable cell plus the straight offset to it, so they are no nearer than the
    free space beside them; farther cells, and everything when nothing is reachable: ``inf``.
    """
    trav = traversable_mask(grid, cell_m, p)
    seed = snap_to_mask(trav, from_xy, cell_m, p.snap_m)
    if seed is None:
        return np.full(grid.shape, np.inf)
    return _spill(distance_field(trav, cell_m, seed), p.inflate_m + cell_m + 1e-9, cell_m)


@dataclass(frozen=True)
class Vantage:
    """Where and when a UAV chooses its next camera point (map frame, metres)."""

    #: current coverage time step k (1…255); a cell's age is k − m, never seen: k
    t_step: int
    #: UAV position (seeds reachability and the geodesic distance)
    uav_xy: XY
    #: current camera centre x_c
    camera_xy: XY
    #: previous camera point x'_c,d; ``None``: the camera centre
    prev_target_xy: XY | None = None


def choose_target(
    coverage: U8Grid,
    grid: U8Grid,
    cell_m: float,
    at: Vantage,
    p: ExplorationParams,
    exclude: BoolGrid | None = None,
) -> tuple[float, float] | None:
    """The next desired camera point x_c,d: the stalest, nearest reachable free cell.

    The paper (eq. "argmin", after Ganganath et al. 2016) writes
    x_c,d = argmin_y (t − m_y)(λ + (1 − λ) f(y)) with
    f(y) = exp(−σ1‖y − x_c‖ − σ2‖y − x'_c,d‖). Taken literally, the minimum of the age
    t − m would pick the cell seen most recently. The original dynamic-coverage algorithm
    seeks stale information close by, so this implements the intent: the **argmax** of
    staleness × proximity, over candidate cells only (`candidate_mask`), without the cells
    of ``exclude`` (e.g. given-up targets). With ``p.geodesic`` σ1's distance is measured
    from the UAV through traversable space (`geodesic_distance`: a room behind a wall stays
    "far") instead of straight from the camera centre; with λ = 1 only the age counts, so
    agents sharing maps agree.

    Returns:
        The chosen cell's centre (x, y) [m], or ``None`` when there is no candidate.
        Ties go to the first cell in row-major order (deterministic across agents).
    """
    cand = candidate_mask(grid, cell_m, at.uav_xy, p)
    if exclude is not None:
        cand &= ~exclude
    idx = np.flatnonzero(cand)  # scored on the candidates only, in row-major order
    if not idx.size:
        return None
    frame = MapFrame(grid.shape[0], cell_m)
    age = np.maximum(int(at.t_step) - coverage.ravel()[idx].astype(np.int16), 0)
    score = age.astype(np.float64)
    if p.lam < 1.0:
        score = score * (p.lam + (1.0 - p.lam) * _proximity(grid, frame, at, p, idx))
    # rounded like `snap_to_mask`'s distances: ties are exact, the first cell wins
    i = int(idx[int(np.argmax(np.round(score, 9)))])
    return frame.centre_of(i // frame.size, i % frame.size)


def _proximity(
    grid: U8Grid, frame: MapFrame, at: Vantage, p: ExplorationParams, idx: NDArray[np.intp]
) -> FloatArray:
    """f(y) = exp(−σ1 d1(y) − σ2‖y − x'_c,d‖) on the flat cells ``idx`` (see
    `choose_target`)."""
    xs = frame.centres()
    gx, gy = xs[idx % frame.size], xs[idx // frame.size]
    cam = at.camera_xy
    if p.geodesic:
        d1 = geodesic_distance(grid, frame.cell_m, at.uav_xy, p).ravel()[idx]
        d1 = np.where(np.isfinite(d1), d1, 1e6)
    else:
        d1 = np.hypot(gx - float(cam[0]), gy - float(cam[1]))
    prev = cam if at.prev_target_xy is None else at.prev_target_xy
    d2 = np.hypot(gx - float(prev[0]), gy - float(prev[1]))
    f: FloatArray = np.exp(-p.sigma1 * d1 - p.sigma2 * d2)
    return f


def needs_retarget(
    target_xy: XY | None,
    pose: XY,
    candidates: BoolGrid,
    cell_m: float,
    p: ExplorationParams,
    elapsed_s: float = 0.0,
) -> bool:
    """Whether to choose a new camera point now.

    True when there is no target, when it has entered the camera footprint of ``pose``
    (the paper's rule), when it is no longer among the ``candidates`` (`candidate_mask`:
    the map now believes it occupied or it became unreachable), or when ``elapsed_s`` since
    it was chosen exceeds ``p.retarget_timeout_s``.
    """
    if target_xy is None or elapsed_s > p.retarget_timeout_s:
        return True
    if in_footprint(target_xy, pose, p):
        return True
    frame = MapFrame(candidates.shape[0], cell_m)
    r, c = frame.cell_of(float(target_xy[0]), float(target_xy[1]))
    return not (frame.contains(r, c) and bool(candidates[r, c]))
