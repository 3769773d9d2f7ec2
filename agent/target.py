"""The next camera point, and how to get there through known free space.

Grids are the SLAM map's ``uint8`` ``grid[row, col]`` (0 occupied, 255 free, 127 unknown) and
the coverage map ``m`` on the same grid (see `agent.coverage` for the cell ↔ metre
convention). Points are (x, y) [m] in the agent's map frame.

Coupling to SLAM: a cell is a *candidate* camera point only when the SLAM map believes it
free (value ≥ ``free_threshold``) and the UAV can reach it through known free space. The UAV
flies in the *traversable* set: free cells farther than ``inflate_m`` from any cell the map
believes occupied (value ≤ ``occupied_threshold``). Its *reachable* set is the 8-connected
component of the traversable set that holds the UAV (`agent.grid.label`). Candidates are
the free cells of the UAV's 4-connected free component lying within ``inflate_m`` plus one
cell of the reachable set, so cells along walls, which the camera sees from the reachable set,
count too. Unknown space is never a candidate: the swarm moves into what it has mapped, and
from there SLAM maps further. Where the mapped space has all been seen, `frontier_mask`
says which candidates border unexplored map (a door, the end of the beams' reach): the
explorer then looks there (see `agent.explorer`).

Path planning is Dijkstra on the 8-connected traversable grid (`agent.grid.path_lengths`, a
wavefront at a time), followed by line-of-sight string pulling. Line of sight samples a
segment at a quarter-cell spacing against a bool mask. Thin lines of grey cells (a door
jamb seen edge-on, which no beam meets) get a soft clearance: steps near them cost more and
the sight lines of the string pulling and the steering keep out of them (`near_grey`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from agent.grid import descend, label, path_lengths

BoolGrid = NDArray[np.bool_]
U8Grid = NDArray[np.uint8]
FloatArray = NDArray[np.float64]
XY = Sequence[float] | FloatArray


# --------------------------------------------------------------------------- masks


def _cell_of(xy: XY, size: int, cell_m: float) -> tuple[int, int]:
    return (
        math.floor(float(xy[1]) / cell_m + size / 2),
        math.floor(float(xy[0]) / cell_m + size / 2),
    )


def _xy_of(row: int, col: int, size: int, cell_m: float) -> tuple[float, float]:
    return ((col - size / 2 + 0.5) * cell_m, (row - size / 2 + 0.5) * cell_m)


def traversable_mask(
    grid: U8Grid,
    cell_m: float,
    free_threshold: int = 180,
    occupied_threshold: int = 90,
    inflate_m: float = 0.2,
) -> BoolGrid:
    """Cells believed free and farther than ``inflate_m`` [m] from any believed-occupied cell.

    Distances are centre-to-centre (Euclidean distance transform). The result is memoised on
    the map's bytes: callers that plan on one map snapshot pay for the transform once.
    """
    key = (hash(grid.tobytes()), grid.shape, cell_m, free_threshold, occupied_threshold, inflate_m)
    hit = _TRAV_CACHE.get(key)
    if hit is not None:
        return hit
    trav = _traversable(grid, cell_m, free_threshold, occupied_threshold, inflate_m)
    trav.setflags(write=False)
    if len(_TRAV_CACHE) >= 8:
        _TRAV_CACHE.pop(next(iter(_TRAV_CACHE)))
    _TRAV_CACHE[key] = trav
    return trav


_TRAV_CACHE: dict[tuple[object, ...], BoolGrid] = {}
_MEMO: dict[tuple[object, ...], object] = {}
_MEMO_SIZE = 16


def _grid_key(grid: NDArray[np.generic]) -> tuple[object, ...]:
    """A key for memoising on a map's content (bytes hash and shape)."""
    return (hash(grid.tobytes()), grid.shape, grid.dtype.str)


def _memo_get(key: tuple[object, ...]) -> object | None:
    return _MEMO.get(key)


def _memo_put(key: tuple[object, ...], value: object) -> None:
    """Keep the last ``_MEMO_SIZE`` results (planners reuse one map snapshot for a tick)."""
    if len(_MEMO) >= _MEMO_SIZE:
        _MEMO.pop(next(iter(_MEMO)))
    _MEMO[key] = value


def _traversable(
    grid: U8Grid, cell_m: float, free_threshold: int, occupied_threshold: int, inflate_m: float
) -> BoolGrid:
    free = grid >= free_threshold
    occ = grid <= occupied_threshold
    if not occ.any():
        return free
    ends, ahead = _wall_ends_and_directions(occ)
    if END_EXTEND_CELLS > 0 and len(ends[0]):
        occ = occ | extend_wall_ends(grid, ends, ahead, free_threshold, END_EXTEND_CELLS)
    trav: BoolGrid = free & ~within(occ, inflate_m + 1e-9, cell_m)
    if END_EXTRA_M > 0.0 and len(ends[0]):
        end_mask = np.zeros_like(occ)
        end_mask[ends] = True
        trav &= ~within(end_mask, inflate_m + END_EXTRA_M + 1e-9, cell_m)
    return trav


