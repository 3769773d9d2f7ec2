"""The bridge: real (or CRTP-simulated) Crazyflies standing in for the world.

``nanoswarm bridge --uri URI [--uri URI ...] --connect ZENOH --run RUN [--ids ID ...]``

For each URI (``radio://0/80/2M/E7E7E7E701`` with a Crazyradio, ``udp://127.0.0.1:<port>``
for :mod:`world.crtp`) it connects with cflib, checks the Flow and Multi-ranger decks,
resets the Kalman estimator, starts logging at 10 Hz (:mod:`deploy.bridge_link`), and takes
off to its height with a ramp of hover setpoints. While flying, each pair of log samples
becomes the agent's :class:`~protocol.messages.SensorFrame` on ``keys.sensor(run, id)``
(``t_s`` is the Crazyflie's log clock), and the agent's
:class:`~protocol.messages.Setpoint` on ``keys.setpoint(run, id)`` is sent at 20 Hz as a
hover setpoint (:mod:`deploy.bridge_commander`). Radio packets between agents go through a
:class:`~world.medium.Medium` on the host, one medium tick per sensor period
(:data:`~protocol.messages.TICK_S`).

It lands every UAV (a height ramp down to 0, then a stop setpoint) when the duration is
over or the monitor has acknowledged a simulated mission's final tick
(``keys.monitor_done``), on SIGINT/SIGTERM (Ctrl-C), when a link is lost or silent, when a
UAV leaves the geofence or its battery is low, and on any error: always, from a ``finally``.
SIGQUIT (Ctrl-\\) is the kill switch: motors off at once, no landing.

Exit status: 0 at the end of ``--duration``, 130 when interrupted, 1 for a failure
(connection, decks, estimator, safety landing), 2 for bad input.
"""

from __future__ import annotations

import logging
import math
import signal
import sys
import threading
import time
import warnings
from collections.abc import Callable
from functools import partial
from types import FrameType
from typing import Any

import numpy as np
import zenoh

from deploy.bridge_commander import (
    COMMAND_PERIOD_S,
    command,
    kill_motors,
    land,
    on_setpoint,
    ramp,
    safe,
)
from deploy.bridge_link import (
    BridgeError,
    Link,
    cflib_self_join_tolerated,
    check_decks,
    connect,
    reset_estimator,
    start_logging,
    yawrate_sign,
)
from deploy.bridge_options import BridgeOptions, build_parser, options
from protocol import keys
from protocol.access import BRIDGE
from protocol.lifecycle import die_with_parent, set_from_handler, stop_on_signals
from protocol.messages import MAX_RADIO_ITEMS, TICK_S
from protocol.zconfig import open_client, tls_option
from world.medium import Medium, MediumParams
from world.sim import flight_heights

SILENT_LINK_S = 1.0  # no log data for this long while flying → land
LOW_BATTERY_SAMPLES = 10  # consecutive samples below --min-vbat → land


