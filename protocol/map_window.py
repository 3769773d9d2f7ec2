"""Telemetry's maps on the wire: cut to the part that holds anything.

Most of an agent's maps is as a new map has it: unknown in the SLAM map (`SLAM_FILL`), never
seen in the coverage map (`COVERAGE_FILL`); a 400-cell map of a warehouse is 160 kB a map, most
of it untouched for much of a mission. `crop` cuts both maps of a telemetry to the smallest
rectangle that holds every cell of either that differs from its fill, and says where it lies
(``Telemetry.map_window``: first row, first column, rows, columns); `full_maps` puts them back
into whole maps. Every cell outside the rectangle is its map's fill, so the whole maps come
back byte for byte, from any one message alone.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import NDArray

from protocol.messages import Telemetry

U8Grid = NDArray[np.uint8]

SLAM_FILL = 127  # a new SLAM map's cells: unknown
COVERAGE_FILL = 0  # a new coverage map's cells: never seen
FILLS = (SLAM_FILL, COVERAGE_FILL)  # in the order of `parts` and `full_maps`


def crop(tel: Telemetry) -> Telemetry:
    """``tel`` with its whole maps (both ``map_size``² bytes, or one of them and the other
    None) cut to the window that holds all their cells other than the fills; ``tel`` as it
    is when it has no maps, has them cut already or of another size."""
    n = tel.map_size
    if tel.map_window is not None or n <= 0:
        return tel
    grids = parts(tel)
    sent = (tel.slam_map, tel.coverage_map)
    if all(g is None for g in grids) or any(
        g is None and m is not None for g, m in zip(grids, sent, strict=True)
    ):
        return tel  # no maps, or one that is not a whole map
    used_rows = np.zeros(n, dtype=bool)
    used_cols = np.zeros(n, dtype=bool)
    for g, fill in zip(grids, FILLS, strict=True):
        if g is not None:
            held = g != fill
            used_rows |= held.any(axis=1)
            used_cols |= held.any(axis=0)
    rows, cols = np.flatnonzero(used_rows), np.flatnonzero(used_cols)
    r0, c0 = (int(rows[0]), int(cols[0])) if rows.size else (0, 0)
    h, w = (int(rows[-1]) + 1 - r0, int(cols[-1]) + 1 - c0) if rows.size else (0, 0)
    cut = [None if g is None else g[r0 : r0 + h, c0 : c0 + w].tobytes() for g in grids]
    return dataclasses.replace(tel, slam_map=cut[0], coverage_map=cut[1], map_window=(r0, c0, h, w))


def parts(tel: Telemetry) -> tuple[U8Grid | None, U8Grid | None]:
    """The SLAM and coverage maps of ``tel`` as its bytes hold them: (rows, columns) of its
    ``map_window`` (its first row and column say where they lie), or whole without one;
    each None when absent, or when its bytes do not fill the window or the map."""
    n = tel.map_size
    r0, c0, h, w = tel.map_window if tel.map_window is not None else (0, 0, n, n)
    if n <= 0 or r0 + h > n or c0 + w > n:
        return None, None
    return _grid(tel.slam_map, h, w), _grid(tel.coverage_map, h, w)


def full_maps(tel: Telemetry) -> tuple[U8Grid | None, U8Grid | None]:
    """The whole ``map_size`` × ``map_size`` SLAM and coverage maps of ``tel`` (each None when
    absent, or when its bytes do not fill the map or its window); read-only."""
    got = parts(tel)
    if tel.map_window is None:
        return got
    n, (r0, c0, h, w) = tel.map_size, tel.map_window
    out: list[U8Grid | None] = []
    for part, fill in zip(got, FILLS, strict=True):
        if part is None:
            out.append(None)
            continue
        grid = np.full((n, n), fill, dtype=np.uint8)
        grid[r0 : r0 + h, c0 : c0 + w] = part
        grid.flags.writeable = False  # like a whole map's view of its message's bytes
        out.append(grid)
    return out[0], out[1]


def _grid(m: bytes | None, h: int, w: int) -> U8Grid | None:
    if m is None or len(m) != h * w:
        return None
    return np.frombuffer(m, dtype=np.uint8).reshape(h, w)
