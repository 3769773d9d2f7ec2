"""The world process with its agents behind the cflib bridge: one simulated Crazyflie per UAV.

Each UAV is served as a Crazyflie over CRTP/UDP (:mod:`world.crtp`); the world feeds each
endpoint's log variables and flies the hover setpoints its commander received, in real time.
The Crazyflies' clock is the simulation's, so the bridge's frames carry the world's ticks.
At the end the world serves the Crazyflies until the bridge has landed them and gone.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable

import numpy as np
import zenoh

from protocol.lifecycle import announce_ready
from world.crtp import Command, CrtpEndpoint, SensorValues
from world.inbox import Alive
from world.process import WorldLoop
from world.sim import Reading

#: serve the Crazyflies this long after the mission for the bridge to land them
BRIDGE_LAND_TIMEOUT_S = 10.0


class CrtpLink:
    """One simulated UAV served as a Crazyflie over CRTP/UDP (``udp://127.0.0.1:<port>``)."""

    def __init__(self, port: int, clock: Callable[[], float]) -> None:
        self._lock = threading.Lock()
        self._cmd: Command | None = None
        self.endpoint = CrtpEndpoint(port, on_command=self._on_command, clock=clock)
        self.endpoint.start()

    def _on_command(self, cmd: Command) -> None:
        with self._lock:
            self._cmd = cmd

    def feed(self, ranges_mm: np.ndarray, est: np.ndarray, height_m: float) -> None:
        """This tick's log variables: the ranger, the estimator (yaw in degrees)."""
        r = tuple(int(v) for v in ranges_mm[:6])
        self.endpoint.set_sensors(
            SensorValues(
                ranges_mm=(r[0], r[1], r[2], r[3], r[4], r[5]),
                x_m=float(est[0]),
                y_m=float(est[1]),
                z_m=height_m,
                yaw_deg=math.degrees(float(est[2])),
            )
        )

    def command(self) -> tuple[float, float, float]:
        """The hover setpoint to fly (vx, vy [m/s], yaw rate [rad/s]); none or level: hover."""
        with self._lock:
            c = self._cmd
        if c is None or c.mode != "hover":
            return 0.0, 0.0, 0.0
        return c.vx, c.vy, math.radians(c.yaw_rate_dps)

    def close(self) -> None:
        self.endpoint.close()


class CrtpWorld(WorldLoop):
    """The agents through the bridge: the world serves a Crazyflie per UAV, in real time
    (cflib and the radio do not wait), at ``speed`` 1 unless another is given."""

    def open_agents(self, session: zenoh.Session) -> None:
        self.links = [CrtpLink(port, lambda: self.sim.t_s) for port in self.config.crtp_ports]
        announce_ready("crtp")  # the Crazyflies listen: the bridge may connect
        if self.speed <= 0:
            self.speed = 1.0

    def send(self, tick: int, reading: Reading) -> None:
        for i, link in enumerate(self.links):
            link.feed(reading.ranges_mm[i], reading.est[i], float(self.sim.heights[i]))

    def collect(self, tick: int, final: bool) -> None:
        """At the tick's time, the setpoints the Crazyflies' commanders hold."""
        self.inbox.drain_alive(self.roster)
        if not final:
            self.pace(tick)
        for i, link in enumerate(self.links):
            vx, vy, yaw_rate = link.command()
            self.sim.command(i, vx, vy, yaw_rate, ())

    def finish(self) -> None:
        """The mission's end; then the bridge lands on the monitor's word: serve it until it
        has gone."""
        super().finish()
        self.inbox.drain_alive(self.roster)
        deadline = time.monotonic() + BRIDGE_LAND_TIMEOUT_S
        while self.roster.bridge_up and not self.stop.is_set() and time.monotonic() < deadline:
            item = self.inbox.get(timeout=0.05)
            if isinstance(item, Alive):
                self.roster.apply(item)

    def close(self) -> None:
        super().close()
        for link in self.links:
            link.close()
