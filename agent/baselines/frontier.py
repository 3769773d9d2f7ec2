"""Frontier-based exploration (Yamauchi 1997) on the onboard interface: fly to the nearest
frontier of the own SLAM map.

Per tick the UAV maps with the paper's tinySLAM on four beams (`agent.slam.FourBeamSlam`)
and, every ``replan_s`` or when its goal is reached or gone:

1. the map's *traversable* cells: believed free, farther than ``inflate_m`` from a believed
   wall (and reached from the UAV's cell through them);
2. its *frontier* cells: traversable cells beside unknown ones (within ``beside_cells``), in
   8-connected regions of at least ``min_region_cells``;
3. the goal: the frontier cell nearest by path (`agent.grid.path_lengths`), leaving out
   regions within ``claimed_m`` of a goal another UAV broadcast (the multi-robot form:
   robots share where they go) and goals given up on (not reached in ``goal_timeout_s``).

It steers at a point ``lookahead_m`` along the shortest path (`agent.grid.descend`) while
turning at ``yaw_rate_rps`` (four beams map only while they sweep), each beam closer than
``lrf_threshold_m`` pushing it away (`agent.avoidance.lrf_avoidance`). It broadcasts its
position and goal every ``broadcast_every`` ticks in an 11-byte packet. Without a start
layout (``--known-starts``) it takes the others' map frames for its own: the UAVs start
close together, so their goals are off by the distance between their starts.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from agent import grid as gr
from agent.avoidance import lrf_avoidance
from agent.interface import OnboardConfig
from agent.onboard import ranges_m
from agent.slam import FourBeamSlam, SlamConfig
from protocol.geometry import MapFrame, compose, invert
from protocol.messages import SensorFrame, Setpoint, Telemetry

PACKET = struct.Struct("<2sBhhhh")  # tag, sender, x, y, goal x, goal y [cm]
TAG = b"YF"
NO_GOAL = -32768


@dataclass(frozen=True)
class FrontierConfig:
    free_threshold: int = 180  # a cell at least this is believed free (0 wall … 255 free)
    occupied_threshold: int = 115  # at most this: a wall
    unknown_lo: int = 110  # an unknown cell lies in [lo, hi]
    unknown_hi: int = 150
    inflate_m: float = 0.25
    #: a traversable cell with an unknown one this near (cells) is a frontier: between the
    #: free and the unknown values the map holds a band of cells it believes neither
    beside_cells: int = 2
    min_region_cells: int = 4
    replan_s: float = 1.0
    reached_m: float = 0.3
    goal_timeout_s: float = 25.0
    forget_m: float = 0.4  # around a goal given up on, no goal again
    claimed_m: float = 1.0
    speed_mps: float = 0.3
    lookahead_m: float = 0.4
    yaw_rate_rps: float = 0.6
    start_turn_s: float = 4.0  # turn on the spot first: the beams map all round
    lrf_threshold_m: float = 0.35
    lrf_gain: float = 1.5
    broadcast_every: int = 5
    heard_for_s: float = 5.0  # another UAV's goal counts this long after its last packet


@dataclass
class Heard:
    t_s: float
    xy: tuple[float, float]
    goal: tuple[float, float] | None


@dataclass
class FrontierOnboard:
    """The onboard (``--onboard frontier``)."""

    uav: int
    seed: int
    config: OnboardConfig = field(default_factory=OnboardConfig)
    p: FrontierConfig = field(default_factory=FrontierConfig)

    def __post_init__(self) -> None:
        c = self.config
        self.frame = MapFrame(c.map_size, c.cell_m)
        slam = replace(SlamConfig(), frame=self.frame)
        self.slam = FourBeamSlam(slam, seed=int(self.seed) * 1000 + self.uav)
        self.pose = (0.0, 0.0, 0.0)
        self.goal: tuple[float, float] | None = None
        self.path: NDArray[np.float64] | None = None  # the path's cell centres, UAV first
        self.goal_since = 0.0
        self.planned_at = -math.inf
        self.forgotten = np.zeros((c.map_size, c.map_size), dtype=bool)
        self.heard: dict[int, Heard] = {}
        self.radio_sent = self.radio_bytes = self.radio_received = 0
        r = math.ceil(self.p.inflate_m / c.cell_m)
        dr, dc = np.mgrid[-r : r + 1, -r : r + 1]
        keep = np.hypot(dr, dc) * c.cell_m <= self.p.inflate_m
        self._disk = list(zip(dr[keep].tolist(), dc[keep].tolist(), strict=True))
        c_ = self.frame.centres()
        self._gx, self._gy = np.meshgrid(c_, c_)

    # -- the interface ------------------------------------------------------------------------

    def tick(self, frame: SensorFrame) -> tuple[Setpoint, Telemetry | None]:
        sp = self.decide(frame)
        return sp, self.finish(frame)

    def decide(self, frame: SensorFrame) -> Setpoint:
        beams = ranges_m(frame.ranges_mm)
        self._receive(frame)
        seen = np.where(np.isfinite(beams), beams, np.nan)
        self.pose = self.slam.localise(seen, frame.est)
        p = self.p
        if frame.t_s < p.start_turn_s:
            vx, vy, yaw_rate = 0.0, 0.0, p.yaw_rate_rps
        else:
            vx, vy = self._steer(frame.t_s)
            yaw_rate = p.yaw_rate_rps
        push = lrf_avoidance(beams, p.lrf_threshold_m, p.lrf_gain)
        radio = self._outgoing(frame.tick)
        return Setpoint(
            frame.tick, self.uav, vx + float(push[0]), vy + float(push[1]), yaw_rate, radio
        )

    def finish(self, frame: SensorFrame) -> Telemetry | None:
        self.slam.integrate()
        if frame.tick % 2:
            return None
        with_map = (frame.tick + self.uav) % 10 == 0
        others = tuple((float(j), h.xy[0], h.xy[1], 0.0) for j, h in sorted(self.heard.items()))
        return Telemetry(
            tick=frame.tick,
            uav=self.uav,
            pose=self.pose,
            others=others,
            slam_map=self.slam.grid.tobytes() if with_map else None,
            map_size=self.config.map_size,
            cell_m=self.config.cell_m,
            state_bytes=self.slam.state_bytes() + self.forgotten.size // 8 + 64,
            radio_packets_sent=self.radio_sent,
            radio_bytes_sent=self.radio_bytes,
            radio_packets_received=self.radio_received,
            target=self.goal,
            map_offset=self.slam.offset,
        )

    # -- steering -----------------------------------------------------------------------------

    def _steer(self, t_s: float) -> tuple[float, float]:
        """The body-frame velocity toward the goal, re-planned when due."""
        p = self.p
        x, y, th = self.pose
        reached = self.goal is not None and math.dist(self.goal, (x, y)) < p.reached_m
        if self.goal is not None and t_s - self.goal_since > p.goal_timeout_s:
            self.forgotten |= np.hypot(self._gx - self.goal[0], self._gy - self.goal[1]) <= (
                p.forget_m
            )
            reached = True
        if reached or t_s - self.planned_at >= p.replan_s:
            self._plan(t_s)
        if self.path is None or len(self.path) == 0:
            return 0.0, 0.0
        d = np.hypot(self.path[:, 0] - x, self.path[:, 1] - y)
        ahead = self.path[int(np.argmin(d)) :]
        far = np.nonzero(np.hypot(ahead[:, 0] - x, ahead[:, 1] - y) >= p.lookahead_m)[0]
        aim = ahead[far[0]] if len(far) else ahead[-1]
        wx, wy = float(aim[0]) - x, float(aim[1]) - y
        dist = math.hypot(wx, wy)
        if dist < 1e-6:
            return 0.0, 0.0
        speed = p.speed_mps * min(1.0, dist / p.lookahead_m)
        wx, wy = wx / dist * speed, wy / dist * speed
        c, s = math.cos(th), math.sin(th)
        return c * wx + s * wy, -s * wx + c * wy

    def _plan(self, t_s: float) -> None:
        """Steps 1-3 of the module docstring: the goal and the path to it."""
        self.planned_at = t_s
        grid = self.slam.grid
        p, frame = self.p, self.frame
        # 1. traversable, reached from the UAV
        free = grid >= p.free_threshold
        trav = free & ~self._inflated(grid <= p.occupied_threshold)
        start = self._nearest(trav, self.pose[0], self.pose[1])
        if start is None:
            self.goal, self.path = None, None
            return
        lengths = gr.path_lengths(trav, start)
        # 2. frontier regions
        unknown = (grid >= p.unknown_lo) & (grid <= p.unknown_hi)
        front = np.isfinite(lengths) & _beside(unknown, p.beside_cells) & ~self.forgotten
        labels, count = gr.label(front, 8)
        sizes = np.bincount(labels.ravel(), minlength=count + 1)
        front &= sizes[labels] >= p.min_region_cells
        front &= ~self._claimed(labels, t_s)
        # 3. the nearest
        if not front.any():
            self.goal, self.path = None, None
            return
        cost = np.where(front, lengths, np.inf)
        r, c = np.unravel_index(int(np.argmin(cost)), cost.shape)
        goal = frame.centre_of(int(r), int(c))
        if self.goal is None or math.dist(goal, self.goal) > p.reached_m:
            self.goal_since = t_s
        self.goal = (float(goal[0]), float(goal[1]))
        cells = gr.descend(trav, lengths, (int(r), int(c)))[::-1]
        self.path = np.array([frame.centre_of(a, b) for a, b in cells], dtype=np.float64)

    def _inflated(self, walls: NDArray[np.bool_]) -> NDArray[np.bool_]:
        out = walls.copy()
        n = walls.shape[0]
        for dr, dc in self._disk:
            src = walls[max(0, -dr) : n - max(0, dr), max(0, -dc) : n - max(0, dc)]
            out[max(0, dr) : n - max(0, -dr), max(0, dc) : n - max(0, -dc)] |= src
        return out

    def _nearest(self, mask: NDArray[np.bool_], x: float, y: float) -> tuple[int, int] | None:
        """The mask's cell nearest (x, y), within ``inflate_m`` and a half."""
        d = np.hypot(self._gx - x, self._gy - y)
        d = np.where(mask, d, np.inf)
        k = int(np.argmin(d))
        if not np.isfinite(d.flat[k]) or d.flat[k] > 1.5 * self.p.inflate_m + self.frame.cell_m:
            return None
        r, c = np.unravel_index(k, d.shape)
        return int(r), int(c)

    def _claimed(self, labels: NDArray[np.int32], t_s: float) -> NDArray[np.bool_]:
        """The frontier regions with a cell within ``claimed_m`` of another UAV's goal."""
        out = np.zeros(labels.shape, dtype=bool)
        for h in self.heard.values():
            if h.goal is None or t_s - h.t_s > self.p.heard_for_s:
                continue
            near = np.hypot(self._gx - h.goal[0], self._gy - h.goal[1]) <= self.p.claimed_m
            hit = np.unique(labels[near & (labels > 0)])
            out |= np.isin(labels, hit)
        return out

    # -- radio --------------------------------------------------------------------------------

    def _outgoing(self, tick: int) -> tuple[bytes, ...]:
        if tick % self.p.broadcast_every != self.uav % self.p.broadcast_every:
            return ()
        gx, gy = (round(v * 100) for v in self.goal) if self.goal is not None else (NO_GOAL,) * 2
        x, y = (round(v * 100) for v in self.pose[:2])
        pkt = PACKET.pack(TAG, self.uav, _i16(x), _i16(y), _i16(gx), _i16(gy))
        self.radio_sent += 1
        self.radio_bytes += len(pkt)
        return (pkt,)

    def _receive(self, frame: SensorFrame) -> None:
        self.radio_received += len(frame.radio)
        layout = self.config.layout
        for pkt in frame.radio:
            if len(pkt) != PACKET.size or pkt[:2] != TAG:
                continue
            _, j, x, y, gx, gy = PACKET.unpack(pkt)
            xy = self._into_mine(j, x / 100.0, y / 100.0, layout)
            goal = None if gx == NO_GOAL else self._into_mine(j, gx / 100.0, gy / 100.0, layout)
            self.heard[j] = Heard(frame.t_s, xy, goal)

    def _into_mine(
        self, j: int, x: float, y: float, layout: tuple[tuple[float, float, float], ...] | None
    ) -> tuple[float, float]:
        """A point of UAV ``j``'s map frame in this UAV's (the same without a layout)."""
        if layout is None or j >= len(layout) or self.uav >= len(layout):
            return x, y
        mine = np.array(layout[self.uav], dtype=np.float64)
        theirs = np.array(layout[j], dtype=np.float64)
        T = compose(invert(mine), theirs)
        c, s = math.cos(T[2]), math.sin(T[2])
        return float(T[0] + c * x - s * y), float(T[1] + s * x + c * y)


def _beside(mask: NDArray[np.bool_], reach: int) -> NDArray[np.bool_]:
    """Cells with a cell of ``mask`` within ``reach`` cells (a square)."""
    out = np.zeros_like(mask)
    n, m = mask.shape
    for dr in range(-reach, reach + 1):
        for dc in range(-reach, reach + 1):
            if dr or dc:
                src = mask[max(0, -dr) : n - max(0, dr), max(0, -dc) : m - max(0, dc)]
                out[max(0, dr) : n - max(0, -dr), max(0, dc) : m - max(0, -dc)] |= src
    return out


def _i16(v: int) -> int:
    return max(-32767, min(32767, v))
