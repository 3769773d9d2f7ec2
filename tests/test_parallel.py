"""bench.parallel: agents in processes of their own over pipes fly as in one process."""

from __future__ import annotations

import multiprocessing as mp
import os

from bench.parallel import fly_in_process, fly_pipes
from deploy.local import fly_local
from world.worldfile import load_world


def test_that_agents_in_processes_of_their_own_fly_the_same_mission_as_in_one_process() -> None:
    world = load_world("two_rooms")
    expected = fly_local(world, 3, 4, 4.0).summary
    inproc, timing = fly_in_process(world, 3, 4, 4.0)
    assert inproc == expected
    assert timing["agent_cpu"] > 0.0
    cores_before = os.sched_getaffinity(0)
    one_core = {min(cores_before)}
    for cores in (None, one_core):
        summary, timing = fly_pipes(world, 3, 4, 4.0, cores=cores)
        assert summary == expected
        assert timing["agent_cpu"] > 0.0 and timing["wall"] > 0.0
        assert not mp.active_children()  # every agent process joined
    assert os.sched_getaffinity(0) == cores_before  # this process's cores given back
