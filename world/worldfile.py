"""World files: load, check, and find free space.

A world file (JSON, metres, degrees)::

    {"name": "office_a", "walls": [[x1, y1, x2, y2], ...], "starts": [[x, y, yaw_deg], ...],
     "wall_thickness_m": 0.1}

Walls are surfaces (zero-thickness segments, e.g. a floor plan's traced outline) unless the
optional ``wall_thickness_m`` says they are the centre lines of walls that thick: each then
becomes its rectangle's outline (`world.geometry.thicken`), so range beams meet the faces and
the ends of a wall (a door jamb) as a real sensor would.

Free space is the set of 10 cm cells reachable from the first start without crossing a wall
(a flood fill over the cell grid in which two neighbouring cells are joined when the segment
between their centres crosses no wall). Every problem raises :class:`WorldError` with a
one-line message naming the input.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from protocol.jsonfile import JsonFileError, read_json
from world.geometry import distance_to_walls, segments_cross, thicken

#: a UAV's radius [m] (the Crazyflie 2.1 is 92 mm across the motors)
UAV_RADIUS_M = 0.05
FREE_CELL_M = 0.1
MAX_WALL_THICKNESS_M = 1.0
#: the most walls a world may have (free-space finding tests every wall against cell edges)
MAX_WALLS = 10_000
#: the largest free-space grid [cells of FREE_CELL_M]: a 200 m × 200 m plan
MAX_GRID_CELLS = 4_000_000


class WorldError(ValueError):
    """A world that cannot be flown: the message names the input and the problem."""


@dataclass(frozen=True)
class FreeSpace:
    """Free space rasterised on square cells.

    ``mask[r, c]`` is True when the cell whose centre is
    ``(origin_x + (c + 0.5) cell_m, origin_y + (r + 0.5) cell_m)`` [m, world frame] is free.
    """

    origin: tuple[float, float]
    cell_m: float
    mask: NDArray[np.bool_]

    @property
    def area_m2(self) -> float:
        return float(self.mask.sum()) * self.cell_m**2

    def centres(self) -> NDArray[np.float64]:
        """``(K, 2)`` centres [m] of the free cells, in ``np.nonzero(mask)`` order."""
        rows, cols = np.nonzero(self.mask)
        return np.stack(
            [
                self.origin[0] + (cols + 0.5) * self.cell_m,
                self.origin[1] + (rows + 0.5) * self.cell_m,
            ],
            axis=1,
        )

    def cell_of(self, xy: NDArray[np.float64]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """Row and column indices of points ``(N, 2)`` [m]; may fall outside the grid."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        cols = np.floor((xy[:, 0] - self.origin[0]) / self.cell_m).astype(np.int64)
        rows = np.floor((xy[:, 1] - self.origin[1]) / self.cell_m).astype(np.int64)
        return rows, cols

    def contains(self, xy: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Whether each point ``(N, 2)`` [m] lies in a free cell."""
        rows, cols = self.cell_of(xy)
        h, w = self.mask.shape
        inside = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
        out = np.zeros(len(rows), dtype=bool)
        out[inside] = self.mask[rows[inside], cols[inside]]
        return out


@dataclass(frozen=True)
class World:
    """A floor plan. ``walls`` ``(M, 4)`` [m]; ``starts`` ``(K, 3)`` (x [m], y [m], yaw [rad])."""

    name: str
    walls: NDArray[np.float64]
    starts: NDArray[np.float64]
    free: FreeSpace

    def map_cells_needed(self, n_agents: int, cell_m: float = 0.1, minimum: int = 100) -> int:
        """Side (cells, a multiple of 10) of a square map centred on each of the first
        ``n_agents`` starts, aligned with its heading, that holds the whole floor plan."""
        x0, y0, x1, y1 = self.bounds
        corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
        half = 0.0
        for sx, sy, yaw in self.starts[:n_agents]:
            c, s = math.cos(yaw), math.sin(yaw)
            d = corners - (sx, sy)
            local = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], axis=1)
            half = max(half, float(np.abs(local).max()))
        cells = math.ceil((2.0 * half + 0.2) / cell_m / 10.0) * 10
        return max(minimum, cells)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` of the walls [m]."""
        xs = self.walls[:, [0, 2]]
        ys = self.walls[:, [1, 3]]
        return float(xs.min()), float(ys.min()), float(xs.max()), float(ys.max())


def _numbers(entry: Any, n: int, what: str, index: int, source: str) -> list[float]:
    if (
        not isinstance(entry, list)
        or len(entry) != n
        or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in entry)
        or not all(math.isfinite(v) for v in entry)
    ):
        raise WorldError(f"{source}: {what}[{index}] must be a list of {n} finite numbers")
    return [float(v) for v in entry]