def within(mask: BoolGrid, radius_m: float, cell_m: float) -> BoolGrid:
    """Cells whose centre lies within ``radius_m`` [m] of the centre of a ``mask`` cell.

    The same cells as ``distance_transform_edt(~mask) * cell_m <= radius_m`` (an offset
    (dr, dc) counts when ``sqrt(dr² + dc²) · cell_m <= radius_m``, the transform's own
    arithmetic), by dilation with that disk: one shifted OR per row run of the disk, a few
    microseconds each, instead of a whole transform when only a threshold is wanted.
    """
    reach = max(int(radius_m / cell_m) + 1, 0)
    rows, cols = mask.shape
    pad = _pad(np.asarray(mask, dtype=bool), reach)
    half = _disk_rows(radius_m, cell_m, reach)
    # horizontal dilations by 0 … max half-width, built up one shift at a time
    wide = [pad]
    for w in range(1, max(half.values(), default=0) + 1):
        cur = wide[-1].copy()
        cur[:, w:] |= pad[:, :-w]
        cur[:, :-w] |= pad[:, w:]
        wide.append(cur)
    out: BoolGrid = np.zeros(mask.shape, dtype=bool)
    for dr, w in half.items():
        out |= wide[w][reach - dr : reach - dr + rows, reach : reach + cols]
    return out


def _disk_rows(radius_m: float, cell_m: float, reach: int) -> dict[int, int]:
    """The rows of `within`'s disk: half-width w(dr) = the largest dc with the offset inside."""
    key = (radius_m, cell_m, reach)
    half = _DISK_ROWS.get(key)
    if half is None:
        half = {}
        for dr in range(-reach, reach + 1):
            ws = [
                dc for dc in range(reach + 1) if math.sqrt(dr * dr + dc * dc) * cell_m <= radius_m
            ]
            if ws:
                half[dr] = max(ws)
        if len(_DISK_ROWS) >= 64:
            _DISK_ROWS.clear()
        _DISK_ROWS[key] = half
    return half


_DISK_ROWS: dict[tuple[float, float, int], dict[int, int]] = {}


#: extra inflation [m] around the ends of mapped walls (see `wall_ends`). Measured, paper
#: mission, 20 seeds: no wall contact and coverage >= 95 % in 19 (without it, seeds 0-9:
#: contacts in 3 runs; those diagnosed were all at door jambs); 0.1 and 0.15 m narrow the
#: doors enough to slow the second room (coverage >= 95 % in 5-6 of 10).
END_EXTRA_M = 0.05


#: cells [10 cm] a mapped wall is continued beyond its end through cells the map does not
#: believe free, for planning (see `extend_wall_ends`); 0: off. Measured in-process, paper
#: mission seeds 0-59, off / 3 / 5: wall contacts 8 / 4 / 4 (all at door-jamb ends), every
#: seed >= 95 % (worst 97.6 / 98.1 / 95.8 %), t90 median 121.5 / 119 / 123.5 s, agents above
#: 10 cm ATE 2 / 1 / 1 of 180; four other plans (4 UAVs, 240 s, seeds 0-5), off / 3: mean
#: coverage 88.6 / 87.9 %, wall contacts 6 / 6, UAV contacts 7 / 3.
END_EXTEND_CELLS = 3


def wall_ends(occ: BoolGrid, radius: int = 3) -> BoolGrid:
    """Occupied cells at the end of a mapped wall: the occupied cells within ``radius``
    cells lie mostly to one side (their centroid is more than a cell away).

    Four beams seldom hit a wall's end seen edge-on, such as a door jamb: its last
    decimetres often map free, and the door looks wider than it is. Planning keeps an
    extra ``END_EXTRA_M`` from wall ends.
    """
    (rows, cols), _ = _wall_ends_and_directions(occ, radius)
    out: BoolGrid = np.zeros_like(occ)
    out[rows, cols] = True
    return out


def _wall_ends_and_directions(
    occ: BoolGrid, radius: int = 3
) -> tuple[tuple[NDArray[np.intp], NDArray[np.intp]], FloatArray]:
    """The `wall_ends` cells as ``(rows, cols)`` and, per end, the unit ``(drow, dcol)``
    pointing away from the wall's body (from the centroid of its neighbours, through it)."""
    # only occupied cells can be ends: gather each one's disk of neighbours (K, D) at once
    dr, dc = _disk_offsets(radius)
    rows, cols = np.nonzero(occ)
    padded = _pad(occ, radius)
    win = padded[rows[:, None] + radius + dr, cols[:, None] + radius + dc].astype(np.float64)
    cnt = win.sum(axis=1)
    vec = np.stack([win @ dr, win @ dc], axis=1) / cnt[:, None]  # the centroid; cnt >= 1
    off = np.hypot(vec[:, 0], vec[:, 1])
    end = (cnt >= 3) & (off > 1.0)
    ahead: FloatArray = -vec[end] / off[end, None]
    return (rows[end], cols[end]), ahead