class Bridge:
    """One flight of the bridge, as phases: :meth:`open` (the Zenoh side), :meth:`connect`
    (each Crazyflie ready to fly), :meth:`take_off`, :meth:`fly`, :meth:`close` (land, or
    the kill switch, then let go of everything)."""

    def __init__(
        self,
        session: zenoh.Session,
        opt: BridgeOptions,
        stop: threading.Event,
        kill: threading.Event,
        say: Callable[[str], None],
    ) -> None:
        self.session = session
        self.opt = opt
        self.stop = stop
        self.kill = kill
        self.say = say
        heights = flight_heights(len(opt.uris), opt.height_m, opt.height_step_m, opt.max_height_m)
        levels = len(set(heights.round(3)))
        if opt.height_step_m > 0 and levels < len(heights):
            say(
                f"{len(heights)} UAVs share {levels} heights "
                f"({opt.height_m:g}-{heights.max():g} m under --max-height {opt.max_height_m:g})"
            )
        yaw_sign = yawrate_sign()
        self.links = [
            Link(
                uav=u,
                index=i,
                uri=uri,
                height_m=float(heights[i]),
                min_vbat=opt.min_vbat,
                yaw_sign=yaw_sign,
            )
            for i, (u, uri) in enumerate(zip(opt.ids, opt.uris, strict=True))
        ]
        rng = np.random.default_rng(opt.seed)
        self.medium = Medium(len(self.links), TICK_S, rng, MediumParams(loss=opt.loss))
        self.alive = np.ones(len(self.links), dtype=bool)  # the medium's receivers
        self.over = threading.Event()  # a simulated world's mission has ended: land
        self.resources: list[Any] = []

    def run(self) -> int:
        """Every phase; the exit status."""
        status = 0
        previous_hook = threading.excepthook
        threading.excepthook = partial(cflib_self_join_tolerated, previous_hook, self.say)
        try:
            self.open()
            self.connect()
            wait_agents(self.session, self.opt, self.stop)
            if self.stop.is_set():
                return 130
            self.take_off()
            status = self.fly()
        except BridgeError as exc:
            self.say(str(exc))
            status = 1
        finally:
            self.close()
            threading.excepthook = previous_hook
        if status == 0 and self.stop.is_set():
            status = 130
        return status

    def open(self) -> None:
        """The tokens, the monitor's word, and each UAV's sensor topic and setpoints."""
        s, run, block = self.session, self.opt.run, zenoh.CongestionControl.BLOCK
        self.resources.append(s.liveliness().declare_token(keys.alive(run, "bridge", 0)))
        if self.opt.as_world:
            self.resources.append(s.liveliness().declare_token(keys.alive(run, "world", 0)))
        over = s.declare_subscriber(keys.monitor_done(run), lambda _: self.over.set())
        self.resources.append(over)
        for lk in self.links:
            pub = s.declare_publisher(
                keys.sensor(run, lk.uav), congestion_control=block, express=True
            )
            self.resources.append(pub)
            lk.publish = pub.put
            on_sp = partial(on_setpoint, lk, self.opt.limits)
            self.resources.append(s.declare_subscriber(keys.setpoint(run, lk.uav), on_sp))

    def connect(self) -> None:
        """Connect, check the decks, reset the estimator and start logging, one by one."""
        for lk in self.links:
            connect(lk, self.opt.cache_dir)
            if self.opt.check_decks:
                check_decks(lk)
            reset_estimator(lk, self.stop)
            start_logging(lk)
            self.say(f"uav {lk.uav}: {lk.uri} connected, estimator reset, logging at 10 Hz")

    def take_off(self) -> None:
        self.say("taking off")
        ramp(self.links, lambda lk: lk.height_m, self.opt.takeoff_s, self.stop)
        for lk in self.links:
            lk.publishing = True
            lk.last_log_rx = time.monotonic()
        self.say("flying")

    def fly(self) -> int:
        """The flight loop: setpoints at 20 Hz, the radio medium at 10 Hz, safety checks."""
        opt, t_start = self.opt, time.monotonic()
        t_next = t_start
        radio_tick = 0
        while not self.stop.is_set() and not self.kill.is_set():
            now = time.monotonic()
            if opt.duration_s > 0 and now - t_start >= opt.duration_s:
                return 0
            if self.over.is_set():
                self.say("the mission is over")
                return 0
            for lk in self.links:
                if not self._safe_to_fly(lk, now):
                    return 1
                if now - lk.last_tx >= 0.9 * COMMAND_PERIOD_S:
                    command(lk, opt.limits, now)
            if now - t_start >= radio_tick * TICK_S:
                self._radio(radio_tick)
                radio_tick += 1
            t_next += COMMAND_PERIOD_S
            wait = t_next - time.monotonic()
            if wait < -COMMAND_PERIOD_S:
                t_next = time.monotonic()
            self.stop.wait(max(0.0, wait))
        return 0

    def _safe_to_fly(self, lk: Link, now: float) -> bool:
        """False (and why) when UAV ``lk`` must land: link lost or silent, battery low,
        outside the geofence."""
        opt = self.opt
        if lk.lost is not None:
            self.say(f"uav {lk.uav}: link lost ({lk.lost}): landing all")
            return False
        if now - lk.last_log_rx > SILENT_LINK_S:
            self.say(f"uav {lk.uav}: no log data for {SILENT_LINK_S:g} s: landing all")
            return False
        if lk.low_vbat >= LOW_BATTERY_SAMPLES:
            self.say(f"uav {lk.uav}: battery below {opt.min_vbat:g} V: landing all")
            return False
        if opt.geofence_m > 0 and lk.state is not None:
            s = lk.state[1]
            r = math.hypot(s.get("stateEstimate.x", 0.0), s.get("stateEstimate.y", 0.0))
            if r > opt.geofence_m:
                self.say(f"uav {lk.uav}: {r:.2f} m from its start, outside the geofence")
                return False
        return True

    def _radio(self, radio_tick: int) -> None:
        """One medium tick: the agents' outboxes on the air, the deliveries to their inboxes."""
        for lk in self.links:
            with lk.lock:
                out, lk.outbox = lk.outbox, []
            self.medium.send(lk.index, out)
        inboxes = self.medium.deliver(self.alive, radio_tick)
        for lk in self.links:
            with lk.lock:
                room = 4 * MAX_RADIO_ITEMS - len(lk.inbox)
                lk.counters["radio_in_dropped"] += max(0, len(inboxes[lk.index]) - room)
                lk.inbox.extend(inboxes[lk.index][: max(room, 0)])

    def close(self) -> None:
        """Land (or kill the motors), close the links, let go of the Zenoh side."""
        if self.kill.is_set():
            kill_motors(self.links)
            self.say("killed: motors stopped")
        else:
            land(self.links, self.opt.land_s)
            self.say("landed")
        for lk in self.links:
            if lk.cf is not None:
                safe(lk.cf.close_link)
        for r in reversed(self.resources):
            safe(r.undeclare)
        total = {k: sum(lk.counters[k] for lk in self.links) for k in self.links[0].counters}
        self.say(", ".join(f"{k} {v}" for k, v in total.items()))


