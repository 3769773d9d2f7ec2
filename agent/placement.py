"""Where the others are in this agent's map: the transform chain's answers, the operator's
start layout, and whether a fit puts a neighbour where it can be.

Without a layout the first search starts at the identity and covers ±1.2 m, ±36°: it finds
only neighbours that started that close (the paper's swarm takes off from one spot). Spread
over a floor plan, the operator knows where each UAV was put down (Crazyswarm lists every
Crazyflie's initial position): the search starts there and covers a small window (the
placement error), and a transform outside that window is never kept (along an aisle, fits and
their refinements slide).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

import agent._align as _kernels
from agent.chain import TransformChain
from agent.neighbours import Neighbour, Pose
from agent.swarm_config import SwarmConfig
from protocol import geometry
from protocol.geometry import MapFrame

FloatArray = NDArray[np.float64]


def close(a: FloatArray, b: FloatArray, dist_m: float, rad: float) -> bool:
    """Whether transforms ``a`` and ``b`` are within ``dist_m`` [m] and ``rad`` [rad]."""
    da = geometry.wrap_angle_atan2(a[2] - b[2])
    return math.hypot(a[0] - b[0], a[1] - b[1]) <= dist_m and abs(da) <= rad


class Placement:
    """Agent ``uav``'s placement of the others in its map frame ``frame`` (metres, radians)."""

    def __init__(
        self,
        uav: int,
        frame: MapFrame,
        layout: Sequence[tuple[float, float, float]] | None,
        chain: TransformChain,
        config: SwarmConfig,
    ) -> None:
        """``layout``: the start poses (x, y [m], yaw [rad]) of agents 0, 1, … in one frame,
        when the operator knows where each UAV was put down (see `layout_prior`)."""
        self.uav = uav
        self.frame = frame
        self.chain = chain
        self.config = config
        self._layout: dict[int, Pose] = (
            {k: (float(p[0]), float(p[1]), float(p[2])) for k, p in enumerate(layout)}
            if layout is not None and uav < len(layout)
            else {}
        )
        self._layout_T: dict[int, FloatArray] | None = None  # `in_layout`'s, kept
        self.restarted = False  # this agent's map began mid-mission (see forget_layout)
        self._resolved_key: tuple[object, ...] | None = None
        self._resolved: dict[int, FloatArray] = {}
        self._placing_from: tuple[dict[int, FloatArray], dict[int, FloatArray]] | None = None
        self._placing: dict[int, bytes] = {}  # T_self<-j of `others`, as float64 bytes
        self.own_pose: Pose | None = None  # this UAV's, as last sent
        self.grid: NDArray[np.uint8] | None = None  # this agent's map, as last extracted

    # -- the start layout ------------------------------------------------------------------

    def layout_prior(self, j: int) -> FloatArray | None:
        """``T_self<-j`` from the start layout, if both maps still start there."""
        own, other = self._layout.get(self.uav), self._layout.get(j)
        if own is None or other is None:
            return None
        return geometry.compose(geometry.invert(np.asarray(own)), np.asarray(other))

    def in_window(self, T: FloatArray, prior: FloatArray | None) -> bool:
        """Whether ``T`` lies within the layout's window around ``prior`` (always, without one)."""
        c = self.config
        return prior is None or close(T, prior, c.layout_search_m, c.layout_search_rad)

    def forget_layout(self) -> None:
        """This agent's map no longer starts at its layout pose (it restarted mid-mission).

        Its new map bears no relation to the identity with anyone's: it searches only from
        where the chain places a neighbour (the others, who knew where it was, place it
        first), never from the identity, where the 180° alias of a symmetric plan can lie
        closer than the truth."""
        self._layout.clear()
        self._layout_T = None
        self.restarted = True

    def in_layout(self) -> dict[int, FloatArray]:
        """`layout_prior` of every other agent of the layout (empty without one): where the
        operator's layout places each in this map while ICP has not yet."""
        if self._layout_T is None:
            priors = ((j, self.layout_prior(j)) for j in self._layout if j != self.uav)
            self._layout_T = {j: T for j, T in priors if T is not None}
        return self._layout_T

    def restart(
        self, j: int, tick: int, old_pose: Pose | None, new_pose: Pose
    ) -> FloatArray | None:
        """Agent ``j`` restarted with a new map: forget every transform to its old one and its
        layout pose; returns where its new map lies (``T_self<-j``), when known.

        A restarted agent starts its new map where it is, so its last known place in this map
        composed with its new pose is where its new map lies.
        """
        T = self.resolve_all(tick).get(j)
        last = None
        if T is not None and old_pose is not None:
            # its last known pose, however old: a UAV whose agent died hovers where it was
            last = geometry.apply_poses_each(T[None, :], np.asarray([old_pose]))[0]
        self.chain.forget_agent(j)
        self._layout.pop(j, None)  # its new map starts where it restarted, not where it began
        self._layout_T = None
        if last is None:
            return None
        return geometry.compose(np.asarray(last), geometry.invert(new_pose))

    # -- the chain -------------------------------------------------------------------------

    def resolve_all(self, tick: int) -> dict[int, FloatArray]:
        """The chain's answers, computed once per set of edges and ``resolve_every`` ticks
        (only the ages of the edges change in between, and they weigh a path's cost slowly)."""
        key = (tick // self.config.resolve_every, self.chain.version)
        if key != self._resolved_key:
            self._resolved_key = key
            self._resolved = self.chain.resolve_all(self.uav, tick)
        return self._resolved

    def transforms(self, tick: int) -> dict[int, FloatArray]:
        """Every transform T_self<-j this agent can compose, direct or chained."""
        return {j: T for j, T in self.resolve_all(tick).items() if j != self.uav}

    def others(
        self, neighbours: dict[int, Neighbour], tick: int, fresh_ticks: int | None = None
    ) -> dict[int, Pose]:
        """Where the others are, in this agent's map frame: fresh poses (no older than
        ``fresh_ticks``, default ``pose_fresh_ticks``) with a known transform, or, while ICP
        has not placed an agent of the start layout, through `layout_prior` (the C loop
        ``place_others`` over the neighbours, ``ns_place_pose`` for each); a new dict each
        call."""
        resolved, layout = self.resolve_all(tick), self.in_layout()
        if self._placing_from is None or (
            self._placing_from[0] is not resolved or self._placing_from[1] is not layout
        ):
            # each transform's values once for each set of answers (the two dicts are kept,
            # so neither identity is reused)
            both = {**layout, **resolved}
            self._placing = {j: T.tobytes() for j, T in both.items()}
            self._placing_from = (resolved, layout)
        fresh = self.config.pose_fresh_ticks if fresh_ticks is None else fresh_ticks
        return _kernels.place_others(neighbours, self._placing, tick, fresh)

    # -- plausibility ----------------------------------------------------------------------

    def plausible(self, T: FloatArray, nb: Neighbour, tick: int, P: FloatArray) -> bool:
        """Whether ``T`` puts the neighbour's walls and the neighbour itself where they can be.

        A search fits the neighbour's points ``P`` (its frame [m]) wherever they look like this
        agent's walls: in a repetitive plan two UAVs that see the same shelving from different
        aisles fit at the identity, which puts the neighbour on top of this UAV, and square
        rooms alias by a quarter turn, which puts walls where this UAV has flown.
        """
        return not self._walls_in_free_space(T, P) and self._where_a_uav_can_be(T, nb, tick)

    def _walls_in_free_space(self, T: FloatArray, P: FloatArray) -> bool:
        """Whether ``T`` puts ``in_free_max`` of the points ``P`` in cells this map holds surely
        free (``sure_free``)."""
        g = self.grid
        if g is None or not len(P):
            return False
        rows, cols = self.frame.cells_of(geometry.apply_points(T, P))
        size = self.frame.size
        on_map = (rows >= 0) & (rows < size) & (cols >= 0) & (cols < size)
        in_free = int((g[rows[on_map], cols[on_map]] >= self.config.sure_free).sum())
        return in_free >= self.config.in_free_max

    def _where_a_uav_can_be(self, T: FloatArray, nb: Neighbour, tick: int) -> bool:
        """Whether ``T`` puts the neighbour (its fresh pose) farther than ``min_separation_m``
        from this UAV and not in a cell this map holds occupied (true without a fresh pose)."""
        c = self.config
        if nb.pose is None or tick - nb.pose_tick > c.pose_fresh_ticks or self.own_pose is None:
            return True  # nothing to check against
        x, y, _ = geometry.as_tuple(geometry.compose(T, np.asarray(nb.pose)))
        if math.hypot(x - self.own_pose[0], y - self.own_pose[1]) < c.min_separation_m:
            return False
        g = self.grid
        if g is None:
            return True
        row, col = self.frame.cell_of(x, y)
        return not (self.frame.contains(row, col) and int(g[row, col]) < c.occupied_below)