def _disk_offsets(radius: int) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """The ``(drow, dcol)`` offsets of the cells within ``radius`` cells (row-major order)."""
    hit = _DISKS.get(radius)
    if hit is None:
        r = np.arange(-radius, radius + 1)
        dr, dc = np.meshgrid(r, r, indexing="ij")
        disk = dr * dr + dc * dc <= radius * radius
        hit = (dr[disk], dc[disk])
        for a in hit:
            a.setflags(write=False)  # shared by every call
        _DISKS[radius] = hit
    return hit


_DISKS: dict[int, tuple[NDArray[np.intp], NDArray[np.intp]]] = {}


def _pad(mask: BoolGrid, n: int) -> BoolGrid:
    """``np.pad(mask, n)`` (a border of ``n`` False cells), without np.pad's overhead."""
    out: BoolGrid = np.zeros((mask.shape[0] + 2 * n, mask.shape[1] + 2 * n), dtype=mask.dtype)
    out[n : n + mask.shape[0], n : n + mask.shape[1]] = mask
    return out


def extend_wall_ends(
    grid: U8Grid,
    ends: tuple[NDArray[np.intp], NDArray[np.intp]],
    ahead: FloatArray,
    free_threshold: int,
    max_cells: int,
) -> BoolGrid:
    """Cells continuing each wall end straight ahead, up to ``max_cells``, while the map does
    not believe them free (below ``free_threshold``): a wall seen edge-on (a door jamb) maps
    short, its last decimetres grey, and the path through the door otherwise grazes its
    true end. A continuation stops at the first free cell (the door itself) or the map's
    edge. ``ends`` and ``ahead`` as `_wall_ends_and_directions` gives them.
    """
    out: BoolGrid = np.zeros(grid.shape, dtype=bool)
    rows, cols = ends
    going = np.ones(len(rows), dtype=bool)
    for k in range(1, max_cells + 1):
        r = np.rint(rows + k * ahead[:, 0]).astype(np.intp)
        c = np.rint(cols + k * ahead[:, 1]).astype(np.intp)
        inside = (r >= 0) & (r < grid.shape[0]) & (c >= 0) & (c < grid.shape[1])
        going &= inside
        going[going] &= grid[r[going], c[going]] < free_threshold
        if not going.any():
            break
        out[r[going], c[going]] = True
    return out


def snap_to_mask(mask: BoolGrid, xy: XY, cell_m: float, snap_m: float) -> tuple[int, int] | None:
    """The (row, col) of the ``mask`` cell nearest ``xy`` [m], if within ``snap_m`` [m]."""
    size = mask.shape[0]
    r, c = _cell_of(xy, size, cell_m)
    if 0 <= r < size and 0 <= c < size and mask[r, c]:
        return r, c
    rows, cols = np.nonzero(mask)
    if rows.size == 0:
        return None
    px = (cols - size / 2 + 0.5) * cell_m
    py = (rows - size / 2 + 0.5) * cell_m
    # rounded to a nanometre: equidistant cells tie exactly, and the first in row-major order
    # wins whatever the float noise of the query point (the same cell in any window)
    d = np.round(np.hypot(px - float(xy[0]), py - float(xy[1])), 9)
    i = int(np.argmin(d))
    if d[i] > snap_m:
        return None
    return int(rows[i]), int(cols[i])


def reachable_mask(
    grid: U8Grid,
    cell_m: float,
    uav_xy: XY,
    *,
    free_threshold: int = 180,
    occupied_threshold: int = 90,
    inflate_m: float = 0.2,
    snap_m: float = 0.5,
) -> BoolGrid:
    """The 8-connected traversable component holding the UAV (snapped within ``snap_m``)."""
    trav = traversable_mask(grid, cell_m, free_threshold, occupied_threshold, inflate_m)
    seed = snap_to_mask(trav, uav_xy, cell_m, snap_m)
    if seed is None:
        return np.zeros_like(trav)
    labels, _ = label(trav, 8)
    out: BoolGrid = labels == labels[seed]
    return out


