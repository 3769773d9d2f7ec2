"""What one agent hears of the others: their poses, point sets and transforms over the radio.

Each neighbour's record (:class:`Neighbour`) holds its last pose and the alignment's
bookkeeping. A neighbour whose pose jumps, or who speaks again from next to a map's origin
after a silence, has restarted with a new map (:func:`restarted`): every transform to its old
map is dropped and the first alignment searches around where its new map must lie.

A neighbour that falls silent (its agent killed or frozen, or out of radio reach) may still
be in the air where it was last heard: :class:`Airborne` says for how long its last pose is
kept clear of (`agent.swarm.Swarm.in_the_air`), after its fresh poses have run out.

Every packet's received signal strength (RSSI, when the radio stamps it) says roughly how
far its sender is, placed or not: :class:`RssiTracker` keeps each sender's over the last
second, and names those whose mean says they are near (:class:`RssiNear`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

import agent._align as _kernels
import agent._rssi as _rssi
from agent.chain import TransformChain
from agent.swarm_config import SwarmConfig
from protocol import geometry
from protocol.messages import MAX_RADIO_ITEMS, TICK_S
from protocol.radio import (
    PointsChunk,
    PointSetAssembler,
    PosePacket,
    RadioDecodeError,
    TransformPacket,
    decode_radio,
)

Pose = tuple[float, float, float]


@dataclass(frozen=True)
class Airborne:
    """How long a silent neighbour may still fly where it was last heard.

    Its Crazyflie keeps its last setpoint 0.5 s, then levels and hovers, and stops its motors
    2 s after the last setpoint (the commander's watchdog and the supervisor); it then falls
    from its flight height (from 2 m: 0.64 s), and its last pose reached this agent a tick
    after it was sent: 2.0 + 0.64 + 0.1 s, rounded up.
    """

    down_after_s: float = 2.8

    @property
    def ticks(self) -> int:
        """``down_after_s`` in ticks, rounded up."""
        return math.ceil(self.down_after_s / TICK_S - 1e-9)


@dataclass(frozen=True)
class PathLoss:
    """The path-loss law agents assume of the radio: a mean RSSI of ``p0_dbm`` at 1 m,
    falling by 10 · ``exponent`` dB a decade of distance, with ``sigma_db`` of shadowing a
    packet (`world.rssi`'s figures: −45 dBm, distance squared, 4 dB)."""

    p0_dbm: float = -45.0
    exponent: float = 2.0
    sigma_db: float = 4.0

    def distance_m(self, mean_dbm: float) -> float:
        """The distance [m] the law gives a mean RSSI [dBm]."""
        return float(10.0 ** ((self.p0_dbm - mean_dbm) / (10.0 * self.exponent)))

    def mean_dbm(self, distance_m: float) -> float:
        """The law's mean RSSI [dBm] at ``distance_m`` (0.1 m at least)."""
        return self.p0_dbm - 10.0 * self.exponent * math.log10(max(distance_m, 0.1))


@dataclass(frozen=True)
class RssiNear:
    """When a neighbour's RSSI says it is near.

    ``near_dbm`` −47 dBm is about 1.25 m where a packet is received at −45 dBm from 1 m and
    its power falls with distance squared (the Crazyflies' radios in a room: `world.rssi`'s
    figures); shadowing of 4 dB a packet averages to 1.3 dB over a second's ten poses.
    """

    #: the mean over the packets of the last ``window_ticks`` ...
    window_ticks: int = 10
    #: ... of at least ``min_packets`` of them ...
    min_packets: int = 3
    #: ... at or above this [dBm] says the sender is near
    near_dbm: float = -47.0
    #: whether an agent holds for a near neighbour it has not placed (`agent.avoidance`) ...
    hold: bool = True
    #: ... at most this long [s] when all those are of higher id than its own
    lower_max_s: float = 5.0
    #: a placed neighbour whose mean RSSI puts it within ``contradicts_within_m`` [m] is
    #: taken as not placed while that mean is ``contradicts_db`` or more above the law's at
    #: the distance it is placed at (a wrong alignment: 1 s of 4 dB shadowing averages to
    #: 1.3 dB, so 5 dB is 3.8 σ, and a distance 1.8 times the one heard)
    contradicts_within_m: float = 0.6
    contradicts_db: float = 5.0
    #: a neighbour whose mean RSSI puts it within ``slow_within_m`` [m] slows this UAV
    #: (`agent.rssi_fix.RssiFixConfig.near_speed_m_s`) when it is not placed, or when that
    #: mean is ``slow_db`` or more above the law's at the distance it is placed at: two UAVs
    #: closing at 0.6 m/s on a placement half a metre off come within contact in the second
    #: the mean takes to contradict it (``slow_within_m`` 0 or less: off)
    slow_within_m: float = 0.8
    slow_db: float = 2.0
    #: a placed neighbour heard nearer than it is placed, within this [m], is kept clear of
    #: as if it were where the RSSI says, along its placed bearing (`heard_no_farther`): an
    #: alignment a quarter of a metre off puts a neighbour 0.15 m away outside the 0.25 m
    #: guard (0 or less: off)
    pull_within_m: float = 0.6
    #: the law RSSI is read by, for distances
    law: PathLoss = field(default_factory=PathLoss)


def heard_no_farther(
    own_xy: tuple[float, float], pose: tuple[float, float, float], heard_m: float, within_m: float
) -> tuple[float, float, float]:
    """A neighbour's placed ``pose`` [m, m, rad], brought along its bearing from ``own_xy`` to
    the ``heard_m`` [m] its RSSI says, when that is nearer than it is placed and within
    ``within_m`` [m]; otherwise ``pose`` as it is."""
    dx, dy = pose[0] - own_xy[0], pose[1] - own_xy[1]
    placed_m = math.hypot(dx, dy)
    if heard_m >= within_m or heard_m >= placed_m:
        return pose
    k = heard_m / placed_m
    return (own_xy[0] + dx * k, own_xy[1] + dy * k, pose[2])


class RssiTracker:
    """The RSSI of each sender's packets over the last ``config.window_ticks`` (the sender
    is a packet's second byte, `protocol.radio`), in the C kernels ``ns_rssi_*``
    (``agent/csrc/rssi.c``; their Python reference is in ``tests/reference_rssi.py``).

    It keeps each sender's packets of the window, at most ``MAX_RADIO_ITEMS`` a tick (a
    frame's most), and their sums; ticks come in non-decreasing order."""

    def __init__(self, uav: int, config: RssiNear | None = None) -> None:
        self.uav = uav
        self.config = config or RssiNear()
        cap = MAX_RADIO_ITEMS * max(self.config.window_ticks, 1)
        self._state = np.zeros(_rssi.STATE_BYTES, dtype=np.uint8)
        self._queue = np.zeros(cap * _rssi.PACKET_BYTES, dtype=np.uint8)
        _rssi.init(self._state, cap)
        self._near: tuple[int, dict[int, float]] | None = None  # the last tick's answer

    def take(self, packets: Sequence[bytes], rssi: Sequence[int], tick: int) -> None:
        """This tick's packets and their RSSI bytes (−dBm); none without a stamp for each."""
        if len(rssi) != len(packets):
            return
        _rssi.take(
            self._state, self._queue, tuple(packets), tuple(rssi), self.uav, tick,
            self.config.window_ticks,
        )  # fmt: skip
        self._near = None

    def near(self, tick: int) -> dict[int, float]:
        """``{sender: mean RSSI [dBm]}`` of the senders near by their last second's packets,
        in the order first heard."""
        if self._near is not None and self._near[0] == tick:
            return self._near[1]
        c = self.config
        out = _rssi.near(self._state, self._queue, tick, c.window_ticks, c.min_packets, c.near_dbm)
        self._near = (tick, out)
        return out


@dataclass
class Neighbour:
    """What this agent keeps of another: its last pose (its own map frame) and where the
    alignment with it stands."""

    pose: Pose | None = None
    pose_tick: int = -(10**9)
    candidate: NDArray[np.float64] | None = None  # a first fit, until a second agrees
    candidate_set: int | None = None  # the point set it came from
    tried_at: int = -(10**9)  # the tick of the last alignment attempt
    aligned_set: int | None = None  # the point set last aligned
    guess: NDArray[np.float64] | None = None  # where its new map lies, after a restart


def restarted(before: Pose, after: Pose, ticks: int, config: SwarmConfig) -> bool:
    """Whether a neighbour's pose, ``ticks`` after the last one, says it started a new map.

    Either the pose moved farther than a UAV can fly in ``ticks``, or the neighbour was
    silent (killed and restarted, out of range) and speaks again from next to the origin of
    a map — where a new map starts — while it was well away from the origin before (a frozen
    agent resumes where it stopped).
    """
    step = math.hypot(after[0] - before[0], after[1] - before[1])
    if step > config.jump_m + config.max_step_m * max(ticks, 1):
        return True
    silent = ticks > config.pose_fresh_ticks
    if not silent:
        return False
    near, turn = config.restart_near_m, config.restart_turn_rad
    at_origin = math.hypot(after[0], after[1]) < near and abs(after[2]) < turn
    turned = abs(geometry.wrap_angle_atan2(after[2] - before[2]))
    was_away = step > 2 * near or turned > 2 * turn
    return silent and at_origin and was_away


class Listener:
    """Takes in agent ``uav``'s radio packets: poses into ``neighbours``, point sets into the
    `assembler`, the transforms others hold into the chain; ``on_restart(j, tick, new_pose)``
    when neighbour ``j`` restarted its map (it replaces ``j``'s record)."""

    def __init__(
        self,
        uav: int,
        config: SwarmConfig,
        neighbours: dict[int, Neighbour],
        chain: TransformChain,
        on_restart: Callable[[int, int, Pose], None],
    ) -> None:
        self.uav = uav
        self.config = config
        self.neighbours = neighbours
        self.chain = chain
        self.on_restart = on_restart
        self.assembler = PointSetAssembler()
        self.rejected = 0  # malformed packets
        self.resets = 0  # neighbours that restarted their maps
        self._reset_at: dict[int, int] = {}
        self._fresh = config.pose_fresh_ticks
        self._jump_m = config.jump_m
        self._max_step_m = config.max_step_m

    def receive(self, packets: tuple[bytes, ...], tick: int) -> None:
        """Take in this tick's radio packets, in order; malformed ones are counted and dropped.

        Most of the traffic is poses (63 a tick for each of 64 UAVs): the C loop
        ``take_poses`` decodes each (``ns_decode_pose``) and takes the usual one itself, a
        fresh pose that moved no farther than a UAV can fly (which `restarted` would pass);
        every other packet and pose comes back to `_take_packet` and `_take_pose`.
        """
        _kernels.take_poses(
            packets if isinstance(packets, tuple) else tuple(packets), self.neighbours,
            self.uav, tick, self._fresh, self._jump_m, self._max_step_m, self._take_packet,
            self._take_pose,
        )  # fmt: skip

    def _take_packet(self, data: bytes, tick: int) -> None:
        """A packet that is not a valid pose packet: a point-set chunk, a transform, or
        malformed."""
        try:
            pkt = decode_radio(data)
        except RadioDecodeError:
            self.rejected += 1
            return
        if pkt.sender == self.uav:
            return
        if isinstance(pkt, PosePacket):  # (a pose sent as a bytes-like object, not bytes)
            self._take_pose(pkt.sender, (pkt.x_m, pkt.y_m, pkt.theta_rad), tick)
        elif isinstance(pkt, PointsChunk):
            self.neighbours.setdefault(pkt.sender, Neighbour())
            self.assembler.add(pkt)
        elif isinstance(pkt, TransformPacket):
            self.neighbours.setdefault(pkt.sender, Neighbour())
            if (
                pkt.to_id != self.uav
                and pkt.tick > self._reset_at.get(pkt.to_id, -1)
                and pkt.tick > self._reset_at.get(pkt.from_id, -1)
            ):
                # a transform another agent holds: it chains ours to agents we cannot align
                # (one into this agent's map places that agent too: the chain inverts it)
                self.chain.add(pkt.to_id, pkt.from_id, pkt.T, tick, pkt.residual_m)

    def _take_pose(self, j: int, pose: Pose, tick: int) -> None:
        nb = self.neighbours.get(j)
        if nb is None:
            nb = self.neighbours[j] = Neighbour()
        elif nb.pose is not None and restarted(nb.pose, pose, tick - nb.pose_tick, self.config):
            self.forget(j, tick, pose)
            nb = self.neighbours[j]
        nb.pose = pose
        nb.pose_tick = tick

    def forget(self, j: int, tick: int, new_pose: Pose) -> None:
        """Agent ``j`` started a new map (it restarted): align afresh; transforms others
        computed before now are stale too."""
        self.on_restart(j, tick, new_pose)
        self._reset_at[j] = tick
        self.resets += 1
