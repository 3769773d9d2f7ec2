"""What one agent knows of the others: radio traffic, map alignment and the transform chain.

The paper's "Relative localization": each agent broadcasts its pose in its own map frame
(every tick), a few dozen sparse obstacle points of its map (about once a second) and the
map transforms it holds (so that transforms chain). From another agent's points it finds,
by ICP (:func:`agent.icp.align`), the transform from that agent's map frame into its own.

Beyond the paper:

* *dynamic neighbours*: it aligns with every agent whose points it hears, round robin, one
  alignment per tick at most, not only with a predetermined neighbour; the chain
  (:class:`agent.chain.TransformChain`) composes the rest and survives a missing link;
* *confirmation*: a first alignment becomes a held transform only when a second one, from a
  later point set, agrees with it (within ``CONFIRM_M`` and ``CONFIRM_RAD``) — floor plans
  full of right angles make a single fit wrong a few percent of the time;
* *plausibility*: a searched fit that puts the neighbour within ``MIN_SEPARATION_M`` of this
  UAV or in a cell this map holds occupied, or three of its points in cells this map holds
  surely free, is dropped (`Swarm._plausible`): two UAVs cannot be there and walls cannot
  be where this UAV has flown, but an alias in a repetitive plan or a square room puts them
  there;
* *re-alignment as maps grow*: once held, a transform is refined every ``REALIGN_EVERY``
  ticks from its current value (no search), and replaced only by an accepted result close
  to it;
* *a search budget*: a full ICP search (`agent.icp.align`'s coarse grid: ~10 ms here, far
  more on the Crazyflie's STM32) spends a token of a bucket that holds ``SEARCH_BURST`` and
  refills by one every ``SEARCH_EVERY`` ticks; a neighbour whose turn finds the bucket empty
  waits for the next. No UAV of the paper mission empties it (seeds 0–9 give the same
  commands as without it); two neighbours that never share walls drain it in ~17 s and then
  share one search a second. In a swarm of dozens, every UAV hears dozens of point sets a
  second, and without the budget it searched every tick (measured: 44 % of the ticks of 32
  UAVs on ``warehouse``, 69 % of their CPU).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from agent import chain
from agent.icp import (
    align,
    count_points,
    extract_points,
    indices_to_points,
    inliers_within_reach,
    points_to_indices,
    refine_subcell,
)
from protocol import geometry
from protocol.radio import (
    PointsChunk,
    PointSetAssembler,
    PosePacket,
    RadioDecodeError,
    TransformPacket,
    decode_radio,
    encode_points,
    encode_pose,
    encode_transform,
    pose_columns,
)

POINT_SPACING_M = 0.35  # sparse points sent over the radio: spacing [m] and count
MAX_POINTS = 48
OWN_SPACING_M = 0.2  # the receiver's own points (Q) are denser: it has its whole map
OWN_MAX_POINTS = 160
POINTS_EVERY = 10  # ticks between point sets (1 s)
TRANSFORMS_EVERY = 10
ALIGN_EVERY = 10  # ticks between alignment attempts with one neighbour before it is held
SEARCH_EVERY = 10  # the search budget refills by one search every this many ticks (1 s)
SEARCH_BURST = 20  # and holds at most this many searches
REALIGN_EVERY = 50  # ticks between refinements of a held transform
_DUE_MIN = min(ALIGN_EVERY, REALIGN_EVERY)
CONFIRM_M = 0.15
CONFIRM_RAD = math.radians(3.0)
REFINE_JUMP_M = 0.3
REFINE_JUMP_RAD = math.radians(5.0)
#: rejections of a held transform's refinement that say the maps overlap too little, not that
#: the transform is wrong (agent.icp.align's reasons)
SHARED_TOO_LITTLE = ("few inliers", "low overlap", "low reverse overlap")
POSE_FRESH_TICKS = 20  # a neighbour's pose older than this (2 s) is not used
RESOLVE_EVERY = 5  # ticks between re-resolutions of the transform chain (same edges)
MIN_OWN_POINTS = 12
MIN_INLIERS = 8  # sparse sets early on are small; confirmation guards against wrong fits
LATTICE_MAX = 256  # points travel as cell indices (uint16) of a lattice of at most 256 × 256:
# twice as fine as a 100 × 100 map (5 cm for 10 cm cells), coarser than the map beyond 256


def lattice_side(size: int) -> int:
    """Side of the radio's point lattice for a ``size`` × ``size`` map."""
    return min(2 * size, LATTICE_MAX)


