"""When one agent aligns with which neighbour, and which results it keeps.

Beyond the paper's one predetermined neighbour:

* *dynamic neighbours*: it aligns with every agent whose points it hears, round robin, one
  alignment per tick at most;
* *confirmation*: a first alignment becomes a held transform only when a second one, from a
  later point set, agrees with it (``confirm_m``, ``confirm_rad``): floor plans full of right
  angles make a single fit wrong a few percent of the time;
* *plausibility*: a searched fit must put the neighbour and its walls where they can be
  (:meth:`agent.placement.Placement.plausible`);
* *re-alignment as maps grow*: once held, a transform is refined every ``realign_every``
  ticks from its current value (no search), and replaced only by an accepted result close
  to it;
* *a search budget* (:class:`SearchBudget`): in a swarm of dozens every UAV hears dozens of
  point sets a second, and a full ICP search (far slower on the Crazyflie's STM32 than a
  refinement) cannot run for each.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from agent.acceptance import SHARED_TOO_LITTLE, inliers_within_reach
from agent.alignment import Alignment
from agent.icp import align
from agent.neighbours import Neighbour
from agent.own_points import OwnPoints
from agent.placement import Placement, close
from agent.swarm_config import SwarmConfig
from protocol import geometry
from protocol.radio import PointSetAssembler

FloatArray = NDArray[np.float64]


class SearchBudget:
    """A bucket of full ICP searches: it holds ``search_burst`` and refills by one every
    ``search_every`` ticks, on the ticks where (tick + ``phase``) is a multiple of it (each
    UAV its own phase: a swarm whose bursts ran out together would search on the same
    ticks ever after)."""

    def __init__(self, config: SwarmConfig, phase: int = 0) -> None:
        self.config = config
        self.phase = phase
        self.tokens = float(config.search_burst)
        self._tick: int | None = None

    def refill(self, tick: int) -> None:
        """Refill the budget for the ticks since the last call."""
        every, phase = self.config.search_every, self.phase
        if self._tick is not None:
            gained = (tick + phase) // every - (self._tick + phase) // every
            self.tokens = min(float(self.config.search_burst), self.tokens + gained)
        self._tick = tick

    def spend(self) -> bool:
        """Spend one search, if there is one."""
        if self.tokens < 1.0:
            return False
        self.tokens -= 1.0
        return True


class Aligner:
    """Agent ``placement.uav``'s alignments with its ``neighbours`` (heard via ``assembler``)."""

    def __init__(
        self,
        config: SwarmConfig,
        placement: Placement,
        neighbours: dict[int, Neighbour],
        assembler: PointSetAssembler,
    ) -> None:
        self.config = config
        self.placement = placement
        self.uav = placement.uav
        self.chain = placement.chain
        self.neighbours = neighbours
        self.assembler = assembler
        self.points = OwnPoints(placement.frame, config)
        self.budget = SearchBudget(config, phase=self.uav)
        self._refine_cfg = replace(config.align, search_xy_m=0.0, search_theta_rad=0.0)
        self._layout_cfg = replace(
            config.align,
            search_xy_m=config.layout_search_m,
            search_theta_rad=config.layout_search_rad,
        )
        self._due_min = min(config.align_every, config.realign_every)
        self._heard: Sequence[int] = ()
        self._senders: list[int] = []  # the senders heard but this agent
        self._rr = 0
        self.searches = 0  # full ICP searches run
        self.budget_waits = 0  # turns that found the search budget empty
        self.skipped_searches = 0  # refinement misses that did not start a search
        self.restart_waits = 0  # searches not made: restarted, and no chain to start from
        self.implausible = 0  # searched fits that put the neighbour where it cannot be

    def update_own_points(self, grid: NDArray[np.uint8]) -> None:
        """Re-extract this agent's points from its map ``grid``."""
        self.points.update(grid)
        self.placement.grid = grid

    # -- scheduling ------------------------------------------------------------------------

    def align_one(self, tick: int) -> None:
        """At most one ICP per tick: the neighbour whose turn it is, if it is due."""
        heard = self.assembler.senders()
        if heard is not self._heard:  # (the assembler keeps one tuple until a sender is new)
            self._heard = heard
            self._senders = [s for s in heard if s != self.uav]
        senders = self._senders
        if not senders or not self.points.has_targets():
            return
        self.budget.refill(tick)
        n, due_min, neighbours = len(senders), self._due_min, self.neighbours
        for k in range(n):
            j = senders[(self._rr + k) % n]
            nb = neighbours.get(j)
            if nb is None:
                nb = neighbours[j] = Neighbour()
            elif tick - nb.tried_at < due_min:  # `_due`'s first test, without the call
                continue
            due = self._due(j, nb, tick)
            if due is None:
                continue
            set_id, held, cells = due
            self._rr = (self._rr + k + 1) % n
            nb.tried_at = tick
            nb.aligned_set = set_id
            self.align_with(j, nb, self.points.points_of(cells), held, tick, set_id)
            return

    def _due(
        self, j: int, nb: Neighbour, tick: int
    ) -> tuple[int | None, FloatArray | None, list[int]] | None:
        """``(set id, held transform, cells)`` when neighbour ``j`` is due an alignment."""
        # the cheap tests first (most senders, most ticks: not due)
        since = tick - nb.tried_at
        if since < self._due_min:
            return None
        set_id = self.assembler.set_id(j)
        if set_id == nb.aligned_set:
            return None
        held = self.chain.direct(self.uav, j)
        if since < (self.config.realign_every if held is not None else self.config.align_every):
            return None
        if held is None and self.budget.tokens < 1.0:
            self.budget_waits += 1  # its turn needs a search: the next tick's turn
            return None
        cells = self.assembler.cells(j)
        if len(cells) < self.config.min_own_points:
            return None
        return set_id, held.T if held is not None else None, cells

    # -- one alignment ---------------------------------------------------------------------

    def align_with(
        self,
        j: int,
        nb: Neighbour,
        P: FloatArray,
        held: FloatArray | None,
        tick: int,
        set_id: int | None,
    ) -> None:
        """Align neighbour ``j``'s points ``P`` (its frame [m]) of set ``set_id`` with this
        agent's: refine the held transform ``T_self<-j``, else search, and keep what holds."""
        prior = self.placement.layout_prior(j)
        # 1. a held transform: refined, kept or confirmed as it is without a search
        if held is not None and self._refined(j, P, held, prior, tick):
            return
        # 2. a search: after a miss around the held transform (two agreeing results elsewhere
        # replace it: the link went stale; until then it stays in use), else from a guess
        a = self._search(j, nb, P, held, prior, tick)
        # 3. a searched fit is kept where the neighbour and its walls can be
        if a is None or not a.accepted:
            return
        placement = self.placement
        if not (placement.in_window(a.T, prior) and placement.plausible(a.T, nb, tick, P)):
            self.implausible += 1  # an alias, or it slid along a corridor off the placement
            return
        # 4. confirmed by a second fit of another point set, or a candidate until then
        self._confirm(j, nb, a, tick, set_id)

    def _refined(
        self, j: int, P: FloatArray, held: FloatArray, prior: FloatArray | None, tick: int
    ) -> bool:
        """Refine the held transform; whether that settles this turn (no search)."""
        c = self.config
        a = align(P, self.points.targets(), held, self._refine_cfg)
        near = close(a.T, held, c.refine_jump_m, c.refine_jump_rad)
        # refinements along a weakly constrained direction (a corridor, an aisle) creep:
        # with a layout they stay within its window
        if a.accepted and self.placement.in_window(a.T, prior) and near:
            self.chain.add(self.uav, j, a.T, tick, a.residual_m)
            return True
        if a.reason in SHARED_TOO_LITTLE and near:
            # the held transform still fits what the two maps share; they share too little
            # to confirm it (the other flies where this one has not mapped): a search cannot
            # do better, and its aliases could replace a good transform
            self.skipped_searches += 1
            return True
        return False

    def _search(
        self,
        j: int,
        nb: Neighbour,
        P: FloatArray,
        held: FloatArray | None,
        prior: FloatArray | None,
        tick: int,
    ) -> Alignment | None:
        """A full search for ``T_self<-j`` from the ``held`` transform, the guess after a
        restart or the chain, or in the layout's window around ``prior``; ``None`` when none
        runs."""
        init = held if held is not None else nb.guess
        if init is None:
            init = self.chain.resolve(self.uav, j, tick)
        if init is None and prior is None and self.placement.restarted:
            self.restart_waits += 1
            return None
        if not self.budget.spend():
            self.budget_waits += 1
            return None
        self.searches += 1
        Q = self.points.targets()
        if prior is None:
            return align(P, Q, init if init is not None else geometry.identity(), self.config.align)
        # around where the layout says: a small window, not searched when no fit inside it
        # can have enough inliers (the two have not mapped the same walls near there yet)
        c = self.config
        reach = inliers_within_reach(
            P, Q, prior, c.layout_search_m, c.layout_search_rad, c.align.inlier_m
        )
        if reach < c.align.min_inliers:
            return None
        return align(P, Q, prior, self._layout_cfg)

    def _confirm(self, j: int, nb: Neighbour, a: Alignment, tick: int, set_id: int | None) -> None:
        """Hold ``a`` when it agrees with the candidate of another point set; else it is the
        candidate."""
        c = self.config
        if (
            nb.candidate is not None
            and nb.candidate_set != set_id
            and close(a.T, nb.candidate, c.confirm_m, c.confirm_rad)
        ):
            self.chain.add(self.uav, j, a.T, tick, a.residual_m)
            nb.candidate = None
            nb.guess = None
        else:
            nb.candidate = np.asarray(a.T, dtype=np.float64)
            nb.candidate_set = set_id
