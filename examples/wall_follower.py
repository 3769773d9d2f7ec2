"""A wall follower: a short onboard to copy and change.

Fly it with ``nanoswarm run --onboard examples/wall_follower.py:WallFollower``. The platform
builds one per UAV as ``WallFollower(uav, seed, config)`` and calls ``tick`` ten times a
second with what the UAV's own sensors report (`protocol.messages.SensorFrame`); ``tick``
answers with a hover setpoint (`protocol.messages.Setpoint`) and, if it likes, telemetry for
the monitor (`protocol.messages.Telemetry`). docs/onboard.md describes every field.

The rule: keep the wall on the right at ``WALL_M``; turn left where a wall blocks the way,
turn right where the wall on the right ends. Each UAV also says "hello" on the radio with
its position, and counts whom it hears.
"""

from __future__ import annotations

import math
import struct

from agent.interface import OnboardConfig
from protocol.messages import NO_RETURN_MM, SensorFrame, Setpoint, Telemetry

SPEED_MPS = 0.25  # forward speed (the world saturates anything over 0.3 m/s)
WALL_M = 0.4  # the distance kept to the wall on the right
FRONT_M = 0.6  # a wall nearer than this ahead: turn left on the spot
TURN_RPS = 0.8  # yaw rate of a turn (the world saturates at 1 rad/s)
GAIN = 1.0  # sideways speed per metre off WALL_M [1/s]
START_EVERY_S = 10.0  # UAV i sets off at i times this [s of mission time]
HELLO = struct.Struct("<2sBff")  # tag, sender id, x, y: 11 bytes (the radio carries <= 60)


def metres(mm: int) -> float:
    """A Multi-ranger range: millimetres, NO_RETURN_MM when nothing is within 4 m."""
    return math.inf if mm >= NO_RETURN_MM else mm / 1000.0


class WallFollower:
    def __init__(self, uav: int, seed: int, config: OnboardConfig) -> None:
        # uav: this UAV's id (0 … N-1); seed: the run's seed (seed your own random
        # numbers with it and the run stays repeatable); config: the map size the run
        # expects and, with --known-starts, where each UAV was put down
        self.uav = uav
        self.heard: dict[int, tuple[float, float]] = {}  # id -> its last position

    def tick(self, frame: SensorFrame) -> tuple[Setpoint, Telemetry | None]:
        # 1. sense: the Multi-ranger's front, back, left, right, up, down [mm]
        front, _back, left, right = (metres(mm) for mm in frame.ranges_mm[:4])
        # the flow deck's estimate: x, y [m] and yaw [rad] in this UAV's start frame
        x, y, _yaw = frame.est
        for packet in frame.radio:  # what the others broadcast last tick (maybe nothing)
            if len(packet) == HELLO.size and packet[:2] == b"HI":
                _, sender, px, py = HELLO.unpack(packet)
                self.heard[sender] = (px, py)  # in the sender's start frame, not ours

        # 2. decide: body-frame velocities (vx forward, vy to the left) and a yaw rate
        if frame.t_s < START_EVERY_S * self.uav:
            vx, vy, yaw_rate = 0.0, 0.0, 0.0  # wait for our turn: one UAV after the other
        elif front < FRONT_M:
            vx, vy, yaw_rate = 0.0, 0.0, TURN_RPS  # a wall ahead: turn left on the spot
        elif right == math.inf:
            vx, vy, yaw_rate = 0.5 * SPEED_MPS, 0.0, -TURN_RPS  # the wall ends: turn right
        else:
            vx = SPEED_MPS
            vy = GAIN * (WALL_M - right)  # too far from the wall: move right (vy < 0)
            vy = max(-0.15, min(0.15, vy))
            yaw_rate = 0.0
        if left < 0.25:  # never scrape the left side either
            vy -= 0.1

        # 3. transmit: one 11-byte hello every second, each UAV in its own tick
        radio: tuple[bytes, ...] = ()
        if frame.tick % 10 == self.uav % 10:
            radio = (HELLO.pack(b"HI", self.uav, x, y),)
        setpoint = Setpoint(frame.tick, self.uav, vx, vy, yaw_rate, radio)

        # 4. report (optional): the pose this onboard believes in, every second tick; the
        # monitor scores it against the truth (without telemetry the platform reports the
        # flow deck's pose for it)
        telemetry = None
        if frame.tick % 2 == 0:
            others = tuple((float(j), px, py, 0.0) for j, (px, py) in self.heard.items())
            telemetry = Telemetry(frame.tick, self.uav, frame.est, others=others)
        return setpoint, telemetry
