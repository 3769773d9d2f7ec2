"""One UAV's onboard software, free of I/O: a sensor frame in, a setpoint out.

The tick reads as the paper's pipeline: sense, localise, (align), choose a goal, steer with
collision avoidance, transmit. Later stages plug in here as they are built.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from agent.avoidance import lrf_repulsion
from agent.wander import Wander
from protocol.messages import NO_RETURN_MM, SensorFrame, Setpoint, Telemetry

TELEMETRY_MAP_EVERY = 10  # ticks (1 s at 10 Hz)


def ranges_m(ranges_mm: tuple[int, ...] | NDArray[np.int64]) -> NDArray[np.float64]:
    """Horizontal beams (front, back, left, right) in metres; ``inf`` for no return."""
    mm = np.asarray(ranges_mm[:4], dtype=np.float64)
    out: NDArray[np.float64] = np.where(mm >= NO_RETURN_MM, np.inf, mm / 1000.0)
    return out


@dataclass(frozen=True)
class AgentParams:
    avoid_threshold_m: float = 0.45  # LRF avoidance: react to obstacles closer than this
    avoid_gain_mps: float = 0.35  # push at contact
    max_speed_mps: float = 0.3


class Onboard:
    """The agent's algorithm state and its per-tick step."""

    def __init__(self, uav: int, seed: int, params: AgentParams | None = None) -> None:
        self.uav = uav
        self.p = params or AgentParams()
        self._rng = np.random.default_rng([seed, uav])
        self._goal = Wander(self._rng)
        self.pose = np.zeros(3)
        self.radio_sent = 0
        self.radio_bytes = 0
        self.radio_received = 0

    def tick(self, frame: SensorFrame) -> tuple[Setpoint, Telemetry]:
        # 1. sense
        beams = ranges_m(frame.ranges_mm)
        self.radio_received += len(frame.radio)
        # 2. localise: the flow-deck estimate (tinySLAM corrects it when it lands)
        self.pose = np.asarray(frame.est, dtype=np.float64)
        # 3. goal
        vx, vy, yaw_rate = self._goal.command(frame.t_s, beams)
        # 4. steer with LRF collision avoidance on top
        v = np.array([vx, vy]) + lrf_repulsion(
            beams, self.p.avoid_threshold_m, self.p.avoid_gain_mps
        )
        speed = float(np.hypot(*v))
        if speed > self.p.max_speed_mps:
            v *= self.p.max_speed_mps / speed
        # 5. transmit (radio packets come with the radio issue)
        radio: tuple[bytes, ...] = ()
        sp = Setpoint(frame.tick, self.uav, float(v[0]), float(v[1]), float(yaw_rate), radio)
        tel = Telemetry(
            tick=frame.tick,
            uav=self.uav,
            pose=(float(self.pose[0]), float(self.pose[1]), float(self.pose[2])),
            state_bytes=self.state_bytes(),
            radio_packets_sent=self.radio_sent,
            radio_bytes_sent=self.radio_bytes,
            radio_packets_received=self.radio_received,
        )
        return sp, tel

    def state_bytes(self) -> int:
        """Bytes of algorithm state that would live in the Crazyflie's RAM."""
        return int(self.pose.nbytes)
