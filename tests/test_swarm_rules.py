"""The agent's rules for keeping, refining and replacing the transforms to its neighbours."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray

import agent.aligner as aligner_mod
from agent.aligner import SearchBudget
from agent.alignment import AlignConfig
from agent.neighbours import Neighbour
from agent.points import points_to_indices
from agent.swarm import Swarm
from agent.swarm_config import SwarmConfig
from protocol.geometry import MapFrame, apply_points, apply_poses_each, invert
from protocol.messages import TICK_S
from protocol.radio import PosePacket, encode_points, encode_pose

FloatArray = NDArray[np.float64]
CFG = SwarmConfig()
FRAME = MapFrame(100, 0.1)


def _wall(x0: float, y0: float, x1: float, y1: float, step: float = 0.1) -> FloatArray:
    n = max(2, round(float(np.hypot(x1 - x0, y1 - y0)) / step) + 1)
    t = np.linspace(0.0, 1.0, n)[:, None]
    return np.hstack([x0 + t * (x1 - x0), y0 + t * (y1 - y0)])


def _room(x0: float, y0: float, x1: float, y1: float, step: float) -> FloatArray:
    return np.vstack(
        [
            _wall(x0, y0, x1, y0, step),
            _wall(x1, y0, x1, y1, step),
            _wall(x1, y1, x0, y1, step),
            _wall(x0, y1, x0, y0, step),
        ]
    )


@pytest.fixture
def spy(monkeypatch: pytest.MonkeyPatch) -> list[AlignConfig]:
    """Record every ICP call the swarm makes (its configuration), running the real one."""
    calls: list[AlignConfig] = []
    real: Callable[..., Any] = aligner_mod.align

    def counted(P: Any, Q: Any, init: Any, config: AlignConfig) -> Any:
        calls.append(config)
        return real(P, Q, init, config)

    monkeypatch.setattr(aligner_mod, "align", counted)
    return calls


def test_that_a_held_transform_is_kept_without_a_search_when_the_maps_share_too_little(
    spy: list[AlignConfig],
) -> None:
    # this agent mapped room A (its own frame); the neighbour mapped room A's east wall and
    # then room B beyond it, which this agent has never seen
    own = Swarm(0, FRAME)
    own.aligner.points._targets = _room(0.0, 0.0, 3.0, 3.0, 0.1)
    T = np.array([1.0, -0.5, np.deg2rad(20.0)])  # neighbour frame -> own frame
    shared_wall = _wall(3.0, 0.0, 3.0, 3.0, 0.35)
    seen_by_neighbour = np.vstack([shared_wall, _room(3.1, 0.0, 7.0, 3.0, 0.35)])
    P = apply_points(invert(T), seen_by_neighbour)
    own.chain.add(0, 1, T, 10, 0.01)
    nb = own.neighbours.setdefault(1, Neighbour())

    own.aligner.align_with(1, nb, P, T, 20, 1)

    assert len(spy) == 1 and not spy[0].searches  # the refinement only
    assert own.aligner.skipped_searches == 1
    held = own.chain.direct(0, 1)
    assert held is not None
    np.testing.assert_allclose(held.T, T, atol=1e-12)


def test_that_a_held_transform_that_no_longer_fits_starts_a_search(
    spy: list[AlignConfig],
) -> None:
    own = Swarm(0, FRAME)
    own.aligner.points._targets = _room(0.0, 0.0, 3.0, 3.0, 0.1)
    T = np.array([1.0, -0.5, np.deg2rad(20.0)])
    P = apply_points(invert(T), _room(0.0, 0.0, 3.0, 3.0, 0.35))
    wrong = T + np.array([0.6, 0.0, 0.0])  # held, but 0.6 m off: the refinement jumps
    own.chain.add(0, 1, wrong, 10, 0.01)
    nb = own.neighbours.setdefault(1, Neighbour())

    own.aligner.align_with(1, nb, P, wrong, 20, 1)

    assert len(spy) == 2 and spy[1].searches  # refinement, then a full search
    assert own.aligner.skipped_searches == 0
    assert nb.candidate is not None  # one result: a candidate until a second agrees
    assert np.hypot(*(nb.candidate[:2] - T[:2])) < 0.05


def _hear_point_sets(own: Swarm, points: dict[int, FloatArray], tick: int) -> None:
    """Deliver each neighbour's point set of this second over the radio path."""
    set_id = tick // CFG.points_every % 256
    for j, P in points.items():
        cells = points_to_indices(P, own.aligner.points.lattice)
        own.receive(tuple(encode_points(j, set_id, [int(c) for c in cells])), tick)


def _searches(calls: list[AlignConfig]) -> int:
    return sum(1 for config in calls if config.searches)


