"""What one agent knows of the others: radio traffic, map alignment and the transform chain.

The paper's "Relative localization": each agent broadcasts its pose in its own map frame
(every tick), a few dozen sparse obstacle points of its map (about once a second) and the
map transforms it holds (so that transforms chain). From another agent's points it finds,
by ICP (:func:`agent.icp.align`), the transform from that agent's map frame into its own.

:class:`Swarm` joins the parts: what it hears (:mod:`agent.neighbours`), when it aligns with
whom and what it keeps (:mod:`agent.aligner`), where it places the others
(:mod:`agent.placement`), and the chain (:class:`agent.chain.TransformChain`), which composes
the transforms it cannot align itself and survives a missing link.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from agent.aligner import Aligner
from agent.avoidance import rssi_hold
from agent.chain import TransformChain
from agent.neighbours import Airborne, Listener, Neighbour, Pose, RssiTracker, heard_no_farther
from agent.placement import Placement
from agent.rssi_fix import RssiFix, Sensed
from agent.swarm_config import SwarmConfig
from protocol import geometry
from protocol.geometry import MapFrame
from protocol.messages import TICK_S
from protocol.radio import (
    PosePacket,
    TransformPacket,
    encode_points,
    encode_pose,
    encode_transform,
)

FloatArray = NDArray[np.float64]


class Swarm:
    """Agent ``uav``'s view of the swarm, in its own map frame (metres, radians)."""

    def __init__(
        self,
        uav: int,
        frame: MapFrame,
        layout: Sequence[tuple[float, float, float]] | None = None,
        config: SwarmConfig | None = None,
    ) -> None:
        """``frame``: this agent's map; ``layout``: the start poses (x, y [m], yaw [rad]) of
        agents 0, 1, … in one frame, when the operator knows where each UAV was put down
        (see `layout_prior`)."""
        self.uav = uav
        self.config = config if config is not None else SwarmConfig()
        self.chain = TransformChain()
        self.neighbours: dict[int, Neighbour] = {}
        self.airborne = Airborne()
        self.rssi = RssiTracker(uav)
        self.fix = RssiFix(uav, self.rssi.config.law)
        self._near_at: dict[int, int] = {}  # the last tick each neighbour was near by RSSI
        self.rssi_holds = 0  # times this agent began to hold for a near, unplaced neighbour
        self.rssi_hold_ticks = 0  # ticks it held so
        # ticks: since unplaced neighbours have been near (None: far), last near, last held
        self._near_since: int | None = None
        self._last_near = self._last_hold = -(1 << 30)
        self.placement = Placement(uav, frame, layout, self.chain, self.config)
        self.listener = Listener(uav, self.config, self.neighbours, self.chain, self._restart)
        self.aligner = Aligner(
            self.config, self.placement, self.neighbours, self.listener.assembler
        )
        self._set_id = 0

    # -- receive ---------------------------------------------------------------------------

    def receive(self, packets: tuple[bytes, ...], tick: int, rssi: tuple[int, ...] = ()) -> None:
        """Take in this tick's radio packets (and their RSSI bytes, when stamped); malformed
        ones are counted (`rejected`)."""
        self.listener.receive(packets, tick)
        if rssi:
            self.rssi.take(packets, rssi, tick)
            # where the near ones may be needs only their packets (`sensed`); what was
            # heard of one not near for two RSSI windows goes: it may have moved since
            own, near = self.placement.own_pose, self.rssi.near(tick)
            for j in near:
                self._near_at[j] = tick
            gap = 2 * self.rssi.config.window_ticks
            for j in self.fix.heard():
                if tick - self._near_at.get(j, tick) > gap:
                    self.fix.forget(j)
            if near and own is not None:
                self.fix.take(packets, rssi, tick, (own[0], own[1]), near)

    def hold_for_rssi(self, tick: int, placed: dict[int, Pose]) -> bool:
        """Whether to hold this tick for a neighbour near by its RSSI that is not among the
        ``placed`` (`agent.avoidance.rssi_hold`); counts the holds (a hold within a window
        of the last one goes on with it: the mean flickers about its threshold)."""
        c = self.rssi.config
        near = self.rssi.near(tick)
        gap = c.window_ticks
        if not any(j not in placed for j in near):
            if tick - self._last_near > gap:
                self._near_since = None
            return False
        if self._near_since is None:
            self._near_since = tick
        self._last_near = tick
        near_s = (tick - self._near_since) * TICK_S
        hold = c.hold and rssi_hold(self.uav, near, placed, near_s, c.lower_max_s)
        if hold:
            self.rssi_holds += tick - self._last_hold > gap
            self.rssi_hold_ticks += 1
            self._last_hold = tick
        return hold

    def trusted(self, tick: int, placed: dict[int, Pose]) -> dict[int, Pose]:
        """The ``placed`` less those whose RSSI contradicts their placement: heard within
        ``contradicts_within_m``, their mean RSSI ``contradicts_db`` or more above the law's
        at the distance they are placed at (`agent.neighbours.RssiNear`)."""
        own = self.placement.own_pose
        if own is None:
            return placed
        c = self.rssi.config
        out = dict(placed)
        for j, mean in self.rssi.near(tick).items():
            pose = placed.get(j)
            if pose is None or c.law.distance_m(mean) >= c.contradicts_within_m:
                continue
            if self._above_placement_db(own, mean, pose) >= c.contradicts_db:
                del out[j]
        return out

    def sensed(self, tick: int, placed: dict[int, Pose]) -> Sensed:
        """Where the near neighbours not among the ``placed`` may be by their RSSI along this
        UAV's track (`agent.rssi_fix`), and whether any neighbour is heard close. What was
        heard of a neighbour placed is dropped: it may move from then on."""
        for j in self.fix.heard():
            if j in placed:
                self.fix.forget(j)
        own = self.placement.own_pose
        near = self.rssi.near(tick)
        unplaced = [j for j in near if j not in placed]
        close = own is not None and any(
            self._heard_nearer(own, mean, placed.get(j)) for j, mean in near.items()
        )
        plausible: list[FloatArray] = []
        reach = self.fix.config.guard_reach_m
        for j in unplaced:
            if own is None:
                break
            where = self.fix.where(j, tick, (own[0], own[1]))
            if where is not None:
                d = np.hypot(where[:, 0] - own[0], where[:, 1] - own[1])
                plausible.append(where[d < reach])
        points = np.vstack(plausible) if plausible else np.zeros((0, 2))
        return Sensed(points, bool(unplaced), close)

    def _heard_nearer(self, own: Pose, mean_dbm: float, pose: Pose | None) -> bool:
        """Whether a neighbour heard at ``mean_dbm`` and placed at ``pose`` (``None``: not
        placed) slows this UAV (`agent.neighbours.RssiNear.slow_within_m`)."""
        c = self.rssi.config
        if c.slow_within_m <= 0.0 or c.law.distance_m(mean_dbm) >= c.slow_within_m:
            return False
        return pose is None or self._above_placement_db(own, mean_dbm, pose) >= c.slow_db

    def _above_placement_db(self, own: Pose, mean_dbm: float, pose: Pose) -> float:
        """How far [dB] a mean RSSI is above the law's at the distance from ``own`` that a
        neighbour is placed at, ``pose``."""
        placed_m = math.hypot(pose[0] - own[0], pose[1] - own[1])
        return mean_dbm - self.rssi.config.law.mean_dbm(placed_m)

    @property
    def rejected(self) -> int:
        """Malformed packets received."""
        return self.listener.rejected

    def _restart(self, j: int, tick: int, new_pose: Pose) -> None:
        """Agent ``j`` started a new map: a new record, its first search around where that
        map lies."""
        old = self.neighbours.get(j)
        guess = self.placement.restart(j, tick, None if old is None else old.pose, new_pose)
        self.neighbours[j] = Neighbour(guess=guess)

    # -- align -----------------------------------------------------------------------------

    def update_own_points(self, grid: NDArray[np.uint8]) -> None:
        """Re-extract this agent's points from its map."""
        self.aligner.update_own_points(grid)

    def align_one(self, tick: int) -> None:
        """At most one ICP per tick: the neighbour whose turn it is, if it is due."""
        self.aligner.align_one(tick)

    # -- use -------------------------------------------------------------------------------

    def layout_prior(self, j: int) -> FloatArray | None:
        """``T_self<-j`` from the start layout (`agent.placement.Placement.layout_prior`)."""
        return self.placement.layout_prior(j)

    def forget_layout(self) -> None:
        """This agent's map no longer starts at its layout pose (it restarted mid-mission)."""
        self.placement.forget_layout()

    def in_layout(self) -> dict[int, FloatArray]:
        """Where the operator's layout places each other agent in this map."""
        return self.placement.in_layout()

    def others(self, tick: int) -> dict[int, Pose]:
        """Where the others are, in this agent's map frame (fresh poses only)."""
        return self.placement.others(self.neighbours, tick)

    def in_the_air(self, tick: int) -> dict[int, Pose]:
        """The others to keep clear of: the fresh ones, and those silent for less than
        `agent.neighbours.Airborne` says a UAV without setpoints takes to come down, where
        they were last heard; a placed one heard nearer than it is placed, where its RSSI
        says (`agent.neighbours.heard_no_farther`)."""
        fresh = max(self.config.pose_fresh_ticks, self.airborne.ticks)
        air = self.placement.others(self.neighbours, tick, fresh)
        c, own = self.rssi.config, self.placement.own_pose
        if c.pull_within_m <= 0.0 or own is None:
            return air
        for j, mean in self.rssi.near(tick).items():
            if j in air:  # (a new dict each call: changed in place)
                heard_m = c.law.distance_m(mean)
                air[j] = heard_no_farther((own[0], own[1]), air[j], heard_m, c.pull_within_m)
        return air

    def transforms(self, tick: int) -> dict[int, FloatArray]:
        """Every transform T_self<-j this agent can compose, direct or chained."""
        return self.placement.transforms(tick)

    # -- transmit --------------------------------------------------------------------------

    def outgoing(self, tick: int, pose: Pose) -> list[bytes]:
        """This tick's packets: pose always; points and held transforms once a second."""
        c = self.config
        self.placement.own_pose = pose
        out = [encode_pose(PosePacket.from_si(self.uav, tick, pose))]
        phase = tick + self.uav
        own = self.aligner.points
        if phase % c.points_every == 0 and len(own.sent) >= c.min_own_points:
            self._set_id = (self._set_id + 1) % 256
            out += encode_points(self.uav, self._set_id, own.cells())
        if phase % c.transforms_every == c.transforms_every // 2:
            for e in self.chain.edges():
                if e.to == self.uav:
                    T = geometry.as_tuple(e.T)
                    pkt = TransformPacket.from_si(
                        self.uav, tick, (e.frm, e.to), T, e.residual_m, 1.0
                    )
                    out.append(encode_transform(pkt))
        return out

    def state_bytes(self) -> int:
        """Bytes on the UAV: point sets (2 B a cell), neighbours' poses, the chain's edges."""
        held = self.listener.assembler.total_cells()
        return int(
            self.fix.state_bytes()
            + 2 * (len(self.aligner.points.sent) + held)
            + 16 * len(self.neighbours)
            + 24 * len(self.chain)
        )