def candidate_mask(
    grid: U8Grid,
    cell_m: float,
    uav_xy: XY,
    *,
    free_threshold: int = 180,
    occupied_threshold: int = 90,
    inflate_m: float = 0.2,
    snap_m: float = 0.5,
    reachable: BoolGrid | None = None,
) -> BoolGrid:
    """Cells that may be chosen as camera points (see the module docstring).

    ``reachable`` may pass a precomputed `reachable_mask` to save its cost.
    """
    key: tuple[object, ...] | None = None
    if reachable is None:
        # The result depends on the UAV only through the component it snaps into: memoise
        # on (map, thresholds, that component's seed-independent id).
        trav = traversable_mask(grid, cell_m, free_threshold, occupied_threshold, inflate_m)
        seed = snap_to_mask(trav, uav_xy, cell_m, snap_m)
        if seed is None:
            return np.zeros_like(trav)
        gk = (_grid_key(grid), cell_m, free_threshold, occupied_threshold, inflate_m)
        labels8 = _memo_get(("label8", *gk))
        if labels8 is None:
            labels8, _ = label(trav, 8)
            _memo_put(("label8", *gk), labels8)
        assert isinstance(labels8, np.ndarray)
        comp = int(labels8[seed])
        key = ("cand", *gk, comp)
        hit = _memo_get(key)
        if hit is not None:
            assert isinstance(hit, np.ndarray)
            return hit.copy()  # callers may edit the mask in place
        reachable = labels8 == comp
    if not reachable.any():
        return np.zeros_like(reachable)
    free = grid >= free_threshold
    labels, _ = label(free, 4)
    # the free components holding a reachable cell (label 0 is off the free set)
    holds = np.zeros(int(labels.max()) + 1, dtype=bool)
    holds[labels[reachable]] = True
    holds[0] = False
    near = within(reachable, inflate_m + cell_m + 1e-9, cell_m)
    out: BoolGrid = free & holds[labels] & near
    if key is not None:
        _memo_put(key, out.copy())
    return out


def _box_count(mask: BoolGrid, radius: int) -> NDArray[np.int32]:
    """For every cell, how many ``mask`` cells lie in the (2·radius + 1)² square around it
    (outside the grid counts as not set): one summed-area table, four lookups a cell."""
    n = 2 * radius + 1
    table = np.zeros((mask.shape[0] + n, mask.shape[1] + n), dtype=np.int32)
    table[1:, 1:] = _pad(mask, radius).astype(np.int32).cumsum(0).cumsum(1)
    out: NDArray[np.int32] = table[n:, n:] - table[:-n, n:] - table[n:, :-n] + table[:-n, :-n]
    return out


def frontier_mask(
    grid: U8Grid,
    candidates: BoolGrid,
    *,
    free_threshold: int = 180,
    unexplored_lo: int = 110,
    unexplored_hi: int = 150,
    min_unexplored: int = 8,
) -> BoolGrid:
    """Candidate cells where the known free space meets unexplored map: where to look next.

    A cell is *unexplored* when its value lies in ``unexplored_lo … unexplored_hi`` (127 ± one
    free ray of the map update: the beams have hardly crossed it). An unexplored cell is on
    the frontier when it touches a free cell (8-neighbourhood) and at least
    ``min_unexplored`` cells of its 5 × 5 square are unexplored too, so a stray unswept cell
    inside a mapped room is not a frontier; the result is the ``candidates`` cells
    8-adjacent to a frontier cell. Walls separate a room from the unexplored space behind
    them, so frontiers lie at doors and where the beams' reach ended.
    """
    unexplored = (grid >= unexplored_lo) & (grid <= unexplored_hi)
    if not unexplored.any():
        return np.zeros_like(candidates)
    free = grid >= free_threshold
    edge = unexplored & (_box_count(free, 1) > 0) & (_box_count(unexplored, 2) >= min_unexplored)
    out: BoolGrid = candidates & (_box_count(edge, 1) > 0)
    return out


# --------------------------------------------------------------------------- graph


def distance_field(trav: BoolGrid, cell_m: float, start_rc: tuple[int, int]) -> FloatArray:
    """Shortest 8-connected path length [m] from traversable cell ``start_rc`` to every cell
    (``inf`` where unreachable); see `agent.grid.path_lengths`. Memoised: choose_target and
    plan_path search from the same cell in one tick."""
    key = ("dist", _grid_key(trav), cell_m, int(start_rc[0]), int(start_rc[1]))
    hit = _memo_get(key)
    if isinstance(hit, np.ndarray):
        return hit.copy()
    dist: FloatArray = path_lengths(trav, (int(start_rc[0]), int(start_rc[1]))) * cell_m
    _memo_put(key, dist.copy())
    return dist