def test_that_a_crowd_of_unaligned_neighbours_costs_at_most_the_search_budget(
    spy: list[AlignConfig],
) -> None:
    # 30 neighbours whose maps share nothing with this one: every turn is a futile search
    own = Swarm(0, FRAME)
    own.aligner.points._targets = _room(-1.5, -1.5, 1.5, 1.5, 0.1)
    far = {j: _room(-4.5 + 0.1 * j, 2.0, -2.5 + 0.1 * j, 4.0, 0.35) for j in range(1, 31)}
    ticks = 200
    for tick in range(ticks):
        if tick % CFG.points_every == 0:
            _hear_point_sets(own, far, tick)
        own.align_one(tick)

    budget = CFG.search_burst + ticks // CFG.search_every
    assert _searches(spy) == own.aligner.searches
    assert budget - 1 <= own.aligner.searches <= budget  # without the budget: one search a tick
    assert own.aligner.budget_waits > 0
    assert not own.chain.edges()


def test_that_two_neighbours_are_searched_at_every_turn_while_the_budget_lasts(
    spy: list[AlignConfig],
) -> None:
    # the paper's three UAVs align within seconds; two neighbours that never overlap are
    # searched at every turn (every ALIGN_EVERY ticks) for 15 s, then share the refill
    own = Swarm(0, FRAME)
    own.aligner.points._targets = _room(-1.5, -1.5, 1.5, 1.5, 0.1)
    far = {j: _room(-4.5 + j, 2.0, -2.5 + j, 4.0, 0.35) for j in (1, 2)}
    for tick in range(150):
        if tick % CFG.points_every == 0:
            _hear_point_sets(own, far, tick)
        own.align_one(tick)
    assert own.aligner.budget_waits == 0
    assert own.aligner.searches == _searches(spy) == 2 * 150 // CFG.align_every

    before = own.aligner.searches
    for tick in range(150, 450):
        if tick % CFG.points_every == 0:
            _hear_point_sets(own, far, tick)
        own.align_one(tick)
    assert own.aligner.budget_waits > 0
    assert own.aligner.searches - before <= 300 // CFG.search_every + 5  # what is left + refill


def test_that_search_budgets_of_different_phases_refill_on_different_ticks() -> None:
    # each UAV its own phase: 64 UAVs whose bursts ran out together searched on the same ticks
    config = SwarmConfig()
    every = config.search_every
    refilled: dict[int, list[int]] = {}
    for phase in (0, 3):
        budget = SearchBudget(config, phase=phase)
        budget.tokens = 0.0
        budget.refill(0)
        ticks = []
        for tick in range(1, 5 * every + 1):
            budget.refill(tick)
            if budget.spend():
                ticks.append(tick)
        refilled[phase] = ticks
    # one search a period, on the ticks where (tick + phase) is a multiple of the period
    assert refilled[0] == [every, 2 * every, 3 * every, 4 * every, 5 * every]
    assert refilled[3] == [t - 3 for t in refilled[0]]


def _hear_pose(own: Swarm, j: int, pose: tuple[float, float, float], tick: int) -> None:
    own.receive((encode_pose(PosePacket.from_si(j, tick, pose)),), tick)


@pytest.mark.parametrize(("j_start_x", "held"), [(0.0, False), (1.0, True)])
def test_that_a_fit_putting_the_neighbour_on_top_of_this_uav_is_never_held(
    j_start_x: float, held: bool
) -> None:
    # the neighbour's points fit this map at the identity (two identical aisles of a
    # repetitive plan look like this). Hovering at its map's origin, the identity puts it on
    # top of this UAV, which hovers at its own: an alias, never held. Having flown 1 m from
    # its origin, the identity puts it 1 m away: plausible, held once confirmed.
    own = Swarm(0, FRAME)
    own.aligner.points._targets = _room(-1.5, -1.2, 1.7, 1.4, 0.1)
    P = {1: _room(-1.5, -1.2, 1.7, 1.4, 0.35)}
    for tick in range(60):
        own.outgoing(tick, (0.0, 0.0, 0.0))
        _hear_pose(own, 1, (j_start_x, 0.0, 0.0), tick)
        if tick % CFG.points_every == 0:
            _hear_point_sets(own, P, tick)
        own.align_one(tick)
    assert (own.chain.direct(0, 1) is not None) is held
    assert (own.aligner.implausible > 0) is (not held)


def _aisles(x0: float, x1: float, step: float) -> FloatArray:
    """Shelving every 3 m along x (x = 1.5 + 3k), between two long walls at y = ±1."""
    shelves = [_wall(x, -1.0, x, 1.0, step) for x in np.arange(-4.5, 7.6, 3.0) if x0 <= x <= x1]
    return np.vstack([_wall(x0, -1.0, x1, -1.0, step), _wall(x0, 1.0, x1, 1.0, step), *shelves])


