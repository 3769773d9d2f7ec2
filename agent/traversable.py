"""Where the planner lets the UAV fly on a SLAM map: the traversable set and its clearances.

Grids are the SLAM map's ``uint8`` ``grid[row, col]`` (0 occupied, 255 free, 127 unknown) in
the centred cell convention of `protocol.geometry.MapFrame`; points are (x, y) [m] in the
agent's map frame. The thresholds and margins are those of `agent.params.ExplorationParams`.

The UAV flies in the *traversable* set: cells the map believes free (value ≥
``free_threshold``) farther than ``inflate_m`` from any cell it believes occupied (value ≤
``occupied_threshold``). A thin wall seen edge-on (a door jamb) maps badly — four beams
seldom meet its end, so its last decimetres map grey or even free — and gets two extra
margins: a mapped wall is continued through non-free cells beyond its end
(`extend_wall_ends`) and its ends keep ``END_EXTRA_M`` more clearance; and the traversable
cells near a *thin* line of grey cells form a soft clearance (`near_grey`) that paths and
sight lines avoid where they can.

The planners evaluate these masks on one map snapshot several times a tick: the results are
memoised on the map's bytes (`memo_get`, `memo_put`), in each agent's own `Memo`.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from contextlib import contextmanager

import numpy as np
from numpy.typing import NDArray

import agent._sight as _sight
from agent.params import ExplorationParams
from protocol.geometry import MapFrame, axis_centre

BoolGrid = NDArray[np.bool_]
U8Grid = NDArray[np.uint8]
FloatArray = NDArray[np.float64]
XY = Sequence[float] | FloatArray

#: extra inflation [m] around the ends of mapped walls (`wall_ends_and_directions`): the
#: door jambs, where the contacts happened without it
END_EXTRA_M = 0.05

#: cells a mapped wall is continued beyond its end through cells the map does not believe
#: free (`extend_wall_ends`): a jamb's true end, which maps short
END_EXTEND_CELLS = 3

#: a grey cell counts as thin with at most this many grey cells in its 3 × 3 square (itself
#: included): a line one cell wide, or its end
THIN_GREY_MAX = 3


# --------------------------------------------------------------------------- memo


class Memo:
    """Results computed on one agent's map snapshots (the planners evaluate the same masks
    several times a tick), keyed on the map's content; the oldest goes when full."""

    def __init__(self, size: int = 24) -> None:
        self.size = size
        self._kept: dict[tuple[object, ...], object] = {}

    def get(self, key: tuple[object, ...]) -> object | None:
        return self._kept.get(key)

    def put(self, key: tuple[object, ...], value: object) -> None:
        if len(self._kept) >= self.size:
            self._kept.pop(next(iter(self._kept)))
        self._kept[key] = value

    def clear(self) -> None:
        self._kept.clear()


_ACTIVE = [Memo()]


@contextmanager
def memo_scope(memo: Memo) -> Iterator[None]:
    """Memoise in ``memo`` within the block: each agent its own, so that the agents flown
    in one process do not evict each other's snapshot."""
    before = _ACTIVE[0]
    _ACTIVE[0] = memo
    try:
        yield
    finally:
        _ACTIVE[0] = before


def grid_key(grid: NDArray[np.generic]) -> tuple[object, ...]:
    """A key for memoising on a map's content (bytes hash and shape)."""
    return (hash(grid.tobytes()), grid.shape, grid.dtype.str)


def memo_get(key: tuple[object, ...]) -> object | None:
    """A result `memo_put` kept under ``key`` in the memo in use, or ``None``."""
    return _ACTIVE[0].get(key)


def memo_put(key: tuple[object, ...], value: object) -> None:
    """Keep ``value`` in the memo in use (`memo_scope`)."""
    _ACTIVE[0].put(key, value)


# --------------------------------------------------------------------------- traversable