def _spill(dist: FloatArray, radius_m: float, cell_m: float) -> FloatArray:
    """``dist`` [m] carried off its finite cells: a cell within ``radius_m`` of finite cells
    gets the value of the nearest one (straight distance; of equally near ones the first by
    row, then column offset) plus the straight offset to it, as a Euclidean feature
    transform would give; finite cells keep theirs, cells farther away stay ``inf``.
    Gathered for the cells that need it only, all offsets of the disk at once."""
    reach = int(radius_m / cell_m)
    offs = sorted(
        (math.hypot(dr, dc) * cell_m, dr, dc)
        for dr in range(-reach, reach + 1)
        for dc in range(-reach, reach + 1)
        if (dr or dc) and math.hypot(dr, dc) * cell_m <= radius_m
    )
    out = dist.copy()
    finite = np.isfinite(dist)
    if not offs or not finite.any():
        return out
    rows, cols = dist.shape
    pad = np.full((rows + 2 * reach, cols + 2 * reach), np.inf)
    pad[reach : reach + rows, reach : reach + cols] = dist
    r, c = np.nonzero(~finite & within(finite, radius_m, cell_m))
    dd, dr, dc = (np.asarray(v) for v in zip(*offs, strict=True))
    via = pad[r[:, None] + reach + dr, c[:, None] + reach + dc]
    k = np.argmax(np.isfinite(via), axis=1)  # the nearest finite cell (offsets sorted)
    out[r, c] = via[np.arange(r.size), k] + dd[k]
    return out


def geodesic_distance(
    grid: U8Grid,
    cell_m: float,
    from_xy: XY,
    *,
    free_threshold: int = 180,
    occupied_threshold: int = 90,
    inflate_m: float = 0.2,
    snap_m: float = 0.5,
) -> FloatArray:
    """Distance [m] through traversable space from ``from_xy`` to every cell.

    Cells outside the traversable set within ``inflate_m`` plus one cell of it (the cells
    along walls that may be camera points, see `candidate_mask`) get the distance of their
    nearest reachable cell plus the straight offset to it; farther cells, and everything
    when nothing is reachable: ``inf``. (The least reachable distance plus offset instead
    made cells along walls nearer: in-process, paper mission seeds 60-119, wall contacts
    4 -> 7 and agents above 10 cm ATE 1 -> 5.)
    """
    trav = traversable_mask(grid, cell_m, free_threshold, occupied_threshold, inflate_m)
    seed = snap_to_mask(trav, from_xy, cell_m, snap_m)
    if seed is None:
        return np.full(grid.shape, np.inf)
    return _spill(distance_field(trav, cell_m, seed), inflate_m + cell_m + 1e-9, cell_m)


# --------------------------------------------------------------------------- target


