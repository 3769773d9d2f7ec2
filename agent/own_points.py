"""This agent's own points: the sparse set it sends, and the denser set it aligns others' to.

Points travel over the radio as uint16 cell indices of a lattice (:func:`lattice_of`) in the
map frame, twice as fine as the map up to 256 × 256 cells.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from agent.points import (
    count_points,
    extract_points,
    indices_to_points,
    points_to_indices,
    refine_subcell,
)
from agent.swarm_config import SwarmConfig
from protocol.geometry import MapFrame

FloatArray = NDArray[np.float64]

#: the radio's point lattice has at most this many cells a side (its indices are uint16)
LATTICE_MAX = 256


def lattice_of(frame: MapFrame) -> MapFrame:
    """The radio's point lattice over ``frame``: twice as fine (5 cm for 10 cm cells), coarser
    than the map beyond `LATTICE_MAX` cells a side."""
    side = min(2 * frame.size, LATTICE_MAX)
    return MapFrame(side, frame.size * frame.cell_m / side)


class OwnPoints:
    """The points of this agent's map, as last extracted (`update`)."""

    def __init__(self, frame: MapFrame, config: SwarmConfig) -> None:
        self.frame = frame
        self.config = config
        self.lattice = lattice_of(frame)
        self.sent: FloatArray = np.zeros((0, 2))  # the sparse points [m] sent
        self._targets: FloatArray | None = np.zeros((0, 2))
        self._targets_grid: NDArray[np.uint8] | None = None
        self._enough = False

    def update(self, grid: NDArray[np.uint8]) -> None:
        """Re-extract the sparse points; the dense ones (the ICP target) are extracted from a
        copy of this map when an alignment first needs them (`targets`): most map updates see
        none."""
        c, cell_m = self.config, self.frame.cell_m
        sparse = extract_points(grid, cell_m, c.point_spacing_m, c.occupied_below, c.max_points)
        self.sent = refine_subcell(sparse, grid, cell_m)
        self._targets = None
        self._targets_grid = grid.copy()
        # whether there are enough: the first `min_own_points` points of the walk at the
        # dense spacing. `extract_points` widens that spacing only when the walk finds more
        # than `own_max_points`, and 1.25 times the spacing still keeps more than a 12th of
        # them (disks of half the old spacing packed in a disk 1.75 times it): the same
        # answer as counting the points extracted
        n = count_points(grid, cell_m, c.own_spacing_m, c.occupied_below, c.min_own_points)
        self._enough = n >= c.min_own_points

    def targets(self) -> FloatArray:
        """The dense points [m] of the last `update`'s map (ICP's Q)."""
        if self._targets is None:
            g = self._targets_grid
            assert g is not None
            c, cell_m = self.config, self.frame.cell_m
            dense = extract_points(g, cell_m, c.own_spacing_m, c.occupied_below, c.own_max_points)
            self._targets = refine_subcell(dense, g, cell_m)
            self._targets_grid = None
        return self._targets

    def has_targets(self) -> bool:
        """Whether the dense points are enough to align with (`min_own_points`)."""
        if self._targets is not None:
            return len(self._targets) >= self.config.min_own_points
        return self._enough

    def cells(self) -> list[int]:
        """The sent points as lattice cell indices (the radio's encoding)."""
        return [int(c) for c in points_to_indices(self.sent, self.lattice)]

    def points_of(self, cells: list[int]) -> FloatArray:
        """Another agent's points [m] (its map frame) from their lattice cell indices."""
        return indices_to_points(np.asarray(cells, dtype=np.int64), self.lattice)