def run_bridge(
    session: zenoh.Session,
    opt: BridgeOptions,
    stop: threading.Event,
    kill: threading.Event | None = None,
    report: Callable[[str], None] | None = None,
) -> int:
    """Fly the Crazyflies of ``opt`` for the agents of ``opt.run``; return the exit status."""
    import cflib.crtp

    say = report or (lambda msg: print(f"bridge: {msg}", file=sys.stderr))
    if opt.cache_dir is None:  # cflib warns on every connect that it cannot cache
        logging.getLogger("cflib.crazyflie.toccache").setLevel(logging.ERROR)
    cflib.crtp.init_drivers()
    return Bridge(session, opt, stop, kill or threading.Event(), say).run()


def wait_agents(session: zenoh.Session, opt: BridgeOptions, stop: threading.Event) -> None:
    """Wait (bounded) until every agent's liveliness token is up."""
    if opt.wait_agents_s <= 0:
        return
    up: set[int] = set()
    lock = threading.Lock()

    def on_alive(sample: zenoh.Sample) -> None:
        parsed = keys.parse_alive(str(sample.key_expr))
        if parsed is None or parsed[0] != "agent" or not parsed[1].isdigit():
            return
        with lock:
            if sample.kind == zenoh.SampleKind.PUT:
                up.add(int(parsed[1]))
            else:
                up.discard(int(parsed[1]))

    sub = session.liveliness().declare_subscriber(keys.alive_all(opt.run), on_alive, history=True)
    try:
        deadline = time.monotonic() + opt.wait_agents_s
        while not stop.is_set() and time.monotonic() < deadline:
            with lock:
                if set(opt.ids) <= up:
                    return
            stop.wait(0.05)
        if not stop.is_set():
            raise BridgeError(f"agents {sorted(set(opt.ids) - up)} did not come up")
    finally:
        sub.undeclare()


def main(argv: list[str] | None = None) -> int:
    """``nanoswarm bridge``: see the module docstring."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code) if isinstance(exc.code, int) else 2
    try:
        opt = options(args)
    except ValueError as exc:
        print(f"nanoswarm bridge: {exc}", file=sys.stderr)
        return 2
    try:
        tls = tls_option(parser, args.tls, BRIDGE, opt.ids, [opt.connect, args.peer_listen])
    except SystemExit as exc:
        return int(exc.code) if isinstance(exc.code, int) else 2
    die_with_parent()
    stop = stop_on_signals()
    kill = threading.Event()

    def on_quit(signum: int, frame: FrameType | None) -> None:
        set_from_handler(kill)
        set_from_handler(stop)

    signal.signal(signal.SIGQUIT, on_quit)
    # old firmware makes cflib warn on every legacy setpoint: once is enough
    warnings.filterwarnings("once", category=DeprecationWarning, module=r"cflib\..*")
    with open_client(opt.connect, args.peer_listen, tls) as session:
        return run_bridge(session, opt, stop, kill)


if __name__ == "__main__":
    sys.exit(main())
