"""The flow-deck estimator: the pose the Crazyflie's Kalman filter would report.

The Flow deck measures body-frame velocity (optical flow scaled by height) and the gyro
measures yaw rate; the filter integrates them, so its pose drifts. The model, per UAV, in its
start frame (origin and heading of the start pose, as after ``kalman.resetEstimation``):

* velocity: measured = (1 + s) · true + b(t) + n, with a fixed scale error
  s ~ N(0, ``scale_sigma``), a slowly wandering bias b (Ornstein–Uhlenbeck, stationary
  σ ``bias_sigma_mps``, correlation time ``bias_tau_s``) and white noise
  n ~ N(0, ``vel_noise_mps``) per tick;
* yaw: measured rate = true rate + g + n_g, with a fixed gyro bias g ~ N(0, ``gyro_bias_dps``)
  and white noise n_g ~ N(0, ``gyro_noise_dps``).

With the defaults, dead reckoning at 0.3 m/s drifts about 0.3–0.5 m in three minutes (median
over seeds) and yaw a few degrees (see ``tests/test_world.py``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from protocol.geometry import wrap_angles_atan2


@dataclass(frozen=True)
class EstimatorParams:
    vel_noise_mps: float = 0.02
    bias_sigma_mps: float = 0.005
    bias_tau_s: float = 30.0
    scale_sigma: float = 0.01
    gyro_bias_dps: float = 0.02
    gyro_noise_dps: float = 0.3

    def scaled(self, factor: float) -> EstimatorParams:
        """Every error of the model times ``factor`` (``--flow-drift``): a flow deck over a
        poorer floor, or a poorer gyro calibration; the drift grows in proportion."""
        return replace(
            self,
            vel_noise_mps=self.vel_noise_mps * factor,
            bias_sigma_mps=self.bias_sigma_mps * factor,
            scale_sigma=self.scale_sigma * factor,
            gyro_bias_dps=self.gyro_bias_dps * factor,
            gyro_noise_dps=self.gyro_noise_dps * factor,
        )


class FlowDeckEstimator:
    """Dead-reckoned poses of N UAVs, each in its own start frame."""

    def __init__(self, n: int, rng: np.random.Generator, params: EstimatorParams) -> None:
        self._rng = rng
        self._p = params
        self.pose = np.zeros((n, 3))  # (x [m], y [m], yaw [rad]) in each start frame
        self._bias = rng.standard_normal((n, 2)) * params.bias_sigma_mps
        self._scale = 1.0 + rng.standard_normal((n, 1)) * params.scale_sigma
        self._gyro_bias = np.radians(rng.standard_normal(n) * params.gyro_bias_dps)

    def reset(self, i: int) -> None:
        """Zero UAV ``i``'s estimate (a restart or ``kalman.resetEstimation``)."""
        self.pose[i] = 0.0

    def step(self, body_vel: NDArray[np.float64], yaw_rate: NDArray[np.float64], dt: float) -> None:
        """Integrate one tick of true body velocity ``(N, 2)`` [m/s], yaw rate ``(N,)`` [rad/s]."""
        p = self._p
        n = len(self.pose)
        a = np.exp(-dt / p.bias_tau_s)
        self._bias = a * self._bias + np.sqrt(1.0 - a * a) * p.bias_sigma_mps * (
            self._rng.standard_normal((n, 2))
        )
        meas = (
            self._scale * body_vel
            + self._bias
            + self._rng.standard_normal((n, 2)) * (p.vel_noise_mps)
        )
        rate = (
            yaw_rate + self._gyro_bias + np.radians(self._rng.standard_normal(n) * p.gyro_noise_dps)
        )
        yaw = self.pose[:, 2] + 0.5 * rate * dt
        c, s = np.cos(yaw), np.sin(yaw)
        self.pose[:, 0] += (c * meas[:, 0] - s * meas[:, 1]) * dt
        self.pose[:, 1] += (s * meas[:, 0] + c * meas[:, 1]) * dt
        self.pose[:, 2] = wrap_angles_atan2(self.pose[:, 2] + rate * dt)
