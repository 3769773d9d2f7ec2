"""The known part of a map: a square window that holds every cell the map has seen.

A SLAM map starts unknown (127) everywhere except around the UAV, and in a large world most
of it stays unknown for long. Planning (`agent.target`, `agent.path`) only ever uses known
cells: the traversable and candidate sets are free cells, the obstacles occupied ones, and
unknown cells block. So planning on the window that holds every known cell gives the same result as
planning on the whole map, for a fraction of the cost of its distance transforms, labelling
and shortest paths (the cost grows with the cells planned on).

Map and window are both centred grids (`protocol.geometry.MapFrame`), so a point moves
between map and window frames by a constant offset (`to_window`, `to_map`).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from protocol.geometry import MapFrame
from protocol.map_window import SLAM_FILL as UNKNOWN

#: cells around the known part of the map kept in the planning window
WINDOW_MARGIN = 4
G = TypeVar("G", bound=np.generic)


@dataclass(frozen=True)
class Window:
    """Rows ``r0 … r0+side−1`` and columns ``c0 … c0+side−1`` of a ``full``-cell map."""

    r0: int
    c0: int
    side: int
    full: int
    cell_m: float

    @property
    def offset(self) -> tuple[float, float]:
        """Map-frame position [m] of the window frame's origin (x, y)."""
        half = self.side / 2 - self.full / 2
        return ((self.c0 + half) * self.cell_m, (self.r0 + half) * self.cell_m)

    def crop(self, a: NDArray[G]) -> NDArray[G]:
        """The window's part of the map-sized array ``a`` (a contiguous copy)."""
        return np.ascontiguousarray(a[self.r0 : self.r0 + self.side, self.c0 : self.c0 + self.side])

    def to_window(self, xy: Sequence[float] | NDArray[np.float64]) -> NDArray[np.float64]:
        """Points ``(..., 2)`` [m] from the map frame into the window frame."""
        ox, oy = self.offset
        if type(xy) is tuple and len(xy) == 2:  # one point: the same differences in floats
            return np.array([float(xy[0]) - ox, float(xy[1]) - oy])
        return np.asarray(xy, dtype=np.float64) - np.array([ox, oy])

    def to_map(self, xy: Sequence[float] | NDArray[np.float64]) -> NDArray[np.float64]:
        """Points ``(..., 2)`` [m] from the window frame into the map frame."""
        ox, oy = self.offset
        if type(xy) is tuple and len(xy) == 2:
            return np.array([float(xy[0]) + ox, float(xy[1]) + oy])
        return np.asarray(xy, dtype=np.float64) + np.array([ox, oy])

    def cell_to_map(self, xy: Sequence[float] | NDArray[np.float64]) -> tuple[float, float]:
        """The map-frame centre [m] of the cell that holds the window-frame point ``xy``,
        computed from the cell's map index (exactly what the whole map would give)."""
        r, c = MapFrame(self.side, self.cell_m).cell_of(float(xy[0]), float(xy[1]))
        return MapFrame(self.full, self.cell_m).centre_of(r + self.r0, c + self.c0)

    def holds(self, xy: Sequence[float], margin: int = 0) -> bool:
        """Whether the map-frame point ``xy`` [m] lies ``margin`` cells inside the window."""
        r, c = MapFrame(self.full, self.cell_m).cell_of(float(xy[0]), float(xy[1]))
        r, c = r - self.r0, c - self.c0
        return margin <= r < self.side - margin and margin <= c < self.side - margin


def known_window(
    grid: NDArray[np.uint8],
    cell_m: float,
    keep_xy: Iterable[Sequence[float]] = (),
    margin: int = WINDOW_MARGIN,
) -> Window:
    """The smallest square window holding every known cell of ``grid`` and the cells of
    ``keep_xy`` [m] (map frame), widened by ``margin`` cells and clamped to the map."""
    full = grid.shape[0]
    frame = MapFrame(full, cell_m)
    known = grid != UNKNOWN
    rows = np.flatnonzero(known.any(axis=1))
    cols = np.flatnonzero(known.any(axis=0))
    r_lo, r_hi = (int(rows[0]), int(rows[-1])) if rows.size else (full // 2, full // 2)
    c_lo, c_hi = (int(cols[0]), int(cols[-1])) if cols.size else (full // 2, full // 2)
    for xy in keep_xy:
        r, c = frame.cell_of(float(xy[0]), float(xy[1]))
        r_lo, r_hi = min(r_lo, r), max(r_hi, r)
        c_lo, c_hi = min(c_lo, c), max(c_hi, c)
    side = min(full, max(r_hi - r_lo, c_hi - c_lo) + 1 + 2 * margin)
    r0 = min(max(0, (r_lo + r_hi + 1 - side) // 2), full - side)
    c0 = min(max(0, (c_lo + c_hi + 1 - side) // 2), full - side)
    return Window(r0, c0, side, full, cell_m)
