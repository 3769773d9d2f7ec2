"""A random walk with LRF avoidance: the floor of what exploration without a map achieves.

The UAV flies straight ahead at ``speed_mps``; when its front beam sees a wall nearer than
``turn_at_m``, or at random (``mean_leg_s`` between turns on average), it turns on the spot
by a random angle in a random direction, then flies on. Each beam closer than
``lrf_threshold_m`` pushes it away (`agent.avoidance.lrf_avoidance`, the paper's rule). No
map, no radio: the telemetry is the platform's (the flow deck's pose, `agent.host`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from agent.avoidance import lrf_avoidance
from agent.interface import OnboardConfig
from agent.onboard import ranges_m
from protocol.messages import TICK_S, SensorFrame, Setpoint, Telemetry


@dataclass(frozen=True)
class RandomWalkConfig:
    speed_mps: float = 0.3  # the world's S_x
    turn_rate_rps: float = 0.8
    turn_at_m: float = 0.5  # front beam nearer than this: turn
    min_turn_rad: float = 0.5 * math.pi
    max_turn_rad: float = 1.5 * math.pi
    mean_leg_s: float = 15.0  # a turn at random on average this often
    lrf_threshold_m: float = 0.35
    lrf_gain: float = 1.5


@dataclass
class RandomWalk:
    """The onboard (``--onboard random_walk``)."""

    uav: int
    seed: int
    config: OnboardConfig = field(default_factory=OnboardConfig)
    p: RandomWalkConfig = field(default_factory=RandomWalkConfig)

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng(self.seed * 1000 + self.uav)
        self.turn_ticks = 0  # ticks of turning left
        self.turn_sign = 1.0

    def tick(self, frame: SensorFrame) -> tuple[Setpoint, Telemetry | None]:
        p = self.p
        beams = ranges_m(frame.ranges_mm)
        if self.turn_ticks == 0:
            blocked = beams[0] < p.turn_at_m
            if blocked or self.rng.random() < TICK_S / p.mean_leg_s:
                self._start_turn()
        if self.turn_ticks > 0:
            self.turn_ticks -= 1
            vx, vy, yaw_rate = 0.0, 0.0, self.turn_sign * p.turn_rate_rps
        else:
            vx, vy, yaw_rate = p.speed_mps, 0.0, 0.0
        push = lrf_avoidance(beams, p.lrf_threshold_m, p.lrf_gain)
        sp = Setpoint(frame.tick, self.uav, vx + float(push[0]), vy + float(push[1]), yaw_rate)
        return sp, None

    def _start_turn(self) -> None:
        p = self.p
        angle = float(self.rng.uniform(p.min_turn_rad, p.max_turn_rad))
        self.turn_sign = 1.0 if self.rng.random() < 0.5 else -1.0
        self.turn_ticks = max(1, round(angle / p.turn_rate_rps / TICK_S))
