"""Where a near neighbour this agent has not placed may be: its packets' RSSI along this
UAV's own track.

A neighbour heard near but not placed (no map alignment with it yet) holds still: one of
higher id holds while one of lower id is near and not placed by it (`agent.avoidance.rssi_hold`),
and this agent flies on only when every such neighbour is of higher id. The RSSI of its
packets then follows the path-loss law of the distance from one fixed point q to where this
UAV was when it heard each of them,

    r_k = P0 − 10 · n · log10(|p_k − q|) + X_k,   X_k ~ N(0, σ²),

and the points q that fit it (least squares, within the 95 % bound of a two-parameter fit:
5.99 σ² more than the best) are where the neighbour may be. Standing still they make a ring
(a distance only); as this UAV moves they shrink to an arc about the neighbour (with its
mirror image across a straight track). The UAV keeps clear of every plausible point
(`agent.avoidance.guard_setpoint`), and flies slowly while such a neighbour is near, so that
its track tells more before it comes close.

The fit: the agent's own positions are pooled into bins of ``bin_m`` (the RSSI averaged in
each, weighted by its count: the same least squares), and candidate points on a grid of
``step_m`` within ``reach_m`` of this UAV are scored, in this agent's map frame.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Collection, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from agent.neighbours import PathLoss

FloatArray = NDArray[np.float64]

#: χ² of two degrees of freedom at 95 %: a candidate fits within this many σ² of the best
CHI2_2DOF_95 = 5.99


@dataclass(frozen=True)
class RssiFixConfig:
    """The fit's sampling, and how the UAV keeps clear of what it gives (the law it fits is
    `agent.neighbours.PathLoss`)."""

    #: packets kept per neighbour [ticks]: a held neighbour stays where it was this long
    keep_ticks: int = 200
    #: own positions pooled into square bins of this side [m]
    bin_m: float = 0.05
    #: candidates within this of this UAV [m], on a grid of ``step_m``
    reach_m: float = 2.0
    step_m: float = 0.1
    #: fits are made again every this many ticks
    every_ticks: int = 10
    #: while a neighbour not placed is near, this UAV flies at most this fast [m/s] ...
    near_speed_m_s: float = 0.1
    #: ... and keeps clear of its plausible points within this [m] of it
    guard_reach_m: float = 0.6


class RssiFix:
    """Each sender's packets (own position, RSSI) over the last ``keep_ticks``, and the fit of
    where the sender is (module docstring)."""

    def __init__(
        self, uav: int, law: PathLoss | None = None, config: RssiFixConfig | None = None
    ) -> None:
        self.uav = uav
        self.law = law or PathLoss()
        self.config = config or RssiFixConfig()
        self._heard: dict[int, deque[tuple[int, float, float, float]]] = {}
        self._fits: dict[int, tuple[int, FloatArray | None]] = {}

    def take(
        self,
        packets: Sequence[bytes],
        rssi: Sequence[int],
        tick: int,
        own_xy: tuple[float, float],
        senders: Collection[int],
    ) -> None:
        """This tick's packets from ``senders`` and their RSSI bytes (−dBm), heard at
        ``own_xy`` [m, own map]; those older than ``keep_ticks`` go."""
        if len(rssi) != len(packets):
            return
        x, y = float(own_xy[0]), float(own_xy[1])
        old = tick - self.config.keep_ticks
        for data, magnitude in zip(packets, rssi, strict=True):
            if len(data) < 3 or data[1] == self.uav or data[1] not in senders:
                continue
            heard = self._heard.setdefault(data[1], deque())
            heard.append((tick, x, y, -float(magnitude)))
            while heard[0][0] <= old:
                heard.popleft()

    def heard(self) -> list[int]:
        """The senders whose packets are kept."""
        return list(self._heard)

    def forget(self, j: int) -> None:
        """Drop what was heard of ``j`` (it moved: it is placed, or no longer near)."""
        self._heard.pop(j, None)
        self._fits.pop(j, None)

    def where(self, j: int, tick: int, own_xy: tuple[float, float]) -> FloatArray | None:
        """Where ``j`` may be (`locate`); None when nothing of it is kept. Fitted again every
        ``every_ticks``."""
        last = self._fits.get(j)
        if last is not None and tick - last[0] < self.config.every_ticks:
            return last[1]
        heard = self._heard.get(j)  # no older than keep_ticks: `take` drops those
        fit = None
        if heard:
            fit = locate(np.array(heard, dtype=np.float64)[:, 1:], own_xy, self.law, self.config)
        self._fits[j] = (tick, fit)
        return fit

    def state_bytes(self) -> int:
        """Bytes on the UAV: 8 a packet kept (a tick, a position in cells, an RSSI byte)."""
        return 8 * sum(len(h) for h in self._heard.values())


@dataclass(frozen=True)
class Sensed:
    """What an agent keeps clear of among its near neighbours not placed (`Swarm.sensed`):
    the ``plausible`` points of all of them within ``guard_reach_m`` ``(M, 2)`` [m, this
    map], whether there is any such neighbour (``near``), and whether a neighbour is heard
    close and nearer than it is placed (``close``, `agent.neighbours.RssiNear.slow_within_m`)."""

    plausible: FloatArray
    near: bool
    close: bool = False


def locate(
    samples: FloatArray, own_xy: tuple[float, float], law: PathLoss, c: RssiFixConfig
) -> FloatArray:
    """The grid points ``(M, 2)`` [m] where the fixed sender of ``samples`` ``(N, 3)``
    (x, y [m], RSSI [dBm]) may be.

    A cell is plausible when its cost, each bin's residual first reduced by the most the law
    changes within the cell (so that the true point cannot fall between cells), is within
    5.99 σ² of the least such cost."""
    keys = np.floor(samples[:, :2] / c.bin_m).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    w = counts.astype(np.float64)
    px = np.bincount(inverse, samples[:, 0]) / w
    py = np.bincount(inverse, samples[:, 1]) / w
    r = np.bincount(inverse, samples[:, 2]) / w
    half = round(c.reach_m / c.step_m)
    axis = np.arange(-half, half + 1, dtype=np.float64) * c.step_m
    gx = (float(own_xy[0]) + axis)[:, None, None]
    gy = (float(own_xy[1]) + axis)[None, :, None]
    d = np.maximum(np.sqrt((gx - px) ** 2 + (gy - py) ** 2), 0.1)
    slope = 10.0 * law.exponent / math.log(10.0)  # dB per unit of ln(distance)
    model = law.p0_dbm - slope * np.log(d)
    within_cell = slope * (c.step_m / math.sqrt(2.0)) / d
    residual = np.maximum(np.abs(r - model) - within_cell, 0.0)
    cost = (residual**2 * w).sum(axis=2)
    ok = cost <= cost.min() + CHI2_2DOF_95 * law.sigma_db**2
    ix, iy = np.nonzero(ok)
    cells = np.stack([float(own_xy[0]) + axis[ix], float(own_xy[1]) + axis[iy]], axis=1)
    return cells