@pytest.mark.parametrize("layout", [None, ((0.0, 0.0, 0.0), (3.05, -0.1, 0.05))])
def test_that_a_known_start_layout_aligns_a_neighbour_one_aisle_away(
    layout: tuple[tuple[float, float, float], ...] | None,
) -> None:
    # the neighbour was put down 3 m east, one shelving period away (the layout says 3.05 m,
    # -0.1 m, 3°: placement error); from there it sees what this UAV sees from here. Blind,
    # the search fits it at the identity — on top of this UAV — and nothing is ever held; with
    # the layout the search starts 3 m east and finds the true transform
    T_true = np.array([3.0, 0.0, 0.0])
    own = Swarm(0, MapFrame(160, 0.1), layout)
    own.aligner.points._targets = _aisles(-3.2, 6.2, 0.1)
    P = {1: apply_points(invert(T_true), _aisles(-0.2, 6.2, 0.35))}  # its map frame
    for tick in range(60):
        own.outgoing(tick, (0.0, 0.0, 0.0))
        _hear_pose(own, 1, (0.0, 0.0, 0.0), tick)
        if tick % CFG.points_every == 0:
            _hear_point_sets(own, P, tick)
        own.align_one(tick)
    held = own.chain.direct(0, 1)
    if layout is None:
        assert held is None
        assert own.aligner.implausible > 0
    else:
        assert held is not None
        assert np.hypot(*(held.T[:2] - T_true[:2])) < 0.05
        assert abs(held.T[2]) < np.deg2rad(1.0)


def test_that_agents_that_placed_nobody_leave_the_start_one_by_one() -> None:
    from agent.onboard import SYNC_MAX_S, SYNC_STAGGER_S, Onboard

    def leaves_at(uav: int, placed: set[int]) -> float:
        ob = Onboard(uav, seed=0)
        ob.swarm.neighbours.update({j: Neighbour() for j in range(4) if j != uav})
        ob.swarm.transforms = lambda tick: {j: np.eye(3) for j in placed}  # type: ignore[method-assign]
        for tick in range(400):
            if not ob._syncing(tick * TICK_S, tick):
                return round(tick * TICK_S, 1)
        raise AssertionError("still in the start phase at 40 s")

    # a corridor start: nobody placed anybody; the lowest id leaves first, 4 s apart
    times = [leaves_at(i, set()) for i in range(4)]
    assert times == [SYNC_MAX_S + k * SYNC_STAGGER_S for k in range(4)]
    assert times == sorted(set(times))  # never two at once
    # agent 3 placed 0 and 1: only agent 2, unplaced and of lower id, holds it back
    assert leaves_at(3, {0, 1}) == SYNC_MAX_S + SYNC_STAGGER_S
    # everyone placed: the phase ends at once
    assert leaves_at(2, {0, 1, 3}) == 0.0


def test_that_an_agent_of_the_start_layout_is_placed_where_the_layout_says_until_icp_does() -> None:
    # UAV 1 was put down 3 m east of UAV 0, turned a quarter left; it reports (0.5, 0.2) in
    # its own map, which is (3 - 0.2, 0.5) in UAV 0's. No ICP has run: without the layout UAV 0
    # does not know where it is
    layout = ((0.0, 0.0, 0.0), (3.0, 0.0, np.pi / 2))
    for given, expected in ((layout, (2.8, 0.5, np.pi / 2 + 0.1)), (None, None)):
        own = Swarm(0, FRAME, given)
        _hear_pose(own, 1, (0.5, 0.2, 0.1), 5)
        others = own.others(5)
        if expected is None:
            assert others == {}
            continue
        np.testing.assert_allclose(others[1], expected, atol=1e-3)  # the packet's mm, mrad
        # once ICP holds a transform, that one places it (here a deliberately different one)
        own.chain.add(0, 1, np.array([2.9, 0.1, np.pi / 2]), 5, 0.01)
        own.placement._resolved_key = None
        assert abs(own.others(6)[1][0] - 2.7) < 1e-3
        # a restarted UAV 1 no longer starts at its layout pose: unknown again
        own.chain.forget_agent(1)
        own.listener.forget(1, 7, (0.0, 0.0, 0.0))
        _hear_pose(own, 1, (0.0, 0.0, 0.0), 8)
        assert own.others(8) == {}


