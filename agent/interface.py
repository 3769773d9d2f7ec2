"""The onboard interface: what a UAV's software is to the platform, and what it is told.

An *onboard* is a class in any module, named on the command line as ``module:Class`` (or
``path/to/file.py:Class``, or a registered name: `agent.loader`). The platform builds one
per UAV as ``Class(uav, seed, config)`` and calls it once per tick of
:data:`~protocol.messages.TICK_S` (0.1 s):

    ``tick(frame: SensorFrame) -> tuple[Setpoint, Telemetry | None]``

- ``frame`` (:class:`~protocol.messages.SensorFrame`): the UAV's own sensors — the
  Multi-ranger's six ranges [mm], the flow deck's pose estimate (x, y [m], yaw [rad]) in the
  UAV's start frame, and the radio packets received since the last tick. Nothing else: no
  truth, no other UAV's state but what came by radio.
- the :class:`~protocol.messages.Setpoint`: a hover setpoint in the body frame (``vx``
  forward, ``vy`` left [m/s], ``yaw_rate`` CCW [rad/s]) answering ``frame.tick`` for
  ``frame.uav``, and the radio packets to broadcast;
- the :class:`~protocol.messages.Telemetry` (or None): what the onboard believes, for the
  monitor only (it never reaches another UAV). An onboard that never returns one has the
  flow deck's pose reported for it (`agent.host`).

An onboard that can answer before it has finished its tick's work may split ``tick`` into
``decide(frame) -> Setpoint`` and ``finish(frame) -> Telemetry | None``
(:class:`SplitOnboard`); the agent process then sends the setpoint before ``finish`` runs.

The platform's limits are enforced outside the onboard (`agent.host`, the world): a
setpoint must be finite and answer its frame, the radio drops packets over 60 bytes and over
the sender's budget, the world saturates speed and yaw rate, and a UAV without a fresh
setpoint for 0.5 s hovers.

*Explorers* replace only the exploration step of the built-in onboard
(:class:`agent.onboard.Onboard`), which keeps tinySLAM, ICP and the transform chain: a class
built as ``Class(map_size, cell_m, params)`` with the methods of :class:`ExplorationStep`
(:class:`ExplorerBase` gives the optional ones).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from agent.params import ExplorationParams
from protocol.messages import SensorFrame, Setpoint, Telemetry

Layout = tuple[tuple[float, float, float], ...]


@dataclass(frozen=True)
class OnboardConfig:
    """What every onboard is told at its start.

    ``map_size`` × ``map_size`` cells of ``cell_m`` [m]: the map the run's RAM budget and
    the monitor's telemetry expect (100 × 100 of 10 cm, or what the world needs).
    ``layout``: the start poses (x, y [m], yaw [rad]) of agents 0, 1, … in one frame, when
    the operator put the UAVs down at known places (``--known-starts``); None: unknown."""

    map_size: int = 100
    cell_m: float = 0.1
    layout: Layout | None = None


class OnboardSoftware(Protocol):
    """One UAV's onboard software: a sensor frame in, a setpoint and telemetry out."""

    def tick(self, frame: SensorFrame) -> tuple[Setpoint, Telemetry | None]: ...


class SplitOnboard(Protocol):
    """An onboard whose tick is two calls: the setpoint first, the rest after it has gone."""

    def decide(self, frame: SensorFrame) -> Setpoint: ...

    def finish(self, frame: SensorFrame) -> Telemetry | None: ...


class ExplorationStep(Protocol):
    """The exploration step of the built-in onboard: the body-frame setpoint of a tick.

    Frames: the agent's SLAM map frame, metres and radians. ``grid``: the SLAM map,
    ``map_size`` × ``map_size`` uint8 (0 wall … 127 unknown … 255 free), row = y, col = x
    (`protocol.geometry.MapFrame`)."""

    #: the camera point aimed at (map frame [m]), or None; reported in the telemetry
    target: tuple[float, float] | None
    #: the coverage map (``map_size`` × ``map_size`` uint8), reported in the telemetry
    coverage: NDArray[np.uint8]

    def step(
        self,
        t_s: float,
        pose: NDArray[np.float64],
        beams_m: NDArray[np.float64],
        grid: NDArray[np.uint8],
        others_xy: NDArray[np.float64],
        right_of_way_xy: NDArray[np.float64] | None = None,
    ) -> tuple[float, float, float]:
        """``(vx, vy, yaw_rate)``; ``beams_m``: front, back, left, right [m] (inf: none);
        ``others_xy``: ``(K, 2)`` the other agents in this map; ``right_of_way_xy``: those
        of lower id."""
        ...

    def stamp(self, t_s: float, poses: NDArray[np.float64], grid: NDArray[np.uint8]) -> None:
        """After the setpoint has gone: ``poses`` ``(K, 3)``, own first, then the others'."""
        ...

    def state_bytes(self) -> int:
        """Bytes of state that would live in the Crazyflie's RAM."""
        ...


#: how the built-in onboard builds its exploration step: ``(map_size, cell_m, params)``
ExplorerFactory = Callable[[int, float, ExplorationParams], ExplorationStep]


class ExplorerBase:
    """The optional parts of an explorer: no target, an empty coverage map, nothing to stamp.

    Subclass it and write :meth:`ExplorationStep.step`."""

    def __init__(self, size: int, cell_m: float, params: ExplorationParams) -> None:
        self.size, self.cell_m, self.params = size, cell_m, params
        self.target: tuple[float, float] | None = None
        self.coverage: NDArray[np.uint8] = np.zeros((size, size), dtype=np.uint8)

    def stamp(self, t_s: float, poses: NDArray[np.float64], grid: NDArray[np.uint8]) -> None:
        """Nothing to stamp."""

    def state_bytes(self) -> int:
        return int(self.coverage.nbytes)