def parse_world(data: Any, source: str) -> tuple[str, NDArray[np.float64], NDArray[np.float64]]:
    """Check the JSON structure; return name, wall surfaces ``(M, 4)`` (thick walls already
    outlined) and starts ``(K, 3)`` (yaw rad)."""
    if not isinstance(data, dict):
        raise WorldError(f"{source}: a world file must be a JSON object")
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str) or not name:
        raise WorldError(f"{source}: 'name' must be a non-empty string")
    walls_raw = data.get("walls")
    if not isinstance(walls_raw, list):
        raise WorldError(f"{source}: 'walls' must be a list of [x1, y1, x2, y2]")
    if not walls_raw:
        raise WorldError(f"{source}: the world has no walls")
    if len(walls_raw) > MAX_WALLS:
        raise WorldError(f"{source}: {len(walls_raw):,} walls, more than the {MAX_WALLS:,} allowed")
    starts_raw = data.get("starts")
    if not isinstance(starts_raw, list) or not starts_raw:
        raise WorldError(f"{source}: 'starts' must be a non-empty list of [x, y, yaw_deg]")
    walls = np.array(
        [_numbers(w, 4, "walls", i, source) for i, w in enumerate(walls_raw)], dtype=np.float64
    )
    lengths = np.hypot(walls[:, 2] - walls[:, 0], walls[:, 3] - walls[:, 1])
    if np.any(lengths <= 0.0):
        i = int(np.argmax(lengths <= 0.0))
        raise WorldError(f"{source}: walls[{i}] has zero length")
    starts = np.array(
        [_numbers(s, 3, "starts", i, source) for i, s in enumerate(starts_raw)], dtype=np.float64
    )
    starts[:, 2] = np.radians(starts[:, 2])
    thickness = data.get("wall_thickness_m", 0.0)
    if (
        not isinstance(thickness, int | float)
        or isinstance(thickness, bool)
        or not math.isfinite(thickness)
        or not 0.0 <= thickness <= MAX_WALL_THICKNESS_M
    ):
        raise WorldError(
            f"{source}: 'wall_thickness_m' must be a number from 0 to {MAX_WALL_THICKNESS_M:g}"
        )
    return name, thicken(walls, float(thickness)), starts


