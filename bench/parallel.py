"""What one process per agent costs on this machine, without Zenoh (``make bench``).

The paper mission three ways, in the lockstep loop of `deploy.local.fly_local`
(`fly_lockstep`: the same simulation, agents and scoring):

- in one process (the agents' ticks timed one by one);
- each agent in a process of its own, frames and setpoints over pipes, every process on one
  core;
- the same on every core.

A run through the CLI adds Zenoh, the router, the recording and the report to the third.
When the third is no faster than the second, the machine's second core does not help this
workload, whatever the transport; when the agents' CPU over pipes exceeds their CPU in one
process, most of the difference is the price of their processes taking turns (pickling a
tick's frame and answer costs about 3 % of its CPU); docs/design.md gives both figures.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import sys
import time
from multiprocessing.connection import Connection
from typing import Any

from agent.onboard import Onboard
from deploy.local import Answers, fly_lockstep, local_options
from deploy.scoring import Mission
from protocol.messages import SensorFrame
from world.worldfile import World, load_world

DURATION_S = 180.0


def _agent(uav: int, seed: int, conn: Connection) -> None:
    """An agent's process: a frame in, its setpoint and telemetry out, until ``None``."""
    onboard = Onboard(uav, seed)
    t0 = time.process_time()
    try:
        while conn.poll(60.0):
            frame = conn.recv()
            if frame is None:
                break
            conn.send(onboard.tick(frame))
        conn.send(time.process_time() - t0)
    except (EOFError, OSError):  # the parent is gone
        pass


def fly_in_process(
    world: World, n_agents: int, seed: int, duration_s: float
) -> tuple[dict[str, Any], dict[str, float]]:
    """The mission in this process: ``(summary, timing)``, timing in seconds (``wall``,
    ``cpu`` of the whole loop, ``agent_cpu`` the mean of the agents' ticks)."""
    agents = [Onboard(i, seed) for i in range(n_agents)]
    spent = [0.0] * n_agents

    def tick_all(frames: list[SensorFrame]) -> Answers:
        out = []
        for i, frame in enumerate(frames):
            t = time.process_time()
            out.append(agents[i].tick(frame))
            spent[i] += time.process_time() - t
        return out

    w0, c0 = time.perf_counter(), time.process_time()
    summary, _, _ = fly_lockstep(
        Mission(world, n_agents, seed, options=local_options(duration_s)), duration_s, tick_all
    )
    timing = {
        "wall": time.perf_counter() - w0,
        "cpu": time.process_time() - c0,
        "agent_cpu": sum(spent) / n_agents,
    }
    return summary, timing


def fly_pipes(
    world: World, n_agents: int, seed: int, duration_s: float, cores: set[int] | None = None
) -> tuple[dict[str, Any], dict[str, float]]:
    """The mission with each agent in a forked process of its own, over pipes:
    ``(summary, timing)`` as `fly_in_process` (``cpu`` is this process's: world and scoring),
    every process on ``cores`` (``None``: where this process may run)."""
    before = os.sched_getaffinity(0)
    ctx = mp.get_context("fork")
    conns: list[Connection] = []
    procs = []
    try:
        if cores is not None:
            os.sched_setaffinity(0, cores)  # the forked agents inherit it
        for i in range(n_agents):
            mine, theirs = ctx.Pipe()
            p = ctx.Process(target=_agent, args=(i, seed, theirs), daemon=True)
            p.start()
            theirs.close()  # the child holds it: a child that dies reads as EOF here
            conns.append(mine)
            procs.append(p)

        def tick_all(frames: list[SensorFrame]) -> Answers:
            for c, frame in zip(conns, frames, strict=True):
                c.send(frame)
            out = []
            for c in conns:
                if not c.poll(60.0):
                    raise TimeoutError("an agent process did not answer within 60 s")
                out.append(c.recv())
            return out

        w0, c0 = time.perf_counter(), time.process_time()
        summary, _, _ = fly_lockstep(
            Mission(world, n_agents, seed, options=local_options(duration_s)), duration_s, tick_all
        )
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        agent_cpu = []
        for c in conns:
            c.send(None)
            agent_cpu.append(float(c.recv()) if c.poll(60.0) else float("nan"))
    finally:
        for c in conns:
            c.close()
        for p in procs:  # each has stopped on its None, unless the run failed: then stop it
            p.join(timeout=1.0)
            if p.is_alive():
                p.terminate()
                p.join(timeout=10.0)
            if p.is_alive():
                p.kill()
                p.join(timeout=10.0)
        os.sched_setaffinity(0, before)
    return summary, {"wall": wall, "cpu": cpu, "agent_cpu": sum(agent_cpu) / n_agents}


def run(duration_s: float = DURATION_S) -> dict[str, float]:
    """The three ways, the paper mission (seed 0): speeds and the agents' CPU [s]."""
    world = load_world("two_rooms")
    _, inproc = fly_in_process(world, 3, 0, duration_s)
    cores = sorted(os.sched_getaffinity(0))
    _, one = fly_pipes(world, 3, 0, duration_s, cores={cores[0]})
    _, every = fly_pipes(world, 3, 0, duration_s)
    return {
        "cores": float(len(cores)),
        "in_process_speed": duration_s / inproc["wall"],
        "in_process_agent_cpu_s": inproc["agent_cpu"],
        "pipes_one_core_speed": duration_s / one["wall"],
        "pipes_one_core_agent_cpu_s": one["agent_cpu"],
        "pipes_every_core_speed": duration_s / every["wall"],
        "pipes_every_core_agent_cpu_s": every["agent_cpu"],
        # > 1: the other cores help; ~1: the agents only take turns
        "every_core_over_one_core": one["wall"] / every["wall"],
    }


if __name__ == "__main__":
    for key, value in run(float(sys.argv[1]) if len(sys.argv) > 1 else DURATION_S).items():
        print(f"{key:32s} {value:8.3f}")
