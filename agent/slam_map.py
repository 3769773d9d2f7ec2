"""The SLAM's 8-bit occupancy map and its update: tinySLAM's eq. (1) along Bresenham rays.

The map is ``uint8``: 0 occupied, 255 free, 127 unknown (the paper's representation), on the
centred grid of :class:`protocol.geometry.MapFrame`: cell ``grid[iy, ix]`` covers
``x in [(ix - W/2) c, (ix + 1 - W/2) c)`` and likewise for y, ``c = cell_m``, metres in the
map frame.

:func:`update_map` applies the paper's eq. (1) ``n <- ((255 - a) n + a y) // 255`` in integer
arithmetic along integer-DDA (Bresenham) rays, in the C kernel ``ns_update_map``
(``agent/csrc/slam.c``; its numpy reference is in ``tests/reference_slam.py``). ``y`` follows
tinySLAM's hole function: free (255) up to ``hole/2`` before the hit, then a V-shaped trough
reaching 0 at the hit and rising back to 255 ``hole/2`` behind it. A cell touched by several
rays of one scan is updated once, with the darkest ``y`` (a work map per map shape holds the
darkest ``y`` so far, reused from call to call). Ranges shorter than ``hole/2`` are kept: the
front half of the trough is compressed to fit between the sensor and the hit, so the sensor's
own cell stays free.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

import agent._slam as _kernels
from protocol.map_window import SLAM_FILL

FloatArray = NDArray[np.float64]
MapArray = NDArray[np.uint8]

FREE = 255
UNKNOWN = SLAM_FILL  # a new map's cells (the wire's fill: `protocol.map_window`)


class Rays(NamedTuple):
    """``(N, 2)`` ray origins (the sensors) and ends, in the body frame [m]."""

    origins: FloatArray
    ends: FloatArray


class Contra(NamedTuple):
    """A hit ray aiming a settled wall (a cell at most ``occupied_at``) brighter updates it
    with ``alpha`` instead of the full alpha: one reading against a settled cell."""

    alpha: int
    occupied_at: int


@dataclass(frozen=True)
class MapUpdate:
    """How rays change the map.

    ``alpha``: eq. (1)'s confidence (0..255) for hit rays; no-return rays clear with
    ``alpha // 4`` (tinySLAM's quality / 4). ``hole_width_m``: the width of the trough around a
    hit [m]. ``free_floor``: no-return rays leave cells darker than this as they are (0: none).
    ``contra``: the lower alpha against settled walls (None: none).
    """

    alpha: int
    hole_width_m: float
    free_floor: int
    contra: Contra | None


def new_map(size: int) -> MapArray:
    """A ``size x size`` map, every cell unknown (127)."""
    return np.full((size, size), UNKNOWN, dtype=np.uint8)


class _Workspace:
    """The map update's work map of one shape: ``uint16``, every entry 0xFFFF between calls
    (``ns_update_map`` leaves it so)."""

    def __init__(self, rows: int, cols: int) -> None:
        self.ymin = np.full((rows, cols), 0xFFFF, dtype=np.uint16)


_WORKSPACES: dict[tuple[int, int], _Workspace] = {}
_NO_RAYS = np.zeros((0, 2))


def _workspace(rows: int, cols: int) -> _Workspace:
    ws = _WORKSPACES.get((rows, cols))
    if ws is None:
        if len(_WORKSPACES) >= 8:  # a few map sizes at most: keep the memory bounded
            _WORKSPACES.clear()
        ws = _WORKSPACES[(rows, cols)] = _Workspace(rows, cols)
    return ws


def _points(a: FloatArray) -> FloatArray:
    """``a`` as the kernel reads points: C-contiguous ``(N, 2)`` float64."""
    out: FloatArray = np.ascontiguousarray(a, dtype=np.float64).reshape(-1, 2)
    return out


def update_map(
    grid: MapArray,
    cell_m: float,
    pose: tuple[float, float, float],
    hits: Rays,
    params: MapUpdate,
    free: Rays | None = None,
) -> None:
    """Integrate rays into ``grid`` in place (eq. (1) along Bresenham rays, hole function).

    ``pose``: the body's pose in the map frame (x [m], y [m], yaw [rad]); ``hits``: the rays
    that returned, ending at their hit points; ``free``: no-return rays, their cells all
    aimed at 255 (free). Hit rays are drawn ``hole/2`` beyond the hit, for the trough's far
    half.
    """
    if grid.dtype != np.uint8 or grid.ndim != 2 or not grid.flags.c_contiguous:
        raise ValueError("the map must be a C-contiguous 2-D uint8 array")
    rows, cols = grid.shape
    h_origins, h_ends = _points(hits.origins), _points(hits.ends)
    if len(h_origins) != len(h_ends):
        raise ValueError("as many hit origins as hit ends")
    f_origins, f_ends = _NO_RAYS, _NO_RAYS
    if free is not None:
        f_origins, f_ends = _points(free.origins), _points(free.ends)
        if len(f_origins) != len(f_ends):
            raise ValueError("as many free origins as free ends")
    contra = params.contra
    _kernels.update_map(
        grid, rows, cols, cell_m, (float(pose[0]), float(pose[1]), float(pose[2])),
        h_origins, h_ends, len(h_ends), f_origins, f_ends, len(f_ends),
        params.alpha, params.hole_width_m, params.free_floor, contra is not None,
        contra.alpha if contra is not None else 0, contra.occupied_at if contra is not None else 0,
        _workspace(rows, cols).ymin,
    )  # fmt: skip