def traversable_mask(grid: U8Grid, cell_m: float, p: ExplorationParams) -> BoolGrid:
    """Cells believed free and farther than ``p.inflate_m`` [m] from any believed-occupied
    cell (centre to centre), with the wall-end margins of the module docstring.

    The result is memoised on the map's bytes and is read-only.
    """
    ft, ot, inflate = p.free_threshold, p.occupied_threshold, p.inflate_m
    key = ("trav", hash(grid.tobytes()), grid.shape, cell_m, ft, ot, inflate)
    hit = memo_get(key)
    if isinstance(hit, np.ndarray):
        return hit
    trav = _traversable(grid, cell_m, ft, ot, inflate)
    trav.setflags(write=False)
    memo_put(key, trav)
    return trav


def _traversable(
    grid: U8Grid, cell_m: float, free_threshold: int, occupied_threshold: int, inflate_m: float
) -> BoolGrid:
    free = grid >= free_threshold
    occ = grid <= occupied_threshold
    if not occ.any():
        return free
    ends, ahead = wall_ends_and_directions(occ)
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
    arithmetic), by dilation with that disk (the kernel ``ns_within``: one shifted OR per
    row run of the disk).
    """
    reach = max(int(radius_m / cell_m) + 1, 0)
    m = np.ascontiguousarray(mask, dtype=bool)
    rows, cols = m.shape
    out: BoolGrid = np.empty((rows, cols), dtype=bool)
    half = _disk_half(radius_m, cell_m, reach)
    _sight.within(m, rows, cols, half, reach, _wide(rows * cols), out)
    return out


def _disk_rows(radius_m: float, cell_m: float, reach: int) -> dict[int, int]:
    """The rows of `within`'s disk: half-width w(dr) = the largest dc with the offset inside."""
    half = {}
    for dr in range(-reach, reach + 1):
        ws = [dc for dc in range(reach + 1) if math.sqrt(dr * dr + dc * dc) * cell_m <= radius_m]
        if ws:
            half[dr] = max(ws)
    return half


def _disk_half(radius_m: float, cell_m: float, reach: int) -> NDArray[np.int32]:
    """`_disk_rows` as the kernel takes it: w(dr) for dr = −reach … reach, −1 for none."""
    key = (radius_m, cell_m, reach)
    half = _DISK_HALF.get(key)
    if half is None:
        rows = _disk_rows(radius_m, cell_m, reach)
        half = np.array([rows.get(dr, -1) for dr in range(-reach, reach + 1)], dtype=np.int32)
        half.setflags(write=False)
        if len(_DISK_HALF) >= 64:
            _DISK_HALF.clear()
        _DISK_HALF[key] = half
    return half


_DISK_HALF: dict[tuple[float, float, int], NDArray[np.int32]] = {}
_WIDE = [np.empty(0, dtype=np.uint8)]


def _wide(n: int) -> NDArray[np.uint8]:
    """`within`'s work buffer of ``n`` bytes, reused (grown to the largest asked for)."""
    if _WIDE[0].size < n:
        _WIDE[0] = np.empty(n, dtype=np.uint8)
    return _WIDE[0][:n]


def pad(mask: BoolGrid, n: int) -> BoolGrid:
    """``np.pad(mask, n)`` (a border of ``n`` False cells), without np.pad's overhead."""
    out: BoolGrid = np.zeros((mask.shape[0] + 2 * n, mask.shape[1] + 2 * n), dtype=mask.dtype)
    out[n : n + mask.shape[0], n : n + mask.shape[1]] = mask
    return out


def box_count(mask: BoolGrid, radius: int) -> NDArray[np.int32]:
    """For every cell, how many ``mask`` cells lie in the (2·radius + 1)² square around it
    (outside the grid counts as not set): one summed-area table, four lookups a cell (the
    kernel ``ns_box_count``)."""
    m = np.ascontiguousarray(mask, dtype=bool)
    rows, cols = m.shape
    table = np.empty((rows + 1) * (cols + 1), dtype=np.int32)
    out: NDArray[np.int32] = np.empty((rows, cols), dtype=np.int32)
    _sight.box_count(m, rows, cols, radius, table, out)
    return out


# --------------------------------------------------------------------------- wall ends


