"""The world's simulation step, free of I/O: motion, sensors, estimator, radio, watchdog.

One tick (``dt`` = :data:`~protocol.messages.TICK_S`, the Multi-ranger's 10 Hz):

1. :meth:`Simulation.sense` reads every UAV's sensors at the current true poses and collects
   the radio packets delivered to it;
2. :meth:`Simulation.command` records the setpoints that answered this tick (and their radio
   packets); a setpoint computed for an older tick (*late*: the world has stepped past it)
   or a second answer to this one is *discarded*, counted and never steered with;
3. :meth:`Simulation.step` applies them, moves the UAVs, integrates the estimator and
   advances the clock.

A UAV without a new setpoint does what a Crazyflie's commander and supervisor do: it keeps
its last setpoint for ``hold_s`` (0.5 s), then levels and hovers; after ``shutdown_s``
(2 s) its motors stop and it falls to the floor (free fall from its flight height), where it
lies: it no longer moves, touches nor counts in the UAV contacts (``airborne`` is False). A
setpoint that comes again (a restarted agent) starts its motors: it flies again from there.

A :class:`~world.faults.FaultSchedule` adds radio faults (through ``Medium.extra_loss``) and
sensor dropouts (the Multi-ranger's five beams report no return in the window).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from protocol.geometry import wrap_angles_atan2
from protocol.messages import NO_RETURN_MM, TICK_S
from world.estimator import EstimatorParams, FlowDeckEstimator
from world.faults import FaultSchedule, RadioFaults
from world.medium import Medium, MediumParams
from world.motion import Motion, MotionParams
from world.rssi import RssiConfig, RssiModel
from world.sensors import RangerParams, read_ranger
from world.worldfile import World

#: how many of its last answers taken the world keeps per UAV to know a repeat
TAKEN_KEPT = 8


def flight_heights(n: int, base_m: float, step_m: float, top_m: float) -> NDArray[np.float64]:
    """Heights [m] of ``n`` UAVs: ``base_m`` + ``step_m`` per id, starting again at ``base_m``
    above ``top_m`` (64 UAVs must not fly through the ceiling)."""
    span = (top_m - base_m) / step_m if step_m > 0 else 0.0
    levels = min(max(math.floor(span + 1e-9) + 1, 1), max(n, 1)) if math.isfinite(span) else 1
    return base_m + step_m * (np.arange(n) % levels).astype(np.float64)


@dataclass(frozen=True)
class SimConfig:
    """The simulation's tick, watchdog, flight heights and the parts' own configs."""

    dt: float = TICK_S
    #: the commander's watchdog: the last setpoint is kept this long, then the UAV levels
    hold_s: float = 0.5
    #: ... and after this long without one its motors stop and it falls
    shutdown_s: float = 2.0
    gravity_m_s2: float = 9.81
    #: UAV i flies at base + (i mod levels) · step, so beams don't interfere; the levels
    #: stop ``headroom_m`` below the ceiling (17 with these: 0.4 … 2.0 m under 2.5 m)
    base_height_m: float = 0.4
    height_step_m: float = 0.1
    headroom_m: float = 0.5
    ranger: RangerParams = field(default_factory=RangerParams)
    estimator: EstimatorParams = field(default_factory=EstimatorParams)
    motion: MotionParams = field(default_factory=MotionParams)
    medium: MediumParams = field(default_factory=MediumParams)
    #: stamp every delivered radio packet with its RSSI (`world.rssi`)
    rssi: RssiConfig | None = field(default_factory=RssiConfig)


@dataclass(frozen=True)
class Reading:
    """What UAV sensors report at one tick: ranges ``(N, 6)`` mm, estimates ``(N, 3)``, inboxes."""

    ranges_mm: NDArray[np.int64]
    est: NDArray[np.float64]
    inbox: list[list[bytes]]
    #: each inbox packet's RSSI as the Crazyflie's P2P packet carries it (−dBm), or empty
    rssi: list[list[int]] = field(default_factory=list)


class Simulation:
    """N UAVs in a world, stepped in ticks. Seeded: the same seed gives the same run."""

    def __init__(
        self,
        world: World,
        n: int,
        seed: int,
        params: SimConfig | None = None,
        faults: FaultSchedule | None = None,
    ) -> None:
        if not 1 <= n <= len(world.starts):
            raise ValueError(f"{n} UAVs need {n} starts, the world has {len(world.starts)}")
        self.world = world
        self.n = n
        self.p = params or SimConfig()
        ss = np.random.SeedSequence(seed)
        r_sense, r_est, r_radio = (np.random.default_rng(s) for s in ss.spawn(3))
        self._rng_sense = r_sense
        self.motion = Motion(world.starts[:n], self.p.motion)
        self.estimator = FlowDeckEstimator(n, r_est, self.p.estimator)
        self.medium = Medium(n, self.p.dt, r_radio, self.p.medium)
        # a fourth child leaves the first three (and so fault-free runs) unchanged
        (r_faults,) = (np.random.default_rng(s) for s in ss.spawn(1))
        self.faults = faults or FaultSchedule()
        self.radio_faults: RadioFaults | None = None
        if self.faults.radio:
            self.radio_faults = RadioFaults(self.faults.radio, n, self.p.dt, r_faults)
            self.medium.extra_loss = self.radio_faults.extra_loss
        # a fifth child: the RSSI's draws leave everything else of the run unchanged
        (r_rssi,) = (np.random.default_rng(s) for s in ss.spawn(1))
        if self.p.rssi is not None:
            self.medium.rssi = RssiModel(r_rssi, self.p.rssi)
        top = self.p.ranger.ceiling_m - self.p.headroom_m
        self.heights = flight_heights(n, self.p.base_height_m, self.p.height_step_m, top)
        self.alive = np.ones(n, dtype=bool)
        self.tick = 0
        self._cmd = np.zeros((n, 3))
        self._cmd_tick = np.full(n, -(10**9))
        #: each UAV's last answers taken (a repeat of one is not counted or sent again)
        self._taken: list[deque[tuple[object, ...]]] = [deque(maxlen=TAKEN_KEPT) for _ in range(n)]
        self.distance_m = np.zeros(n)
        self.missed_setpoints = np.zeros(n, dtype=np.int64)
        self.late_setpoints = np.zeros(n, dtype=np.int64)
        self.discarded_setpoints = np.zeros(n, dtype=np.int64)
        #: whether each UAV flies (False: its motors stopped and it lies on the floor)
        self.airborne = np.ones(n, dtype=bool)
        self._fall_ticks = np.ceil(
            np.sqrt(2.0 * self.heights / self.p.gravity_m_s2) / self.p.dt - 1e-9
        ).astype(np.int64)

    @property
    def t_s(self) -> float:
        return self.tick * self.p.dt

    def sense(self) -> Reading:
        """Sensor readings and radio inboxes for the current tick."""
        ranges = read_ranger(
            self.world.walls, self.motion.pose, self.heights, self._rng_sense, self.p.ranger
        )
        out = self.faults.dropout(self.n, self.t_s)
        if out.any():
            ranges[out, :5] = NO_RETURN_MM  # the Multi-ranger's five beams; the flow deck's stays
        if self.radio_faults is not None:
            self.radio_faults.advance(self.tick)
        inbox = self.medium.deliver(self.alive, self.tick, self.motion.pose[:, :2])
        return Reading(
            ranges_mm=ranges,
            est=self.estimator.pose.copy(),
            inbox=inbox,
            rssi=self.medium.rssi_bytes,
        )

    def command(
        self,
        uav: int,
        vx: float,
        vy: float,
        yaw_rate: float,
        radio: tuple[bytes, ...] = (),
        tick: int | None = None,
    ) -> bool:
        """Record UAV ``uav``'s answer to tick ``tick`` (None: the current one); whether it
        was taken. An answer to an older tick, or a second one to this tick, is discarded
        (:meth:`discard`): the UAV is not steered with it; a late one's packets are sent all
        the same (now, late), a second one's are not (they repeat the first's). An answer
        equal to one of the last `TAKEN_KEPT` taken is a repeat: neither counted nor sent."""
        tick = self.tick if tick is None else tick
        answer = (tick, vx, vy, yaw_rate, radio)
        if answer in self._taken[uav]:
            # the same answer again: in lockstep the world sends an unanswered frame again
            # and the agent repeats its answer, which may arrive after the first was taken;
            # it has steered the UAV and its packets are on the air: nothing more to do
            return False
        if tick != self.tick or self._cmd_tick[uav] == self.tick:
            if tick < self.tick and self.alive[uav]:
                # the radio has no ticks: what a slow onboard hands it goes on the air late
                self.medium.send(uav, radio, refill=False)
            self.discard(uav, tick)
            return False
        self._cmd[uav] = (vx, vy, yaw_rate)
        self._cmd_tick[uav] = self.tick
        self._taken[uav].append(answer)
        if self.alive[uav]:
            self.medium.send(uav, radio)
        return True

    def discard(self, uav: int, tick: int) -> None:
        """Count a setpoint of UAV ``uav`` for ``tick`` that the world does not steer with
        (late when ``tick`` is older than the current one)."""
        if tick < self.tick:
            self.late_setpoints[uav] += 1
        self.discarded_setpoints[uav] += 1

    def step(self) -> None:
        """Apply the setpoints, move, integrate the estimator, advance the clock."""
        dt = self.p.dt
        answered = self._cmd_tick == self.tick
        self.missed_setpoints += (~answered & self.alive).astype(np.int64)
        # (the mission begins with every UAV hovering at its height, as if told at tick 0)
        age_s = (self.tick - np.maximum(self._cmd_tick, 0)) * dt
        fresh = age_s <= self.p.hold_s + 1e-9
        cmd = np.where(fresh[:, None], self._cmd, 0.0)
        # motors stopped at shutdown_s; down on the floor once the fall's ticks have passed
        down_s = self.p.shutdown_s + self._fall_ticks * dt
        self.airborne = age_s < down_s - 1e-9
        before = self.motion.pose.copy()
        self.motion.step(self.world.walls, cmd, self.airborne, dt)
        after = self.motion.pose
        dxy = after[:, :2] - before[:, :2]
        self.distance_m += np.hypot(dxy[:, 0], dxy[:, 1])
        c, s = np.cos(before[:, 2]), np.sin(before[:, 2])
        body = np.stack([c * dxy[:, 0] + s * dxy[:, 1], -s * dxy[:, 0] + c * dxy[:, 1]], axis=1)
        dyaw = wrap_angles_atan2(after[:, 2] - before[:, 2])
        self.estimator.step(body / dt, dyaw / dt, dt)
        self.tick += 1
