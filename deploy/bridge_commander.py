"""The bridge's commander: the agents' setpoints as hover setpoints, the heights, the landing.

An agent's :class:`~protocol.messages.Setpoint` is sent with cflib's ``send_hover_setpoint``:
vx, vy [m/s] clipped to the maximum speed, the yaw rate converted from rad/s to deg/s
(positive CCW; see :func:`deploy.bridge_link.yawrate_sign`) and clipped, at the UAV's
height. With no setpoint for ``HOLD_S`` the UAV hovers. Take-off and landing are ramps of
the height setpoint; landing ends with a stop setpoint, the kill switch with stop setpoints
only.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

import zenoh

from deploy.bridge_link import Link
from protocol.messages import MAX_RADIO_ITEMS, MessageError, Setpoint, decode_as

COMMAND_PERIOD_S = 0.05  # the commander's setpoint rate: 20 Hz
HOLD_S = 0.5  # a setpoint older than this is replaced by hover


@dataclass(frozen=True)
class Limits:
    """What a setpoint is clipped to: speed [m/s] and yaw rate [deg/s]."""

    max_speed: float
    max_yaw_rate_dps: float


def on_setpoint(link: Link, limits: Limits, sample: zenoh.Sample) -> None:
    """Take the agent's setpoint; while flying, pass it on at once (the loop repeats it)."""
    try:
        sp = decode_as(sample.payload.to_bytes(), Setpoint)
    except MessageError:
        link.counters["setpoints_rejected"] += 1
        return
    if sp.uav != link.uav:
        link.counters["setpoints_rejected"] += 1
        return
    with link.lock:
        link.setpoint = sp
        link.setpoint_rx = time.monotonic()
        link.counters["setpoints_in"] += 1
        room = MAX_RADIO_ITEMS - len(link.outbox)
        link.outbox.extend(sp.radio[: max(room, 0)])
        flying = link.publishing
    if flying:
        safe(partial(command, link, limits, time.monotonic()))


def hover(
    link: Link, vx: float, vy: float, yaw_dps: float, z: float, flying_only: bool = False
) -> None:
    """One hover setpoint; with ``flying_only`` not once landing has begun."""
    with link.send_lock:
        if flying_only and not link.publishing:
            return
        link.z_cmd = z
        link.last_tx = time.monotonic()
        link.cf.commander.send_hover_setpoint(vx, vy, yaw_dps, z)
        link.counters["commands_out"] += 1


def command(link: Link, limits: Limits, now: float) -> None:
    """Send the agent's latest setpoint, or hover when it is stale (only while flying)."""
    with link.lock:
        sp = link.setpoint if now - link.setpoint_rx <= HOLD_S else None
    if sp is None:
        hover(link, 0.0, 0.0, 0.0, link.height_m, flying_only=True)
        return
    vx, vy = sp.vx, sp.vy
    speed = math.hypot(vx, vy)
    if speed > limits.max_speed:
        vx, vy = vx * limits.max_speed / speed, vy * limits.max_speed / speed
    max_yaw = limits.max_yaw_rate_dps
    yaw = max(-max_yaw, min(max_yaw, math.degrees(sp.yaw_rate)))
    hover(link, vx, vy, link.yaw_sign * yaw, link.height_m, flying_only=True)


def ramp(
    links: list[Link],
    z_to: Callable[[Link], float],
    seconds: float,
    abort: threading.Event | None,
) -> None:
    """Move every link's height setpoint linearly to ``z_to(link)`` over ``seconds``."""
    start = {link.uav: link.z_cmd for link in links}
    n = max(1, round(seconds / COMMAND_PERIOD_S))
    t_next = time.monotonic()
    for k in range(1, n + 1):
        if abort is not None and abort.is_set():
            return
        for link in links:
            z0 = start[link.uav]
            safe(partial(hover, link, 0.0, 0.0, 0.0, z0 + (z_to(link) - z0) * k / n))
        t_next += COMMAND_PERIOD_S
        time.sleep(max(0.0, t_next - time.monotonic()))


def safe(fn: Callable[[], object]) -> None:
    """Run ``fn``, reporting instead of raising (used where every UAV must still land)."""
    try:
        fn()
    except Exception as exc:  # a dead link must not keep the others from landing
        print(f"bridge: {type(exc).__name__}: {exc}", file=sys.stderr)


def land(links: list[Link], seconds: float) -> None:
    """Ramp down to the floor, then stop the motors and release the commander."""
    flying = [lk for lk in links if lk.cf is not None and lk.cf.link is not None]
    for lk in flying:
        with lk.send_lock:
            lk.publishing = False
    ramp([lk for lk in flying if lk.z_cmd > 0.0], lambda lk: 0.0, seconds, None)
    for lk in flying:
        safe(lk.cf.commander.send_stop_setpoint)
        safe(lk.cf.commander.send_notify_setpoint_stop)


def kill_motors(links: list[Link]) -> None:
    """The kill switch: motors off now."""
    for lk in links:
        if lk.cf is not None and lk.cf.link is not None:
            for _ in range(3):
                safe(lk.cf.commander.send_stop_setpoint)