def free_space(
    walls: NDArray[np.float64], seed_xy: tuple[float, float], cell_m: float = FREE_CELL_M
) -> FreeSpace | None:
    """Flood-fill free space from ``seed_xy``; None when it is not enclosed by walls.

    The grid covers the walls' bounding box plus one cell of margin on every side; if the
    fill reaches the margin the region is open to the outside.
    """
    xmin = min(walls[:, 0].min(), walls[:, 2].min()) - 1.5 * cell_m
    ymin = min(walls[:, 1].min(), walls[:, 3].min()) - 1.5 * cell_m
    xmax = max(walls[:, 0].max(), walls[:, 2].max()) + 1.5 * cell_m
    ymax = max(walls[:, 1].max(), walls[:, 3].max()) + 1.5 * cell_m
    w = math.ceil((xmax - xmin) / cell_m)
    h = math.ceil((ymax - ymin) / cell_m)
    if w * h > MAX_GRID_CELLS:
        side = math.sqrt(MAX_GRID_CELLS) * cell_m
        raise WorldError(
            f"the world is {w * cell_m:.0f} m x {h * cell_m:.0f} m, larger than the"
            f" {side:.0f} m x {side:.0f} m allowed"
        )
    seed_c = int((seed_xy[0] - xmin) // cell_m)
    seed_r = int((seed_xy[1] - ymin) // cell_m)
    open_x, open_y = _open_edges(walls, (xmin, ymin), cell_m, (h, w))
    if not (0 <= seed_r < h and 0 <= seed_c < w):
        return None
    mask = np.zeros((h, w), dtype=bool)
    mask[seed_r, seed_c] = True
    for _ in range(4 * (w + h) + w * h // 8):  # bounded; a fill ends far sooner
        grown = mask.copy()
        grown[:, 1:] |= mask[:, :-1] & open_x
        grown[:, :-1] |= mask[:, 1:] & open_x
        grown[1:, :] |= mask[:-1, :] & open_y
        grown[:-1, :] |= mask[1:, :] & open_y
        if (grown == mask).all():
            break
        mask = grown
    if mask[0, :].any() or mask[-1, :].any() or mask[:, 0].any() or mask[:, -1].any():
        return None
    return FreeSpace(origin=(float(xmin), float(ymin)), cell_m=cell_m, mask=mask)


def _open_edges(
    walls: NDArray[np.float64],
    origin: tuple[float, float],
    cell_m: float,
    shape: tuple[int, int],
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Which neighbouring cells of the ``(h, w)`` grid at ``origin`` are joined (the segment
    between their centres crosses no wall): ``(h, w - 1)`` between (r, c) and (r, c + 1),
    ``(h - 1, w)`` between (r, c) and (r + 1, c)."""
    (xmin, ymin), (h, w) = origin, shape
    cx = xmin + (np.arange(w) + 0.5) * cell_m
    cy = ymin + (np.arange(h) + 0.5) * cell_m
    gx, gy = np.meshgrid(cx, cy)
    centres = np.stack([gx.ravel(), gy.ravel()], axis=1)
    idx = np.arange(w * h).reshape(h, w)
    # edges between horizontal and vertical neighbours
    a = np.concatenate([idx[:, :-1].ravel(), idx[:-1, :].ravel()])
    b = np.concatenate([idx[:, 1:].ravel(), idx[1:, :].ravel()])
    blocked = np.zeros(len(a), dtype=bool)
    # only edges next to a cell a wall passes through can be blocked: test those, in chunks
    touched = np.zeros((h, w), dtype=bool)
    for x1, y1, x2, y2 in walls:
        k = max(int(math.hypot(x2 - x1, y2 - y1) / (0.25 * cell_m)), 1)
        t = np.linspace(0.0, 1.0, k + 1)
        cols = np.clip(((x1 + t * (x2 - x1)) - xmin) // cell_m, 0, w - 1).astype(np.int64)
        rows = np.clip(((y1 + t * (y2 - y1)) - ymin) // cell_m, 0, h - 1).astype(np.int64)
        touched[rows, cols] = True
    near_cells = touched.copy()
    near_cells[1:, :] |= touched[:-1, :]
    near_cells[:-1, :] |= touched[1:, :]
    near_cells[:, 1:] |= touched[:, :-1]
    near_cells[:, :-1] |= touched[:, 1:]
    flat = near_cells.ravel()
    cand = np.nonzero(flat[a] | flat[b])[0]
    step = max(16, min(4096, (1 << 20) // len(walls)))  # edges x walls per chunk: bounded memory
    for s in range(0, len(cand), step):
        chunk = cand[s : s + step]
        blocked[chunk] = segments_cross(walls, centres[a[chunk]], centres[b[chunk]])
    n_h = h * (w - 1)
    return ~blocked[:n_h].reshape(h, w - 1), ~blocked[n_h:].reshape(h - 1, w)


def build_world(data: Any, source: str) -> World:
    """Parse and check a world; raise :class:`WorldError` naming ``source`` on any problem."""
    name, walls, starts = parse_world(data, source)
    try:
        free = free_space(walls, (float(starts[0, 0]), float(starts[0, 1])))
    except WorldError as exc:
        raise WorldError(f"{source}: {exc}") from None
    if free is None:
        raise WorldError(f"{source}: the first start is not enclosed by walls")
    clearance = distance_to_walls(walls, starts[:, :2])
    for i in range(len(starts)):
        if clearance[i] < UAV_RADIUS_M:
            raise WorldError(f"{source}: starts[{i}] lies inside a wall")
    inside = free.contains(starts[:, :2])
    for i in range(len(starts)):
        if not inside[i]:
            raise WorldError(f"{source}: starts[{i}] lies outside the free space")
    return World(name=name, walls=walls, starts=starts, free=free)


def builtin_names() -> list[str]:
    """Names of the built-in worlds."""
    folder = resources.files("world") / "builtin"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".json"))


def load_world(spec: str) -> World:
    """Load a built-in world by name, or a world file by path."""
    if spec in builtin_names():
        text = (resources.files("world") / "builtin" / f"{spec}.json").read_text()
        return build_world(json.loads(text), spec)
    path = Path(spec)
    if not spec.endswith(".json") and not path.exists():
        names = ", ".join(builtin_names())
        raise WorldError(f"{spec}: unknown world (built-in worlds: {names})")
    try:
        data = read_json(path)
    except JsonFileError as exc:
        raise WorldError(str(exc)) from None
    return build_world(data, spec)
