"""Floor plans made from a seed: offices and houses for sweeps over many buildings.

`generate` returns a world file's JSON (``name``, ``walls``, ``starts``,
``wall_thickness_m``, and ``rooms``: the rectangles it laid out) for one of two kinds:

- ``office``: a rectangle with a corridor along its long side (or through its middle when
  there is depth for rooms on both sides), rooms off the corridor, each with one door onto
  it, desks and cupboards against the rooms' walls, and pillars in the corridor's widenings;
- ``house``: a rectangle split recursively into rooms (a binary space partition), each split
  wall with one door, so every room is reached through a chain of doors; furniture against
  the walls.

Doors are 0.7-1.2 m clear (the jambs' half thickness taken out of the gap), walls 10 cm thick.
The UAVs start side by side beside a wall of the corridor (office) or of the largest room
(house), facing away from it. Every plan is checked before it is returned: closed (free space
does not leak out), every room reachable from the first start, every start in free space
(:func:`check_plan`); a plan that fails is laid out again from the next seed of its
sequence. The same ``(kind, seed, size)`` gives the same plan.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from world.worldfile import WorldError, build_world

Rect = tuple[float, float, float, float]  # x0, y0, x1, y1 [m]
Wall = list[float]  # [x1, y1, x2, y2] [m]
KINDS = ("office", "house")


class PlanError(ValueError):
    """A size or seed from which no plan can be made: the message says why."""


# A world file's ``rooms``, ``blocks`` and ``doors`` describe how a generated plan was laid
# out (rectangles [x0, y0, x1, y1], door centres with their clear width); the simulator
# reads only its walls and starts.


@dataclass(frozen=True)
class PlanConfig:
    """What a generated plan is made of (lengths in metres)."""

    wall_thickness_m: float = 0.1
    door_min_m: float = 0.7  # clear width: a Crazyflie with its planner's margins needs 0.6
    door_max_m: float = 1.2
    corridor_m: float = 1.6
    room_min_m: float = 2.6  # the shortest side a room may have
    room_max_m: float = 5.0  # rooms longer than this are split again (house)
    furniture_max: int = 2  # blocks per room
    pillar_m: float = 0.3
    starts: int = 8
    start_spacing_m: float = 0.5
    start_clearance_m: float = 0.45  # from the wall the UAVs start beside
    attempts: int = 20


#: the sides [m] a plan may have, and the area [m²] asked for by default
MIN_SIDE_M, MAX_SIDE_M = 5.5, 80.0
DEFAULT_AREA_M2 = {"office": 90.0, "house": 110.0}


def plan_size(kind: str, seed: int, area_m2: float | None) -> tuple[float, float]:
    """Width and height [m] of a plan of ``area_m2`` (its aspect drawn from ``seed``)."""
    area = DEFAULT_AREA_M2[kind] if area_m2 is None else float(area_m2)
    rng = np.random.default_rng([seed, 17])
    aspect = float(rng.uniform(1.3, 2.0) if kind == "office" else rng.uniform(1.0, 1.5))
    w, h = math.sqrt(area * aspect), math.sqrt(area / aspect)
    return round(w, 1), round(h, 1)


def generate(
    kind: str,
    seed: int,
    size: tuple[float, float] | None = None,
    area_m2: float | None = None,
    config: PlanConfig | None = None,
) -> dict[str, Any]:
    """A checked plan of ``kind`` from ``seed``, ``size`` (width, height) [m] or ``area_m2``."""
    cfg = config or PlanConfig()
    if kind not in KINDS:
        raise PlanError(f"unknown kind {kind!r} (kinds: {', '.join(KINDS)})")
    if seed < 0:
        raise PlanError(f"seed {seed}: must be 0 or more")
    w, h = size if size is not None else plan_size(kind, seed, area_m2)
    if not (min(w, h) >= MIN_SIDE_M and max(w, h) <= MAX_SIDE_M):
        raise PlanError(
            f"{w:g} m x {h:g} m: each side must be from {MIN_SIDE_M:g} to {MAX_SIDE_M:g} m"
        )
    last = "no attempt"
    for attempt in range(cfg.attempts):
        rng = np.random.default_rng([seed, attempt])
        lay = _Layout(cfg, rng, float(w), float(h))
        lay.office() if kind == "office" else lay.house()
        plan = lay.plan(f"{kind}_{seed}")
        try:
            check_plan(plan)
        except WorldError as exc:
            last = str(exc)
            continue
        return plan
    raise PlanError(f"no {kind} of {w:g} m x {h:g} m from seed {seed}: {last}")


def check_plan(plan: dict[str, Any]) -> None:
    """Raise :class:`WorldError` unless the plan is closed, every start is in free space and
    every room holds free space reached from the first start."""
    world = build_world(plan, plan["name"])
    blocks = np.asarray(plan["blocks"], dtype=np.float64).reshape(-1, 4)
    for i, (x0, y0, x1, y1) in enumerate(plan["rooms"]):
        gx, gy = np.meshgrid(
            np.arange(x0 + 0.2, x1 - 0.15, 0.1), np.arange(y0 + 0.2, y1 - 0.15, 0.1)
        )
        pts = np.stack([gx.ravel(), gy.ravel()], axis=1)
        lo, hi = blocks[None, :, :2] - 0.2, blocks[None, :, 2:] + 0.2
        inside = np.any(np.all((pts[:, None, :] > lo) & (pts[:, None, :] < hi), axis=2), axis=1)
        if not world.free.contains(pts[~inside]).all():
            raise WorldError(
                f"{plan['name']}: part of room {i} is not reached from the first start"
            )


class _Layout:
    """The walls, rooms and starts of one plan as they are laid out."""

    def __init__(self, cfg: PlanConfig, rng: np.random.Generator, w: float, h: float) -> None:
        self.cfg, self.rng, self.w, self.h = cfg, rng, w, h
        self.walls: list[Wall] = [[0, 0, w, 0], [w, 0, w, h], [w, h, 0, h], [0, h, 0, 0]]
        self.rooms: list[Rect] = []
        self.doors: list[tuple[float, float, float]] = []  # centre x, y and clear width [m]
        self.blocks: list[Rect] = []  # furniture and pillars
        self.starts: list[list[float]] = []

    # ---------------------------------------------------------------- office
    def office(self) -> None:
        """A corridor along x, rooms off it on one or both sides, pillars in the corridor."""
        c, rmin = self.cfg.corridor_m, self.cfg.room_min_m
        if self.h >= 2 * rmin + c:  # rooms on both sides of a corridor through the middle
            y0 = min(
                max((self.h - c) / 2 + float(self.rng.uniform(-0.3, 0.3)), rmin), self.h - rmin - c
            )
            bands = [(y0 + c, self.h, y0 + c), (0.0, y0, y0)]
        else:  # a corridor along the lower wall, rooms above it
            y0 = 0.0
            bands = [(c, self.h, c)]
        y1 = y0 + c
        for b0, b1, edge in bands:
            doors = []
            for x0, x1 in self._partition(0.0, self.w):
                self.rooms.append((x0, b0, x1, b1))
                doors.append(self._door_span(x0, x1))
                if x0 > 0.0:
                    self.walls.append([x0, b0, x0, b1])
            self._wall_with_doors(edge, doors)
        corridor = (0.0, y0, self.w, y1)
        self.rooms.append(corridor)
        self._pillars(corridor)
        for room in self.rooms[:-1]:
            self._furniture(room)
        self._starts_along(corridor)

    def _partition(self, a: float, b: float) -> list[tuple[float, float]]:
        """``[a, b]`` cut into spans of room_min_m to room_max_m (the last takes the rest)."""
        rmin, rmax = self.cfg.room_min_m, self.cfg.room_max_m
        spans, x = [], a
        while b - x >= 2 * rmin:
            step = float(self.rng.uniform(rmin, min(rmax, b - x - rmin)))
            spans.append((x, x + step))
            x += step
        spans.append((x, b))
        return spans

    def _door_span(self, x0: float, x1: float) -> tuple[float, float]:
        """A door's gap in a wall along ``[x0, x1]``: its clear width plus the jambs' thickness."""
        t = self.cfg.wall_thickness_m
        width = float(self.rng.uniform(self.cfg.door_min_m, self.cfg.door_max_m)) + t
        lo, hi = x0 + 0.3 + width / 2, x1 - 0.3 - width / 2
        centre = float(self.rng.uniform(lo, hi)) if hi > lo else (x0 + x1) / 2
        return centre - width / 2, centre + width / 2

    def _wall_with_doors(self, y: float, doors: list[tuple[float, float]]) -> None:
        x = 0.0
        for d0, d1 in sorted(doors):
            if d0 > x:
                self.walls.append([x, y, d0, y])
            self.doors.append(((d0 + d1) / 2, y, d1 - d0 - self.cfg.wall_thickness_m))
            x = d1
        if x < self.w:
            self.walls.append([x, y, self.w, y])

    # ---------------------------------------------------------------- house
    def house(self) -> None:
        """The rectangle split recursively into rooms, one door in each split wall."""
        self._split((0.0, 0.0, self.w, self.h), depth=0)
        for room in self.rooms:
            self._furniture(room)
        largest = max(self.rooms, key=lambda r: (r[2] - r[0]) * (r[3] - r[1]))
        self._starts_along(largest)

    def _split(self, r: Rect, depth: int) -> None:
        x0, y0, x1, y1 = r
        w, h = x1 - x0, y1 - y0
        rmin, rmax = self.cfg.room_min_m, self.cfg.room_max_m
        can_x, can_y = w >= 2 * rmin, h >= 2 * rmin
        big = max(w, h) > rmax or (depth < 2 and (can_x or can_y))
        if not big or not (can_x or can_y):
            self.rooms.append(r)
            return
        along_x = can_x and (not can_y or w >= h)
        s = self._split_at(r, along_x)
        if s is None:  # every place for the wall would end it in a door
            self.rooms.append(r)
            return
        if along_x:
            d0, d1 = self._door_span(y0, y1)
            self.walls += [[s, y0, s, d0], [s, d1, s, y1]]
            self.doors.append((s, (d0 + d1) / 2, d1 - d0 - self.cfg.wall_thickness_m))
            halves = [(x0, y0, s, y1), (s, y0, x1, y1)]
        else:
            d0, d1 = self._door_span(x0, x1)
            self.walls += [[x0, s, d0, s], [d1, s, x1, s]]
            self.doors.append(((d0 + d1) / 2, s, d1 - d0 - self.cfg.wall_thickness_m))
            halves = [(x0, y0, x1, s), (x0, s, x1, y1)]
        for half in halves:
            self._split(half, depth + 1)

    def _split_at(self, r: Rect, along_x: bool) -> float | None:
        """Where a wall across ``r`` may go (x when ``along_x``, else y): room_min_m from its
        sides and clear of the doors in the walls it ends on; None when nowhere is."""
        x0, y0, x1, y1 = r
        lo, hi = (x0, x1) if along_x else (y0, y1)
        ends = (y0, y1) if along_x else (x0, x1)
        rmin, t = self.cfg.room_min_m, self.cfg.wall_thickness_m
        for _ in range(30):
            s = float(self.rng.uniform(lo + rmin, hi - rmin))
            blocked = False
            for dx, dy, clear in self.doors:
                across, on = (dx, dy) if along_x else (dy, dx)
                if any(abs(on - e) < 1e-9 for e in ends) and abs(across - s) < clear / 2 + t + 0.3:
                    blocked = True
            if not blocked:
                return s
        return None

    # ---------------------------------------------------------------- contents
    def _furniture(self, room: Rect) -> None:
        """Up to furniture_max blocks against the room's walls, clear of its doors."""
        x0, y0, x1, y1 = room
        for _ in range(int(self.rng.integers(0, self.cfg.furniture_max + 1))):
            along = float(self.rng.uniform(0.6, 1.6))
            deep = float(self.rng.uniform(0.4, 0.8))
            side = int(self.rng.integers(0, 4))
            span = (x1 - x0) if side < 2 else (y1 - y0)
            depth_room = (y1 - y0) if side < 2 else (x1 - x0)
            if along > span - 0.6 or deep > depth_room - 1.6:
                continue
            a = float(self.rng.uniform(0.15, span - along - 0.15))
            if side == 0:  # against the lower wall
                block = (x0 + a, y0 + 0.1, x0 + a + along, y0 + 0.1 + deep)
            elif side == 1:  # the upper
                block = (x0 + a, y1 - 0.1 - deep, x0 + a + along, y1 - 0.1)
            elif side == 2:  # the left
                block = (x0 + 0.1, y0 + a, x0 + 0.1 + deep, y0 + a + along)
            else:
                block = (x1 - 0.1 - deep, y0 + a, x1 - 0.1, y0 + a + along)
            if self._clear_of_doors(block, 1.0):
                self._box(block)

    def _pillars(self, corridor: Rect) -> None:
        """Pillars along a corridor wide enough to pass them with a metre to spare."""
        x0, y0, x1, y1 = corridor
        p = self.cfg.pillar_m
        if y1 - y0 - p < 1.2:
            return
        for x in np.arange(x0 + 3.0, x1 - 2.0, 4.0):
            if self.rng.random() < 0.5:
                cy = y0 + 0.15 + p / 2 if self.rng.random() < 0.5 else y1 - 0.15 - p / 2
                block = (float(x) - p / 2, cy - p / 2, float(x) + p / 2, cy + p / 2)
                if self._clear_of_doors(block, 1.0):
                    self._box(block)

    def _clear_of_doors(self, block: Rect, margin: float) -> bool:
        bx0, by0, bx1, by1 = block
        for dx, dy, _ in self.doors:
            if bx0 - margin <= dx <= bx1 + margin and by0 - margin <= dy <= by1 + margin:
                return False
        return True

    def _box(self, b: Rect) -> None:
        x0, y0, x1, y1 = b
        self.walls += [[x0, y0, x1, y0], [x1, y0, x1, y1], [x1, y1, x0, y1], [x0, y1, x0, y0]]
        self.blocks.append(b)

    def _starts_along(self, room: Rect) -> None:
        """Starts side by side beside the room's lower wall, facing away from it (+y)."""
        x0, y0, x1, _ = room
        blocks = self.blocks
        y = y0 + self.cfg.start_clearance_m
        x = x0 + 0.6
        while x <= x1 - 0.6 and len(self.starts) < self.cfg.starts:
            if not any(
                b[0] - 0.4 <= x <= b[2] + 0.4 and b[1] - 0.4 <= y <= b[3] + 0.4 for b in blocks
            ):
                self.starts.append([round(x, 3), round(y, 3), 90.0])
            x += self.cfg.start_spacing_m

    def plan(self, name: str) -> dict[str, Any]:
        """The world file's JSON."""
        return {
            "name": name,
            "wall_thickness_m": self.cfg.wall_thickness_m,
            "walls": [[round(v, 3) for v in wall] for wall in self.walls],
            "starts": self.starts,
            "rooms": [[round(v, 3) for v in r] for r in self.rooms],
            "blocks": [[round(v, 3) for v in b] for b in self.blocks],
            "doors": [[round(v, 3) for v in d] for d in self.doors],
        }