def test_that_with_every_heard_agent_in_the_start_layout_the_start_phase_is_an_agent_alones() -> (
    None
):
    from agent.onboard import ALONE_AFTER_S, SYNC_MAX_S, SYNC_STAGGER_S, AgentParams, Onboard

    layout = tuple((3.0 * k, 0.0, 0.0) for k in range(64))

    def leaves_at(uav: int, params: AgentParams | None, heard: range) -> float:
        ob = Onboard(uav, seed=0, params=params)
        ob.swarm.neighbours.update({j: Neighbour() for j in heard if j != uav})
        for tick in range(4000):
            if not ob._syncing(tick * TICK_S, tick):
                return round(tick * TICK_S, 1)
        raise AssertionError("still in the start phase at 400 s")

    # 64 UAVs spread over a plan, none placed by ICP yet: with the layout every one leaves
    # after the initial turn of an agent alone ...
    assert leaves_at(63, AgentParams(layout=layout), range(64)) == ALONE_AFTER_S
    # ... without it, UAV 63 waits 4 s for each of its 63 unplaced elders
    assert leaves_at(63, None, range(64)) == SYNC_MAX_S + 63 * SYNC_STAGGER_S
    # heard agents the layout does not list (3 and 4): waited for as before, UAV 2 leaving
    # 4 s after each unplaced elder
    assert leaves_at(2, AgentParams(layout=layout[:3]), range(5)) == SYNC_MAX_S + 2 * SYNC_STAGGER_S


def test_that_a_fit_putting_the_neighbours_walls_in_surely_free_space_is_an_alias() -> None:
    # this agent flew a 3.6 x 4 m room (a two_rooms room): walls dark, the inside surely free
    own = Swarm(0, FRAME)
    g = np.full((100, 100), 127, dtype=np.uint8)
    x0, y0, x1, y1 = -1.8, -2.0, 1.8, 2.0
    (r0, c0), (r1, c1) = FRAME.cell_of(x0, y0), FRAME.cell_of(x1, y1)
    g[r0 : r1 + 1, c0 : c1 + 1] = 0
    g[r0 + 1 : r1, c0 + 1 : c1] = 249
    own.update_own_points(g)
    # the neighbour's points: the same room's walls, in its frame
    T = np.array([0.4, -0.3, np.deg2rad(30.0)])
    P = apply_points(invert(T), _room(x0, y0, x1, y1, 0.35))
    nb = Neighbour()
    assert own.placement.plausible(T, nb, 100, P)
    # a quarter turn about the room's centre: the 4 m walls land 0.2 m inside the 3.6 m room
    quarter = np.array([0.0, 0.0, np.pi / 2])
    alias = np.array([*apply_points(quarter, T[None, :2])[0], T[2] + np.pi / 2], dtype=np.float64)
    assert not own.placement.plausible(alias, nb, 100, P)


def test_that_a_restarted_agent_searches_only_from_where_the_chain_places_a_neighbour(
    spy: list[AlignConfig],
) -> None:
    # its new map has no relation to the identity with anyone's: the 180-degree alias of a
    # symmetric plan can lie nearer the identity than the truth, so it waits for the others
    own = Swarm(0, FRAME)
    own.forget_layout()
    room = _room(-1.5, -1.0, 2.5, 1.0, 0.1)
    own.aligner.points._targets = room
    T_true = np.array([0.4, -0.2, 3.0])  # T_own<-1: nearly a half turn
    theirs = {1: apply_points(invert(T_true), room[::3])}
    for tick in range(60):
        if tick % CFG.points_every == 0:
            _hear_point_sets(own, theirs, tick)
        own.align_one(tick)
    assert _searches(spy) == 0 and own.aligner.restart_waits > 0
    assert not own.chain.edges()
    # the neighbour placed it and broadcast T_1<-own: now it searches from there, and holds it
    own.chain.add(1, 0, invert(T_true), 60)
    for tick in range(60, 140):
        if tick % CFG.points_every == 0:
            _hear_point_sets(own, theirs, tick)
        own.align_one(tick)
    assert _searches(spy) > 0
    T = own.chain.resolve(0, 1, 140)
    assert T is not None
    assert np.hypot(T[0] - T_true[0], T[1] - T_true[1]) < 0.05
    assert abs(np.angle(np.exp(1j * (T[2] - T_true[2])))) < np.radians(2.0)


def test_that_a_neighbour_restarting_after_a_silence_is_searched_from_its_last_place() -> None:
    # killed at its last pose, silent 30 s, restarted there: its new map starts where it was
    own = Swarm(0, FRAME)
    T = np.array([1.0, 0.5, 0.3])  # T_own<-1 of its old map
    own.chain.add(0, 1, T, 0)
    last = (2.0, 1.0, 0.5)
    _hear_pose(own, 1, last, 10)
    _hear_pose(own, 1, (0.02, 0.01, 0.0), 310)  # at its new map's origin
    assert own.listener.resets == 1
    guess = own.neighbours[1].guess
    assert guess is not None
    expected = apply_poses_each(T[None, :], np.asarray([last]))[0]
    assert np.allclose(guess[:2], expected[:2], atol=0.03)
    assert abs(np.angle(np.exp(1j * (guess[2] - expected[2])))) < 0.01