OCCUPIED_BELOW = 90  # a map cell darker than this is an obstacle (as the planner believes)
LAYOUT_SEARCH_M = 0.15  # search and acceptance window around the layout's transform
LAYOUT_SEARCH_RAD = math.radians(8.0)
MIN_SEPARATION_M = 0.25  # two UAVs are never closer (contact at 0.15 m, plus ICP error)
SURE_FREE = 230  # a map cell this bright is free space the map is sure of
#: a searched fit that puts this many of the other's wall points (of at most ``MAX_POINTS``)
#: in such cells is an alias: walls where this agent has flown through
IN_FREE_MAX = 3


@dataclass
class _Neighbour:
    pose: tuple[float, float, float] | None = None
    pose_tick: int = -(10**9)
    candidate: NDArray[np.float64] | None = None
    candidate_set: int | None = None
    tried_at: int = -(10**9)
    aligned_set: int | None = None
    guess: NDArray[np.float64] | None = None  # where its new map lies, after a restart


class Swarm:
    """Agent ``uav``'s view of the swarm, in its own map frame (metres, radians)."""

    def __init__(
        self,
        uav: int,
        size: int,
        cell_m: float,
        layout: Sequence[tuple[float, float, float]] | None = None,
    ) -> None:
        """``layout``: the start poses (x, y [m], yaw [rad]) of agents 0, 1, … in one frame,
        when the operator knows where each UAV was put down (see `layout_prior`)."""
        self.uav = uav
        self._layout: dict[int, tuple[float, float, float]] = (
            {k: (float(p[0]), float(p[1]), float(p[2])) for k, p in enumerate(layout)}
            if layout is not None and uav < len(layout)
            else {}
        )
        self.size = size
        self.cell_m = cell_m
        self._lat = lattice_side(size)
        self._lat_cell = size * cell_m / self._lat
        self.chain = chain.TransformChain(uav)
        self.assembler = PointSetAssembler()
        self.neighbours: dict[int, _Neighbour] = {}
        self.own_points = np.zeros((0, 2))
        self._q_points: NDArray[np.float64] | None = np.zeros((0, 2))
        self._q_grid: NDArray[np.uint8] | None = None
        self._q_enough = False
        self._set_id = 0
        self._rr = 0
        self._resolved_key: tuple[object, ...] | None = None
        self._resolved: dict[int, NDArray[np.float64]] = {}
        self._reset_at: dict[int, int] = {}
        self.resets = 0
        self._restarted = False  # this agent's map began mid-mission (see forget_layout)
        self._layout_T: dict[int, NDArray[np.float64]] | None = None  # `layout_prior`'s, kept
        self.restart_waits = 0  # searches not made: restarted, and no chain to start from
        self.replaced = 0
        self.skipped_searches = 0  # refinement misses that did not start a search
        self.searches = 0  # full ICP searches run
        self.budget_waits = 0  # turns that found the search budget empty
        self._tokens = float(SEARCH_BURST)
        self._tokens_tick: int | None = None
        self.rejected = 0
        self.alignments = 0
        self.implausible = 0  # searched fits that put the neighbour where it cannot be
        self.out_of_reach = 0  # searches skipped: too few points near the other's in the window
        self._own_pose: tuple[float, float, float] | None = None
        self._grid: NDArray[np.uint8] | None = None
        self.accepted = 0
        self.confirmed = 0

    # -- receive ---------------------------------------------------------------------------

    def receive(self, packets: tuple[bytes, ...], tick: int) -> None:
        """Take in this tick's radio packets; malformed ones are counted and dropped."""
        # most of the traffic: poses, decoded at once
        valid, senders, xs, ys, ths = pose_columns(packets)
        neighbours = self.neighbours
        me = self.uav
        hypot = math.hypot
        for data, good, j, px, py, pt in zip(packets, valid, senders, xs, ys, ths, strict=True):
            if good:
                if j == me:
                    continue
                # the usual case inline (63 a tick for each of 64 UAVs): a fresh pose that
                # moved no farther than a UAV can fly, which `_restarted` would pass
                nb = neighbours.get(j)
                if nb is not None:
                    last = nb.pose
                    if last is not None:
                        ticks = tick - nb.pose_tick
                        if (
                            0 < ticks <= POSE_FRESH_TICKS
                            and hypot(px - last[0], py - last[1]) <= JUMP_M + MAX_STEP_M * ticks
                        ):
                            nb.pose, nb.pose_tick = (px, py, pt), tick
                            continue
                self._take_pose(j, (px, py, pt), tick)
                continue
            try:
                pkt = decode_radio(data)
            except RadioDecodeError:
                self.rejected += 1
                continue
            if pkt.sender == self.uav:
                continue
            if isinstance(pkt, PosePacket):  # (pose_columns took every valid one)
                self._take_pose(pkt.sender, (pkt.x_m, pkt.y_m, pkt.theta_rad), tick)
            elif isinstance(pkt, PointsChunk):
                self.neighbours.setdefault(pkt.sender, _Neighbour())
                self.assembler.add(pkt)
            elif isinstance(pkt, TransformPacket):
                self.neighbours.setdefault(pkt.sender, _Neighbour())
                if (
                    pkt.to_id != self.uav
                    and pkt.tick > self._reset_at.get(pkt.to_id, -1)
                    and pkt.tick > self._reset_at.get(pkt.from_id, -1)
                ):
                    # a transform another agent holds: it chains ours to agents we cannot
                    # align (one into this agent's map places that agent too: the chain
                    # inverts it)
                    self.chain.add(pkt.to_id, pkt.from_id, pkt.T, tick, pkt.residual_m)

    def _take_pose(self, j: int, pose: tuple[float, float, float], tick: int) -> None:
        nb = self.neighbours.get(j)
        if nb is None:
            nb = self.neighbours[j] = _Neighbour()
        elif nb.pose is not None and _restarted(nb.pose, pose, tick - nb.pose_tick):
            self._forget(j, tick, pose)
            nb = self.neighbours[j]
        nb.pose = pose
        nb.pose_tick = tick

    def _forget(self, j: int, tick: int, new_pose: tuple[float, float, float]) -> None:
        """Agent ``j`` started a new map (it restarted): drop every transform to its old one
        and align afresh; transforms others computed before now are stale too.

        A restarted agent starts its new map where it is, so its last known place in this
        map composed with its new pose is where its new map lies: the first alignment
        searches around that guess.
        """
        old = self.neighbours.get(j)
        T = self._resolve_all(tick).get(j)
        last = None
        if T is not None and old is not None and old.pose is not None:
            # its last known pose, however old: a UAV whose agent died hovers where it was
            last = geometry.apply_poses_each(T[None, :], np.asarray([old.pose]))[0]
        self.chain.forget_agent(j)
        self._layout.pop(j, None)  # its new map starts where it restarted, not where it began
        self._layout_T = None
        self.neighbours[j] = _Neighbour()
        if last is not None:
            self.neighbours[j].guess = geometry.compose(np.asarray(last), geometry.invert(new_pose))
        self._reset_at[j] = tick
        self.resets += 1

    # -- align -----------------------------------------------------------------------------

    def update_own_points(self, grid: NDArray[np.uint8]) -> None:
        """Re-extract this agent's sparse points (sent); its denser ones (the ICP target)
        are extracted from a copy of this map when an alignment first needs them
        (`_targets`): most map updates see none."""
        sparse = extract_points(
            grid, self.cell_m, POINT_SPACING_M, occupied_below=OCCUPIED_BELOW, max_points=MAX_POINTS
        )
        self._grid = grid
        self.own_points = refine_subcell(sparse, grid, self.cell_m)
        self._q_points = None
        self._q_grid = grid.copy()
        # whether there are enough: the first MIN_OWN_POINTS points of the walk at the
        # dense spacing. `extract_points` widens that spacing only when the walk finds more
        # than OWN_MAX_POINTS, and 1.25 times the spacing still keeps more than a 12th of
        # them (disks of half the old spacing packed in a disk 1.75 times it): the same
        # answer as counting the points extracted
        self._q_enough = (
            count_points(grid, self.cell_m, OWN_SPACING_M, OCCUPIED_BELOW, MIN_OWN_POINTS)
            >= MIN_OWN_POINTS
        )

    def _targets(self) -> NDArray[np.float64]:
        """This agent's dense points of its last `update_own_points` map (ICP's Q)."""
        if self._q_points is None:
            g = self._q_grid
            assert g is not None
            dense = extract_points(
                g,
                self.cell_m,
                OWN_SPACING_M,
                occupied_below=OCCUPIED_BELOW,
                max_points=OWN_MAX_POINTS,
            )
            self._q_points = refine_subcell(dense, g, self.cell_m)
            self._q_grid = None
        return self._q_points

    def _has_targets(self) -> bool:
        if self._q_points is not None:
            return len(self._q_points) >= MIN_OWN_POINTS
        return self._q_enough

    def align_one(self, tick: int) -> None:
        """At most one ICP per tick: the neighbour whose turn it is, if it is due."""
        senders = [s for s in self.assembler.senders() if s != self.uav]
        if not senders or not self._has_targets():
            return
        self._refill(tick)
        assembler, neighbours = self.assembler, self.neighbours
        for k in range(len(senders)):
            j = senders[(self._rr + k) % len(senders)]
            nb = neighbours.get(j)
            if nb is None:
                nb = neighbours[j] = _Neighbour()
            # the cheap tests first (most senders, most ticks: not due)
            since = tick - nb.tried_at
            if since < _DUE_MIN:
                continue
            set_id = assembler.set_id(j)
            if set_id == nb.aligned_set:
                continue
            held = self.chain.direct(self.uav, j)
            if since < (REALIGN_EVERY if held is not None else ALIGN_EVERY):
                continue
            if held is None and self._tokens < 1.0:
                self.budget_waits += 1  # its turn needs a search: the next tick's turn
                continue
            cells = self.assembler.cells(j)
            if len(cells) < MIN_OWN_POINTS:
                continue
            self._rr = (self._rr + k + 1) % len(senders)
            nb.tried_at = tick
            nb.aligned_set = set_id
            P = indices_to_points(np.asarray(cells, dtype=np.int64), self._lat, self._lat_cell)
            self._align(j, nb, P, held.T if held is not None else None, tick, set_id)
            return

    def _refill(self, tick: int) -> None:
        """Refill the search budget for the ticks since the last call."""
        if self._tokens_tick is not None:
            gained = (tick - self._tokens_tick) / SEARCH_EVERY
            self._tokens = min(float(SEARCH_BURST), self._tokens + gained)
        self._tokens_tick = tick

    def _search_token(self) -> bool:
        """Spend one search from the budget, if there is one."""
        if self._tokens < 1.0:
            self.budget_waits += 1
            return False
        self._tokens -= 1.0
        self.searches += 1
        return True

    def _align(
        self,
        j: int,
        nb: _Neighbour,
        P: NDArray[np.float64],
        held: NDArray[np.float64] | None,
        tick: int,
        set_id: int | None,
    ) -> None:
        self.alignments += 1
        prior = self.layout_prior(j)
        if held is not None:
            a = align(
                P, self._targets(), held, search_xy_m=0.0, search_theta=0.0, min_inliers=MIN_INLIERS
            )
            # refinements along a weakly constrained direction (a corridor, an aisle) creep:
            # with a layout they stay within its window
            if (
                a.accepted
                and _in_window(a.T, prior)
                and _close(a.T, held, REFINE_JUMP_M, REFINE_JUMP_RAD)
            ):
                self.accepted += 1
                self.chain.add(self.uav, j, a.T, tick, a.residual_m)
                return
            if a.reason in SHARED_TOO_LITTLE and _close(a.T, held, REFINE_JUMP_M, REFINE_JUMP_RAD):
                # the held transform still fits what the two maps share; they share too little
                # to confirm it (the other flies where this one has not mapped): a search
                # cannot do better, and its aliases could replace a good transform
                self.skipped_searches += 1
                return
            # a miss: search again around the held transform; two agreeing results elsewhere
            # replace it (the link went stale), and until then it stays in use
        init = held if held is not None else nb.guess
        if init is None:
            init = self.chain.resolve(self.uav, j, tick)
        if init is None and prior is None and self._restarted:
            self.restart_waits += 1
            return
        if not self._search_token():
            return
        if prior is None:
            a = align(
                P,
                self._targets(),
                init if init is not None else geometry.identity(),
                min_inliers=MIN_INLIERS,
            )
        else:  # around where the layout says: a small window
            reach = inliers_within_reach(
                P, self._targets(), prior, LAYOUT_SEARCH_M, LAYOUT_SEARCH_RAD
            )
            if reach < MIN_INLIERS:  # the two have not mapped the same walls near there yet
                self.out_of_reach += 1
                return
            a = align(
                P,
                self._targets(),
                prior,
                search_xy_m=LAYOUT_SEARCH_M,
                search_theta=LAYOUT_SEARCH_RAD,
                min_inliers=MIN_INLIERS,
            )
        if not a.accepted:
            return
        if not _in_window(a.T, prior):
            self.implausible += 1  # it slid along a corridor, off the placement
            return
        if not self._plausible(a.T, nb, tick, P):
            self.implausible += 1
            return
        self.accepted += 1
        if (
            nb.candidate is not None
            and nb.candidate_set != set_id
            and _close(a.T, nb.candidate, CONFIRM_M, CONFIRM_RAD)
        ):
            self.confirmed += 1
            if held is not None and not _close(a.T, held, REFINE_JUMP_M, REFINE_JUMP_RAD):
                self.replaced += 1
            self.chain.add(self.uav, j, a.T, tick, a.residual_m)
            nb.candidate = None
            nb.guess = None
        else:
            nb.candidate = np.asarray(a.T, dtype=np.float64)
            nb.candidate_set = set_id

    def layout_prior(self, j: int) -> NDArray[np.float64] | None:
        """``T_self<-j`` from the start layout, if both maps still start there.

        Without a layout the first search starts at the identity and covers ±1.2 m, ±36°: it
        can only find neighbours that started that close (the paper's swarm takes off from
        one spot). Spread over a floor plan, as ``warehouse``'s 64 UAVs are, the operator
        knows where each was put down (Crazyswarm lists every Crazyflie's initial position):
        the search starts there and covers ``LAYOUT_SEARCH_M``, ``LAYOUT_SEARCH_RAD``
        (placement error), which is also ~70 times less work; a transform outside that window is
        never kept (along an aisle, fits and their refinements slide).
        """
        own, other = self._layout.get(self.uav), self._layout.get(j)
        if own is None or other is None:
            return None
        return geometry.compose(geometry.invert(np.asarray(own)), np.asarray(other))

    def forget_layout(self) -> None:
        """This agent's map no longer starts at its layout pose (it restarted mid-mission).

        Its new map bears no relation to the identity with anyone's: it searches only from
        where the chain places a neighbour (the others, who knew where it was, place it
        first), never from the identity, where the 180° alias of a symmetric plan can lie
        closer than the truth (two_rooms, restarts facing 133-135° from the start)."""
        self._layout.clear()
        self._layout_T = None
        self._restarted = True

    def in_layout(self) -> dict[int, NDArray[np.float64]]:
        """`layout_prior` of every other agent of the layout (empty without one): where the
        operator's layout places each in this map while ICP has not yet."""
        if self._layout_T is None:
            priors = ((j, self.layout_prior(j)) for j in self._layout if j != self.uav)
            self._layout_T = {j: T for j, T in priors if T is not None}
        return self._layout_T

    def _plausible(
        self, T: NDArray[np.float64], nb: _Neighbour, tick: int, P: NDArray[np.float64]
    ) -> bool:
        """Whether ``T`` puts the neighbour (its fresh pose, through ``T``) where a UAV can be:
        farther than ``MIN_SEPARATION_M`` from this one and not in a cell this map holds
        occupied; and its points ``P`` (its frame [m]) where walls can be: fewer than
        ``IN_FREE_MAX`` of them in cells this map holds surely free (``SURE_FREE``).

        A search fits the neighbour's points wherever they look like this agent's walls; in a
        repetitive plan (``warehouse``'s aisles) two UAVs that see the same shelving from
        different aisles fit at the identity: measured, 64 UAVs, 30 s, 55 of the 81 direct
        transforms held were such aliases, off by their start distance (0.6–13 m), and the
        chain handed them on to everyone (median error 5.2 m over 1,655 pairs). An alias at
        the identity puts the neighbour on top of this UAV.

        Square rooms alias by a quarter turn: in ``two_rooms`` (3.6 × 4 m rooms) an agent
        restarted mid-mission was placed 90.8° and 0.9 m off by a fit that passed every other
        check, and held so to the end (in-process, seed 5, killed at 40 s, restarted at 60 s).
        That fit put 3 of 22 and then 4 of 30 of the points in surely free cells, and a
        one-room shift (3.55 m, seed 11) 3 of 35; of 61 correct fits in six such runs, 60 put
        none there and one a single point.
        """
        g = self._grid
        if g is not None and len(P):
            Q = geometry.apply_points(T, P)
            rows = np.floor(Q[:, 1] / self.cell_m + self.size / 2).astype(np.int64)
            cols = np.floor(Q[:, 0] / self.cell_m + self.size / 2).astype(np.int64)
            on_map = (rows >= 0) & (rows < self.size) & (cols >= 0) & (cols < self.size)
            in_free = int((g[rows[on_map], cols[on_map]] >= SURE_FREE).sum())
            if in_free >= IN_FREE_MAX:
                return False
        if nb.pose is None or tick - nb.pose_tick > POSE_FRESH_TICKS or self._own_pose is None:
            return True  # nothing to check against
        x, y, _ = geometry.as_tuple(geometry.compose(T, np.asarray(nb.pose)))
        if math.hypot(x - self._own_pose[0], y - self._own_pose[1]) < MIN_SEPARATION_M:
            return False
        if g is None:
            return True
        row = math.floor(y / self.cell_m + self.size / 2)
        col = math.floor(x / self.cell_m + self.size / 2)
        inside = 0 <= row < self.size and 0 <= col < self.size
        return not (inside and int(g[row, col]) < OCCUPIED_BELOW)

    # -- use -------------------------------------------------------------------------------

    def others(self, tick: int) -> dict[int, tuple[float, float, float]]:
        """Where the others are, in this agent's map frame: fresh poses with a known transform,
        or, while ICP has not placed an agent of the start layout, through `layout_prior`."""
        resolved = self._resolve_all(tick)
        layout = self.in_layout()
        ids: list[int] = []
        Ts: list[NDArray[np.float64]] = []
        poses: list[tuple[float, float, float]] = []
        for j, nb in self.neighbours.items():
            if nb.pose is None or tick - nb.pose_tick > POSE_FRESH_TICKS:
                continue
            T = resolved.get(j)
            if T is None:
                T = layout.get(j)
                if T is None:
                    continue
            ids.append(j)
            Ts.append(T)
            poses.append(nb.pose)
        if not ids:
            return {}
        placed = geometry.apply_poses_each(np.asarray(Ts), np.asarray(poses)).tolist()
        return {j: (p[0], p[1], p[2]) for j, p in zip(ids, placed, strict=True)}

    def transforms(self, tick: int) -> dict[int, NDArray[np.float64]]:
        """Every transform T_self<-j this agent can compose, direct or chained."""
        return {j: T for j, T in self._resolve_all(tick).items() if j != self.uav}

    def _resolve_all(self, tick: int) -> dict[int, NDArray[np.float64]]:
        """The chain's answers, computed once per set of edges and ``RESOLVE_EVERY`` ticks
        (only the ages of the edges change in between, and they weigh a path's cost slowly)."""
        key = (tick // RESOLVE_EVERY, self.chain.version)
        if key != self._resolved_key:
            self._resolved_key = key
            self._resolved = self.chain.resolve_all(self.uav, tick)
        return self._resolved

    # -- transmit --------------------------------------------------------------------------

    def outgoing(self, tick: int, pose: tuple[float, float, float]) -> list[bytes]:
        """This tick's packets: pose always; points and held transforms once a second."""
        self._own_pose = pose
        out = [encode_pose(PosePacket.from_si(self.uav, tick, *pose))]
        phase = tick + self.uav
        if phase % POINTS_EVERY == 0 and len(self.own_points) >= MIN_OWN_POINTS:
            self._set_id = (self._set_id + 1) % 256
            cells = points_to_indices(self.own_points, self._lat, self._lat_cell)
            out += encode_points(self.uav, self._set_id, [int(c) for c in cells])
        if phase % TRANSFORMS_EVERY == TRANSFORMS_EVERY // 2:
            for e in self.chain.edges():
                if e.to == self.uav:
                    x, y, th = geometry.as_tuple(e.T)
                    pkt = TransformPacket.from_si(
                        self.uav, tick, e.frm, e.to, x, y, th, e.residual_m, 1.0
                    )
                    out.append(encode_transform(pkt))
        return out

    def state_bytes(self) -> int:
        """Bytes on the UAV: point sets (2 B a cell), neighbours' poses, the chain's edges."""
        held = sum(self.assembler.n_cells(s) for s in self.assembler.senders())
        return int(
            2 * (len(self.own_points) + held)
            + 16 * len(self.neighbours)
            + 24 * len(self.chain.edges())
        )


JUMP_M = 0.5  # a neighbour's pose that moves this much more than a UAV can fly restarted
MAX_STEP_M = 0.05  # its map; a UAV flies at most 0.5 m/s: 5 cm a tick
RESTART_NEAR_M = 0.3  # a silent neighbour that speaks again this close to a map's origin
RESTART_TURN = math.radians(10.0)  # (and heading) than it was


def _restarted(
    before: tuple[float, float, float], after: tuple[float, float, float], ticks: int
) -> bool:
    """Whether a neighbour's pose says it started a new map.

    Either the pose moved farther than a UAV can fly in ``ticks``, or the neighbour was
    silent (killed and restarted, out of range) and speaks again from next to the origin of
    a map — where a new map starts — while it was well away from the origin before (a frozen
    agent resumes where it stopped).
    """
    step = math.hypot(after[0] - before[0], after[1] - before[1])
    if step > JUMP_M + MAX_STEP_M * max(ticks, 1):
        return True
    silent = ticks > POSE_FRESH_TICKS
    if not silent:
        return False
    at_origin = math.hypot(after[0], after[1]) < RESTART_NEAR_M and abs(after[2]) < RESTART_TURN
    turned = abs(math.atan2(math.sin(after[2] - before[2]), math.cos(after[2] - before[2])))
    was_away = step > 2 * RESTART_NEAR_M or turned > 2 * RESTART_TURN
    return silent and at_origin and was_away


def _in_window(T: NDArray[np.float64], prior: NDArray[np.float64] | None) -> bool:
    """Whether ``T`` lies within the layout's window around ``prior`` (always, without one)."""
    return prior is None or _close(T, prior, LAYOUT_SEARCH_M, LAYOUT_SEARCH_RAD)


def _close(a: NDArray[np.float64], b: NDArray[np.float64], dist_m: float, rad: float) -> bool:
    da = math.atan2(math.sin(a[2] - b[2]), math.cos(a[2] - b[2]))
    return math.hypot(a[0] - b[0], a[1] - b[1]) <= dist_m and abs(da) <= rad
