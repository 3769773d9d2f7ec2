"""A whole mission in one process, without Zenoh: for tests, benchmarks and algorithm work.

The same world simulation (:class:`world.sim.Simulation`), the same onboard software
(:class:`agent.onboard.Onboard`) and the same scoring (:class:`deploy.scoring.Scorer`) as a
real run, stepped in lockstep in one loop, with the same messages between them. What it
leaves out is the transport: processes, the router, liveliness. A real run with the same seed
gives the same poses as long as every agent answers every tick.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from agent.onboard import AgentParams, Onboard
from deploy.scoring import Mission, Scorer
from deploy.summary import OptionsSummary, to_json
from protocol.messages import SensorFrame, Setpoint, Telemetry
from world.estimator import EstimatorParams
from world.process import truth_message
from world.sim import SimConfig, Simulation
from world.worldfile import World


@dataclass
class LocalRun:
    """The result of :func:`fly_local`: the summary (as summary.json holds it) and the
    objects, for inspection."""

    summary: dict[str, Any]
    sim: Simulation
    agents: list[Onboard]
    scorer: Scorer


#: each agent's (setpoint, telemetry) of a tick, in id order
Answers = list[tuple[Setpoint, Telemetry | None]]
#: answers a tick's frames, one per agent in id order
Answer = Callable[[list[SensorFrame]], Answers]


def fly_local(
    world: World,
    n_agents: int,
    seed: int,
    duration_s: float,
    sim_params: SimConfig | None = None,
    agent_params: AgentParams | None = None,
) -> LocalRun:
    """Fly ``n_agents`` for ``duration_s`` simulated seconds; score like the monitor."""
    agents = [Onboard(i, seed, agent_params) for i in range(n_agents)]

    def answer(frames: list[SensorFrame]) -> Answers:
        return [agent.tick(frame) for agent, frame in zip(agents, frames, strict=True)]

    p = agent_params or AgentParams()
    options = OptionsSummary(
        duration_s=duration_s,
        speed=0.0,
        loss=(sim_params or SimConfig()).medium.loss,
        # a flow drift factor scales the default estimator (null: another estimator config)
        flow_drift=1.0 if (sim_params or SimConfig()).estimator == EstimatorParams() else None,
        map_size=p.map_size,
        known_starts=p.layout is not None,
        viewer=False,
    )
    summary, sim, scorer = fly_lockstep(
        world, n_agents, seed, duration_s, answer, sim_params, options
    )
    return LocalRun(summary, sim, agents, scorer)


def fly_lockstep(
    world: World,
    n_agents: int,
    seed: int,
    duration_s: float,
    answer: Answer,
    sim_params: SimConfig | None = None,
    options: OptionsSummary | None = None,
) -> tuple[dict[str, Any], Simulation, Scorer]:
    """The lockstep loop of `fly_local` with the agents wherever ``answer`` keeps them (in
    this process, or in processes of their own: `bench.parallel`)."""
    sim = Simulation(world, n_agents, seed, sim_params)
    scorer = Scorer(Mission(world, n_agents, seed, options=options or OptionsSummary()))
    n_ticks = round(duration_s / sim.p.dt)
    for tick in range(n_ticks + 1):
        reading = sim.sense()
        final = tick == n_ticks
        scorer.on_truth(truth_message(sim, tick, final, reading.est))
        frames = [
            SensorFrame(
                tick,
                sim.t_s,
                i,
                tuple(int(v) for v in reading.ranges_mm[i]),
                (float(reading.est[i, 0]), float(reading.est[i, 1]), float(reading.est[i, 2])),
                tuple(reading.inbox[i]),
            )
            for i in range(n_agents)
        ]
        for i, (sp, tel) in enumerate(answer(frames)):
            if tel is not None:
                scorer.on_telemetry(tel)
            sim.command(i, sp.vx, sp.vy, sp.yaw_rate, sp.radio)
        if not final:
            sim.step()
    return to_json(scorer.summary(wall_seconds=0.0)), sim, scorer
