"""A swarm's agents send their telemetry and refill their ICP search budgets on ticks of
their own: at ``--speed 1`` the world waits no longer than a tick for the agents' setpoints,
so periodic work must not pile up on the same ticks."""

from __future__ import annotations

import collections
import math
from typing import Any

from agent.aligner import SearchBudget
from agent.onboard import AgentParams, Onboard
from agent.swarm_config import SwarmConfig
from deploy import local
from deploy.scoring import Mission
from world.worldfile import load_world

N = 10
DURATION_S = 20.0


def _per_tick_work() -> dict[str, collections.Counter[int]]:
    """How many of ``N`` agents sent telemetry (and with it their maps), tick by tick, in an
    in-process mission on ``warehouse``."""
    world = load_world("warehouse")
    layout = tuple((float(x), float(y), float(t)) for x, y, t in world.starts[:N])
    params = AgentParams(map_size=100, layout=layout)
    agents = [Onboard(i, 0, params) for i in range(N)]
    work: dict[str, collections.Counter[int]] = collections.defaultdict(collections.Counter)
    now = [0]

    def answer(frames: list[Any]) -> list[Any]:
        now[0] = frames[0].tick
        out = [a.tick(f) for a, f in zip(agents, frames, strict=True)]
        sent = [tel for _, tel in out if tel is not None]
        work["telemetry"][now[0]] += len(sent)
        work["maps"][now[0]] += sum(1 for tel in sent if tel.slam_map is not None)
        return out

    mission = Mission(world, N, 0, options=local.local_options(DURATION_S, None, params))
    local.fly_lockstep(mission, DURATION_S, answer)
    return work


def test_that_a_swarms_agents_report_on_ticks_of_their_own() -> None:
    work = _per_tick_work()
    n_ticks = round(DURATION_S * 10)
    # every agent reports (so the bounds below are not met by reporting nothing) ...
    assert sum(work["telemetry"].values()) >= N * n_ticks / 2
    assert sum(work["maps"].values()) >= N * n_ticks / 10
    # ... every one at the first tick, then spread over the ticks: a pose every 2nd tick and
    # the maps every 10th, each agent on its own phase (on one phase all N would fall on the
    # same tick)
    assert work["telemetry"][0] == N
    assert max(work["telemetry"][t] for t in range(1, n_ticks + 1)) <= math.ceil(N / 2)
    assert max(work["maps"][t] for t in range(1, n_ticks + 1)) <= math.ceil(N / 10)


def test_that_search_budgets_of_different_phases_refill_on_different_ticks() -> None:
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