def wall_ends_and_directions(
    occ: BoolGrid, radius: int = 3
) -> tuple[tuple[NDArray[np.intp], NDArray[np.intp]], FloatArray]:
    """The occupied cells at the end of a mapped wall, as ``(rows, cols)`` in row-major
    order, and per end the unit ``(drow, dcol)`` pointing away from the wall's body.

    An end is an occupied cell with at least 3 occupied cells within ``radius`` cells
    (itself included) whose centroid is more than a cell away; the direction runs from that
    centroid through the end (the kernel ``ns_wall_ends``).
    """
    m = np.ascontiguousarray(occ, dtype=bool)
    rows, cols = m.shape
    cap = int(np.count_nonzero(m))
    end_r, end_c = np.empty(cap, dtype=np.int32), np.empty(cap, dtype=np.int32)
    ahead = np.empty((cap, 2))
    n = _sight.wall_ends(m, rows, cols, radius, end_r, end_c, ahead)
    return (end_r[:n].astype(np.intp), end_c[:n].astype(np.intp)), ahead[:n].copy()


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
    edge; cell k ahead is the one nearest ``end + k · ahead`` (the kernel
    ``ns_extend_wall_ends``). ``ends`` and ``ahead`` as `wall_ends_and_directions` gives them.
    """
    g = np.ascontiguousarray(grid, dtype=np.uint8)
    rows, cols = g.shape
    out: BoolGrid = np.zeros((rows, cols), dtype=bool)
    end_r = np.ascontiguousarray(ends[0], dtype=np.int32)
    end_c = np.ascontiguousarray(ends[1], dtype=np.int32)
    a = np.ascontiguousarray(ahead, dtype=np.float64).reshape(-1, 2)
    _sight.extend_wall_ends(
        g, rows, cols, end_r, end_c, a, len(end_r), free_threshold, max_cells, out
    )
    return out


# --------------------------------------------------------------------------- grey lines


def near_grey(grid: U8Grid, trav: BoolGrid, cell_m: float, p: ExplorationParams) -> BoolGrid:
    """Traversable cells within ``p.grey_clear_m`` [m] (centre to centre) of a *thin* grey
    cell: one the map holds neither free nor occupied with at most ``THIN_GREY_MAX`` grey
    cells in its 3 × 3 square.

    That is what a thin wall seen edge-on leaves: no beam meets a door jamb's end head-on,
    and beams grazing its line brighten its cells to grey. A wide grey area (the unknown
    space beyond a frontier) is left out: a clearance from it would narrow every frontier
    and door. Cells outside the grid count as not grey, so a wide grey area cut to one row
    by a window's edge counts as thin there. The band around the thin grey cells is memoised
    on the map (``trav`` is applied afresh: it depends on the inflation).
    """
    clear_m = p.grey_clear_m
    if clear_m <= 0.0:
        return np.zeros_like(trav)
    ft, ot = p.free_threshold, p.occupied_threshold
    key = ("grey", grid_key(grid), cell_m, clear_m, ft, ot, THIN_GREY_MAX)
    band = memo_get(key)
    if not isinstance(band, np.ndarray):
        grey = (grid > ot) & (grid < ft)
        grey &= box_count(grey, 1) <= THIN_GREY_MAX
        band = within(grey, clear_m + 1e-9, cell_m)
        band.setflags(write=False)
        memo_put(key, band)
    out: BoolGrid = trav & band
    return out


# --------------------------------------------------------------------------- snapping


def snap_to_mask(mask: BoolGrid, xy: XY, cell_m: float, snap_m: float) -> tuple[int, int] | None:
    """The (row, col) of the ``mask`` cell nearest ``xy`` [m], if within ``snap_m`` [m]."""
    frame = MapFrame(mask.shape[0], cell_m)
    r, c = frame.cell_of(float(xy[0]), float(xy[1]))
    if frame.contains(r, c) and mask[r, c]:
        return r, c
    rows, cols = np.nonzero(mask)
    if rows.size == 0:
        return None
    px, py = axis_centre(frame, cols), axis_centre(frame, rows)
    # rounded to a nanometre: equidistant cells tie exactly, and the first in row-major order
    # wins whatever the float noise of the query point (the same cell in any window)
    d = np.round(np.hypot(px - float(xy[0]), py - float(xy[1])), 9)
    i = int(np.argmin(d))
    if d[i] > snap_m:
        return None
    return int(rows[i]), int(cols[i])