def choose_target(
    coverage: U8Grid,
    grid: U8Grid,
    cell_m: float,
    t_step: int,
    camera_xy: XY,
    prev_target_xy: XY | None,
    uav_xy: XY,
    lam: float,
    sigma1: float,
    sigma2: float,
    *,
    free_threshold: int = 180,
    occupied_threshold: int = 90,
    inflate_m: float = 0.2,
    snap_m: float = 0.5,
    geodesic: bool = False,
    exclude: BoolGrid | None = None,
) -> tuple[float, float] | None:
    """The next desired camera point x_c,d: the stalest, nearest reachable free cell.

    The paper (eq. "argmin", after Ganganath et al. 2016) writes
    x_c,d = argmin_y (t − m_y)(λ + (1 − λ) f(y)) with
    f(y) = exp(−σ1‖y − x_c‖ − σ2‖y − x'_c,d‖). Taken literally, the minimum of the age
    t − m would pick the cell seen most recently. The original dynamic-coverage algorithm
    seeks stale information close by, so this implements the intent: the **argmax** of
    staleness × proximity, over candidate cells only (`candidate_mask`).

    Args:
        coverage: coverage map m (uint8 time steps, 0 = never seen).
        grid: SLAM map on the same grid.
        cell_m: cell side [m].
        t_step: current coverage time step k (1…255); age = k − m, never-seen age = k.
        camera_xy: current camera centre x_c [m].
        prev_target_xy: previous camera point x'_c,d [m]; ``None``: use ``camera_xy``.
        uav_xy: UAV position [m] (seeds reachability).
        lam: λ ∈ [0, 1]; with λ = 1 only the age counts, so agents sharing maps agree.
        sigma1, sigma2: proximity decays [1/m].
        geodesic: measure σ1's distance from the UAV through traversable space instead of
            the straight distance from the camera centre (keeps a room behind a wall "far").
        exclude: optional bool grid of cells never to choose (e.g. given-up targets).

    Returns:
        The chosen cell's centre (x, y) [m], or ``None`` when there is no candidate.
        Ties go to the first cell in row-major order (deterministic across agents).
    """
    size = grid.shape[0]
    cand = candidate_mask(
        grid,
        cell_m,
        uav_xy,
        free_threshold=free_threshold,
        occupied_threshold=occupied_threshold,
        inflate_m=inflate_m,
        snap_m=snap_m,
    )
    if exclude is not None:
        cand &= ~exclude
    if not cand.any():
        return None
    age = np.maximum(int(t_step) - coverage.astype(np.int16), 0).astype(np.float64)
    if lam >= 1.0:
        score = age
    else:
        xs = (np.arange(size) - size / 2 + 0.5) * cell_m
        gx, gy = xs[None, :], xs[:, None]
        if geodesic:
            d1 = geodesic_distance(
                grid,
                cell_m,
                uav_xy,
                free_threshold=free_threshold,
                occupied_threshold=occupied_threshold,
                inflate_m=inflate_m,
                snap_m=snap_m,
            )
            d1 = np.where(np.isfinite(d1), d1, 1e6)
        else:
            d1 = np.hypot(gx - float(camera_xy[0]), gy - float(camera_xy[1]))
        p = camera_xy if prev_target_xy is None else prev_target_xy
        d2 = np.hypot(gx - float(p[0]), gy - float(p[1]))
        f = np.exp(-sigma1 * d1 - sigma2 * d2)
        score = age * (lam + (1.0 - lam) * f)
    # rounded like `snap_to_mask`'s distances: ties are exact, the first cell wins
    score = np.where(cand, np.round(score, 9), -1.0)
    i = int(np.argmax(score))
    return _xy_of(i // size, i % size, size, cell_m)


def needs_retarget(
    target_xy: XY | None,
    pose: Sequence[float] | FloatArray,
    grid: U8Grid,
    cell_m: float,
    *,
    r_c: float,
    w: float,
    l: float,  # noqa: E741
    free_threshold: int = 180,
    occupied_threshold: int = 90,
    inflate_m: float = 0.2,
    snap_m: float = 0.5,
    elapsed_s: float = 0.0,
    timeout_s: float = math.inf,
    candidates: BoolGrid | None = None,
) -> bool:
    """Whether to choose a new camera point now.

    True when there is no target, when it has entered the camera footprint of ``pose``
    (the paper's rule), when it is no longer a candidate (the map now believes it occupied or
    it became unreachable), or when ``elapsed_s`` since it was chosen exceeds ``timeout_s``.
    ``candidates`` may pass a precomputed `candidate_mask`.
    """
    if target_xy is None or elapsed_s > timeout_s:
        return True
    th = float(pose[2])
    c, s = math.cos(th), math.sin(th)
    dx = float(target_xy[0]) - (float(pose[0]) + r_c * c)
    dy = float(target_xy[1]) - (float(pose[1]) + r_c * s)
    if abs(dx * c + dy * s) <= 0.5 * w and abs(-dx * s + dy * c) <= 0.5 * l:
        return True
    if candidates is None:
        candidates = candidate_mask(
            grid,
            cell_m,
            (float(pose[0]), float(pose[1])),
            free_threshold=free_threshold,
            occupied_threshold=occupied_threshold,
            inflate_m=inflate_m,
            snap_m=snap_m,
        )
    r, cc = _cell_of(target_xy, grid.shape[0], cell_m)
    size = grid.shape[0]
    return not (0 <= r < size and 0 <= cc < size and bool(candidates[r, cc]))


# --------------------------------------------------------------------------- paths


def visible_from(mask: BoolGrid, cell_m: float, p0: XY, points: FloatArray) -> NDArray[np.bool_]:
    """Line of sight from ``p0`` to each of ``points`` ``(N, 2)`` [m] through ``mask``.

    A segment is clear when every sample (quarter-cell spacing) lies in a ``True`` cell,
    except samples in the start or end cell, which never block. Outside the map blocks.
    All segments are sampled at once as an ``(N, samples)`` index array.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if pts.shape[0] == 0:
        return np.zeros(0, dtype=bool)
    size = mask.shape[0]
    x0, y0 = float(p0[0]), float(p0[1])
    dx, dy = pts[:, 0] - x0, pts[:, 1] - y0
    dist = np.hypot(dx, dy)
    n = max(math.ceil(float(dist.max()) / (0.25 * cell_m)), 1) + 1
    f = _fractions(n)
    pc = np.floor((x0 + f * dx[:, None]) / cell_m + size / 2).astype(np.intp)
    pr = np.floor((y0 + f * dy[:, None]) / cell_m + size / 2).astype(np.intp)
    inside = (pc >= 0) & (pc < size) & (pr >= 0) & (pr < size)
    ok = (
        inside
        & mask[np.minimum(np.maximum(pr, 0), size - 1), np.minimum(np.maximum(pc, 0), size - 1)]
    )
    r0, c0 = _cell_of((x0, y0), size, cell_m)
    ends = ((pr == r0) & (pc == c0)) | ((pr == pr[:, -1:]) & (pc == pc[:, -1:]))
    clear: NDArray[np.bool_] = (ok | ends).all(axis=1)
    return clear


_FRACTIONS: dict[int, FloatArray] = {}


def _fractions(n: int) -> FloatArray:
    """``linspace(0, 1, n)`` as a ``(1, n)`` row, kept per ``n`` (the sampling of segments)."""
    f = _FRACTIONS.get(n)
    if f is None:
        if len(_FRACTIONS) >= 512:
            _FRACTIONS.clear()
        f = _FRACTIONS[n] = np.linspace(0.0, 1.0, n)[None, :]
        f.setflags(write=False)
    return f


def line_of_sight(mask: BoolGrid, cell_m: float, p0: XY, p1: XY) -> bool:
    """Whether the segment ``p0 → p1`` [m] stays in ``mask`` (see `visible_from`)."""
    return bool(visible_from(mask, cell_m, p0, np.asarray([p1], dtype=np.float64))[0])


def _string_pull(path: FloatArray, mask: BoolGrid, cell_m: float) -> FloatArray:
    """Keep only the vertices needed so consecutive kept vertices see each other."""
    out = [path[0]]
    i = 0
    n = len(path)
    while i < n - 1:
        vis = visible_from(mask, cell_m, path[i], path[i + 1 :])
        # the farthest visible vertex; the immediate neighbour is always kept as fallback
        j = i + 1 + (int(np.nonzero(vis)[0].max()) if vis.any() else 0)
        out.append(path[j])
        i = j
    return np.asarray(out)


#: a grey cell counts as thin with at most this many grey cells in its 3 × 3 square (itself
#: included): a line one cell wide, or its end
THIN_GREY_MAX = 3


def near_grey(
    grid: U8Grid,
    trav: BoolGrid,
    cell_m: float,
    clear_m: float,
    free_threshold: int = 180,
    occupied_threshold: int = 90,
    thin_max: int = THIN_GREY_MAX,
) -> BoolGrid:
    """Traversable cells within ``clear_m`` [m] (centre to centre) of a *thin* grey cell: one
    the map holds neither free nor occupied with at most ``thin_max`` grey cells in its
    3 × 3 square. That is what a thin wall seen edge-on leaves: no beam meets a door jamb's
    end head-on, and beams grazing its line brighten its cells to grey. A wide grey area
    (the unknown space beyond a frontier) is left out: a clearance from it narrows every
    frontier and door. The band around the thin grey cells is memoised on the map (``trav``
    is applied afresh: it depends on the inflation). Cells outside the grid count as not
    grey, so a wide grey area cut to one row by a window's edge counts as thin there."""
    if clear_m <= 0.0:
        return np.zeros_like(trav)
    key = ("grey", _grid_key(grid), cell_m, clear_m, free_threshold, occupied_threshold, thin_max)
    band = _memo_get(key)
    if not isinstance(band, np.ndarray):
        grey = (grid > occupied_threshold) & (grid < free_threshold)
        grey &= _box_count(grey, 1) <= thin_max
        band = within(grey, clear_m + 1e-9, cell_m)
        band.setflags(write=False)
        _memo_put(key, band)
    out: BoolGrid = trav & band
    return out


def plan_path(
    grid: U8Grid,
    start_xy: XY,
    goal_xy: XY,
    cell_m: float = 0.1,
    *,
    free_threshold: int = 180,
    occupied_threshold: int = 90,
    inflate_m: float = 0.2,
    snap_m: float = 0.5,
    simplify: bool = True,
    grey_clear_m: float = 0.0,
    grey_cost: float = 1.0,
) -> FloatArray | None:
    """Shortest path [m] through traversable space from ``start_xy`` to ``goal_xy``.

    Start and goal are snapped onto the traversable set (within ``snap_m``); the path is
    Dijkstra on the 8-connected grid, then string-pulled by line of sight when ``simplify``.
    With ``grey_clear_m`` > 0, a step into a cell within it of a thin grey cell
    (`near_grey`) costs ``grey_cost`` times its length (when above 1), and the string
    pulling keeps out of those cells: a soft clearance from a jamb the map holds grey (the
    path may still pass through them, as through a door narrower than twice the clearance).
    That search stops once the goal is settled, so it costs about what the plain one does.

    Returns:
        ``(N, 2)`` waypoints, the first ``start_xy`` and the last ``goal_xy``; ``None`` when
        start or goal cannot be snapped or no path joins them.
    """
    trav = traversable_mask(grid, cell_m, free_threshold, occupied_threshold, inflate_m)
    s = snap_to_mask(trav, start_xy, cell_m, snap_m)
    g = snap_to_mask(trav, goal_xy, cell_m, snap_m)
    if s is None or g is None:
        return None
    size_c = trav.shape[1]
    weights: FloatArray | None = None
    sight = trav
    if grey_clear_m > 0.0:
        near = near_grey(grid, trav, cell_m, grey_clear_m, free_threshold, occupied_threshold)
        if near.any():
            sight = trav & ~near
            if grey_cost > 1.0:
                weights = np.where(near, grey_cost, 1.0)
    if weights is None:
        dist = distance_field(trav, cell_m, s)
    else:
        # only the goal's length is wanted: the search ends once it is settled
        rc = (int(s[0]), int(s[1]))
        dist = path_lengths(trav, rc, weights, (int(g[0]), int(g[1]))) * cell_m
    back = descend(trav, dist, g, cell_m, weights)
    if not back:
        return None
    ids = np.asarray([r * size_c + c for r, c in back[::-1]])
    size = trav.shape[0]
    cells = np.stack(
        [(ids % size_c - size / 2 + 0.5) * cell_m, (ids // size_c - size / 2 + 0.5) * cell_m],
        axis=1,
    )
    path = np.vstack([np.asarray(start_xy, dtype=np.float64)[None, :2], cells])
    path = np.vstack([path, np.asarray(goal_xy, dtype=np.float64)[None, :2]])
    if simplify:
        # the legs to the real start and goal may leave the traversable set: pull inside only
        inner = _string_pull(path[1:-1], sight, cell_m)
        path = np.vstack([path[:1], inner, path[-1:]])
    return path


def next_waypoint(path: FloatArray, mask: BoolGrid, cell_m: float, pos_xy: XY) -> FloatArray:
    """The farthest vertex of ``path`` visible from ``pos_xy`` through ``mask``, or the
    second vertex (the snapped start) when none is visible.

    A vertex within a cell of the UAV is reached: the next one is taken instead. The snapped
    start is often a centimetre or two from the UAV, and a bearing to it is noise — steering
    on it turned the UAV back and forth on the spot for a minute (two_rooms with 10 cm walls,
    seed 0, beside a door jamb where no later vertex was visible).
    """
    vis = visible_from(mask, cell_m, pos_xy, path[1:])
    i = 1 + (int(np.nonzero(vis)[0].max()) if vis.any() else 0)
    i = min(i, len(path) - 1)
    px, py = float(pos_xy[0]), float(pos_xy[1])
    while i < len(path) - 1 and math.hypot(path[i, 0] - px, path[i, 1] - py) <= cell_m:
        i += 1
    out: FloatArray = path[i]
    return out


def steer_point(
    grid: U8Grid,
    cell_m: float,
    uav_xy: XY,
    target_xy: XY,
    path: FloatArray | None,
    *,
    r_c: float,
    free_threshold: int = 180,
    occupied_threshold: int = 90,
    inflate_m: float = 0.2,
    grey_clear_m: float = 0.0,
) -> tuple[float, float]:
    """The point to hand the control law as its desired camera point.

    The target itself when it is in line of sight (the body's leg up to where the camera
    would reach the target stays traversable, and the rest is not through a believed wall);
    otherwise the farthest visible vertex W of ``path``, pushed r_c beyond W along the
    body's bearing to W, so that the *body* (not the camera, which runs r_c ahead) passes
    through W and sees the next vertex. Without a path, the target. With ``grey_clear_m``
    > 0 the body's lines of sight keep out of the cells near thin grey ones (`near_grey`),
    as `plan_path`'s string pulling does.
    """
    tx, ty = float(target_xy[0]), float(target_xy[1])
    ux, uy = float(uav_xy[0]), float(uav_xy[1])
    trav = traversable_mask(grid, cell_m, free_threshold, occupied_threshold, inflate_m)
    if grey_clear_m > 0.0:
        near = near_grey(grid, trav, cell_m, grey_clear_m, free_threshold, occupied_threshold)
        if near.any():
            trav = trav & ~near
    d = math.hypot(tx - ux, ty - uy)
    stop = max(d - r_c, 0.0)
    sx, sy = (ux + (tx - ux) * stop / d, uy + (ty - uy) * stop / d) if d > 0 else (ux, uy)
    clear = grid > occupied_threshold
    if line_of_sight(trav, cell_m, (ux, uy), (sx, sy)) and line_of_sight(
        clear, cell_m, (ux, uy), (tx, ty)
    ):
        return tx, ty
    if path is None or len(path) < 2:
        return tx, ty
    wp = next_waypoint(path, trav, cell_m, (ux, uy))
    gx, gy = float(path[-1, 0]), float(path[-1, 1])
    # np.allclose(wp, path[-1]) (its tolerances), without its overhead on a hot path
    if abs(float(wp[0]) - gx) <= 1e-8 + 1e-5 * abs(gx) and abs(
        float(wp[1]) - gy
    ) <= 1e-8 + 1e-5 * abs(gy):
        return tx, ty
    bx, by = float(wp[0]) - ux, float(wp[1]) - uy
    b = math.hypot(bx, by)
    if b < 1e-9:
        return float(wp[0]), float(wp[1])
    return float(wp[0]) + r_c * bx / b, float(wp[1]) + r_c * by / b
