"""A simple wandering goal: fly forward, turn away from what the front beam sees.

A placeholder for the exploration controller: it keeps the UAV moving so that the substrate
(sensors, radio, metrics) can be exercised. It only chooses a body-frame velocity and yaw
rate; collision avoidance is added on top by the agent.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


class Wander:
    """Forward flight at ``speed`` [m/s]; a new random turn rate every ``period_s`` seconds."""

    def __init__(
        self,
        rng: np.random.Generator,
        speed: float = 0.25,
        period_s: float = 4.0,
        max_turn: float = 0.5,
        clear_m: float = 0.8,
    ) -> None:
        self._rng = rng
        self.speed = speed
        self.period_s = period_s
        self.max_turn = max_turn
        self.clear_m = clear_m
        self._turn = 0.0
        self._next_change = 0.0
        self._escape = 0.0

    def command(self, t_s: float, ranges_m: NDArray[np.float64]) -> tuple[float, float, float]:
        """(vx, vy, yaw_rate) in the body frame for beams (front, back, left, right) [m]."""
        if t_s >= self._next_change:
            self._turn = float(self._rng.uniform(-self.max_turn, self.max_turn))
            self._next_change = t_s + self.period_s
        front = ranges_m[0] if np.isfinite(ranges_m[0]) else np.inf
        if front < self.clear_m:
            if self._escape == 0.0:
                left, right = ranges_m[2], ranges_m[3]
                left = left if np.isfinite(left) else 10.0
                right = right if np.isfinite(right) else 10.0
                self._escape = 1.0 if left >= right else -1.0
            speed = self.speed * max(0.0, (front - 0.3) / (self.clear_m - 0.3))
            return speed, 0.0, self._escape * 0.9
        self._escape = 0.0
        return self.speed, 0.0, self._turn
