"""UAV motion under hover setpoints, with saturation, a first-order lag and walls.

A hover setpoint is a body-frame velocity (vx, vy) [m/s] and a yaw rate [rad/s], as cflib's
``send_hover_setpoint`` takes it. The world saturates it as the paper does (‖v‖ ≤ S_x,
|ω| ≤ S_θ), then the UAV's velocity follows it with a first-order lag of time constant
``lag_s`` (the Crazyflie's velocity loop). A move that would bring a UAV within
``radius_m`` of a wall is refused: the UAV stops there and a wall contact is counted when it
first touches. Two UAVs closer than ``uav_contact_m`` count a UAV contact when they first do.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from protocol.geometry import wrap_angles_atan2
from world.geometry import distance_to_walls, segments_cross


@dataclass(frozen=True)
class MotionParams:
    max_speed_mps: float = 0.3  # S_x
    max_yaw_rate_rps: float = 1.0  # S_θ
    lag_s: float = 0.2
    radius_m: float = 0.05
    uav_contact_m: float = 0.15


def saturate(cmd: NDArray[np.float64], max_speed: float, max_rate: float) -> NDArray[np.float64]:
    """Clip ``(N, 3)`` setpoints (vx, vy, ω) to ‖v‖ ≤ ``max_speed`` and |ω| ≤ ``max_rate``."""
    out = np.array(cmd, dtype=np.float64).reshape(-1, 3)
    speed = np.hypot(out[:, 0], out[:, 1])
    scale = np.where(speed > max_speed, max_speed / np.maximum(speed, 1e-12), 1.0)
    out[:, :2] *= scale[:, None]
    out[:, 2] = np.minimum(np.maximum(out[:, 2], -max_rate), max_rate)
    return out


class Motion:
    """True state of N UAVs: poses ``(N, 3)`` world frame and body-frame velocities."""

    def __init__(self, starts: NDArray[np.float64], params: MotionParams) -> None:
        self.p = params
        self.pose = np.array(starts, dtype=np.float64).reshape(-1, 3).copy()
        self.body_vel = np.zeros((len(self.pose), 2))
        self.yaw_rate = np.zeros(len(self.pose))
        self.touching = np.zeros(len(self.pose), dtype=bool)
        n = len(self.pose)
        self.pair_close = np.zeros((n, n), dtype=bool)
        self.wall_contacts = 0
        self.uav_contacts = 0
        self.min_distance = float("inf")

    def step(
        self,
        walls: NDArray[np.float64],
        cmd: NDArray[np.float64],
        active: NDArray[np.bool_],
        dt: float,
    ) -> None:
        """Advance every ``active`` UAV by one tick of ``dt`` [s] under setpoints ``(N, 3)``."""
        p = self.p
        cmd = saturate(cmd, p.max_speed_mps, p.max_yaw_rate_rps)
        a = 1.0 - np.exp(-dt / p.lag_s)
        self.body_vel += a * (cmd[:, :2] - self.body_vel)
        self.yaw_rate += a * (cmd[:, 2] - self.yaw_rate)
        self.body_vel[~active] = 0.0
        self.yaw_rate[~active] = 0.0
        yaw = self.pose[:, 2]
        c, s = np.cos(yaw), np.sin(yaw)
        vw = np.stack(
            [
                c * self.body_vel[:, 0] - s * self.body_vel[:, 1],
                s * self.body_vel[:, 0] + c * self.body_vel[:, 1],
            ],
            axis=1,
        )
        p0 = self.pose[:, :2]
        p1 = p0 + vw * dt
        moving = active & (np.hypot(vw[:, 0], vw[:, 1]) > 0.0)
        blocked = np.zeros(len(p0), dtype=bool)
        if moving.any():
            idx = np.nonzero(moving)[0]
            too_close = distance_to_walls(walls, p1[idx]) < p.radius_m
            crosses = segments_cross(walls, p0[idx], p1[idx])
            blocked[idx] = too_close | crosses
        new_contacts = blocked & ~self.touching
        self.wall_contacts += int(new_contacts.sum())
        self.body_vel[blocked] = 0.0
        self.pose[:, :2] = np.where(blocked[:, None], p0, p1)
        # a contact ends when the UAV is clear of the wall again (hysteresis of 5 cm)
        if self.touching.any():
            idx = np.nonzero(self.touching)[0]
            clear = distance_to_walls(walls, self.pose[idx, :2]) > p.radius_m + 0.05
            self.touching[idx[clear]] = False
        self.touching |= blocked
        th = yaw + self.yaw_rate * dt
        self.pose[:, 2] = wrap_angles_atan2(th)
        self._uav_pairs(active)

    def _uav_pairs(self, active: NDArray[np.bool_]) -> None:
        n = len(self.pose)
        if n < 2:
            return
        d = np.hypot(*(self.pose[:, None, :2] - self.pose[None, :, :2]).transpose(2, 0, 1))
        both = active[:, None] & active[None, :]
        d = np.where(both, d, np.inf)
        np.fill_diagonal(d, np.inf)
        self.min_distance = min(self.min_distance, float(d.min()))
        close = d < self.p.uav_contact_m
        self.uav_contacts += int(np.triu(close & ~self.pair_close, 1).sum())
        self.pair_close = close
