"""The bridge: real (or CRTP-simulated) Crazyflies standing in for the world.

``nanoswarm bridge --uri URI [--uri URI ...] --connect ZENOH --run RUN [--ids ID ...]``

For each URI (``radio://0/80/2M/E7E7E7E701`` with a Crazyradio, ``udp://127.0.0.1:<port>``
for :mod:`world.crtp`) it connects with cflib, checks the Flow and Multi-ranger decks,
resets the Kalman estimator (``kalman.resetEstimation`` 1 then 0) and waits for it to
converge, starts two log blocks at 10 Hz (``range.front/back/left/right/up/zrange`` as
uint16: 12 bytes; ``stateEstimate.x/y/yaw`` and ``pm.vbat`` as float: 16 bytes — each
within cflib's 26 data bytes a block), and takes off to its height with a ramp of hover
setpoints. While flying, each pair of log samples becomes the agent's
:class:`~protocol.messages.SensorFrame` on ``keys.sensor(run, id)`` (the tick counts up from
0, ``t_s`` is the Crazyflie's log clock), and the agent's
:class:`~protocol.messages.Setpoint` on ``keys.setpoint(run, id)`` is sent at 20 Hz with
``send_hover_setpoint``: vx, vy [m/s] clipped to ``--max-speed``, the yaw rate converted
from rad/s to deg/s (positive CCW; see :func:`_yawrate_sign`), the UAV's height. With no
setpoint for ``HOLD_S`` the UAV hovers. Radio packets between agents go through a
:class:`~world.medium.Medium` on the host, one medium tick per 0.1 s.

It lands every UAV (a height ramp down to 0, then a stop setpoint) when the duration is
over or the monitor has acknowledged a simulated mission's final tick
(``keys.monitor_done``), on SIGINT/SIGTERM (Ctrl-C), when a link is lost or silent, when a
UAV leaves the geofence or its battery is low, and on any error: always, from a ``finally``. SIGQUIT
(Ctrl-\\) is the kill switch: motors off at once, no landing.

Exit status: 0 at the end of ``--duration``, 130 when interrupted, 1 for a failure
(connection, decks, estimator, safety landing), 2 for bad input.
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import signal
import sys
import threading
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from types import FrameType
from typing import Any

import numpy as np
import zenoh

from protocol import keys
from protocol.lifecycle import OneLineParser, die_with_parent, stop_on_signals
from protocol.messages import (
    MAX_RADIO_ITEMS,
    MAX_UAVS,
    NO_RETURN_MM,
    MessageError,
    SensorFrame,
    Setpoint,
    decode_as,
)
from protocol.zconfig import PEER_LISTEN_HELP, open_client
from world.medium import Medium, MediumParams
from world.sim import flight_heights

COMMAND_PERIOD_S = 0.05  # the commander's setpoint rate: 20 Hz
LOG_PERIOD_MS = 100  # 10 Hz, a multiple of the firmware's 10 ms period unit
RADIO_DT_S = 0.1  # one medium tick per sensor period
HOLD_S = 0.5  # a setpoint older than this is replaced by hover
CONNECT_TIMEOUT_S = 10.0
PARAMS_TIMEOUT_S = 10.0
LOG_START_TIMEOUT_S = 3.0
ESTIMATOR_TIMEOUT_S = 10.0
ESTIMATOR_WINDOW = 10  # samples whose spread must be below the threshold
ESTIMATOR_SPREAD_M2 = 1e-3
SILENT_LINK_S = 1.0  # no log data for this long while flying → land
LOW_BATTERY_SAMPLES = 10  # consecutive samples below --min-vbat → land
PAIR_TOLERANCE_MS = 50  # the two blocks of one period are this close in firmware time
RANGE_VARS = ("front", "back", "left", "right", "up", "zrange")
STATE_VARS = ("stateEstimate.x", "stateEstimate.y", "stateEstimate.yaw")
DECKS = ("deck.bcFlow2", "deck.bcMultiranger")


def _yawrate_sign() -> float:
    """+1 when cflib's ``send_hover_setpoint`` takes the yaw rate positive CCW.

    cflib ≥ 0.1.28 (with ``TYPE_HOVER_LEGACY``) sends the firmware's hover type 10 unchanged,
    or the legacy type 5 negated to firmware older than CRTP 9 (whose decoder negates it
    back): positive is CCW either way. Older cflib sent type 5 unchanged: positive was CW.
    """
    from cflib.crazyflie import commander

    return 1.0 if hasattr(commander, "TYPE_HOVER_LEGACY") else -1.0


class BridgeError(RuntimeError):
    """A Crazyflie that cannot fly: no link, missing deck, estimator not converging."""


@dataclass(frozen=True)
class BridgeOptions:
    """Everything the bridge needs, in SI units (seconds, metres, volts)."""

    uris: tuple[str, ...]
    ids: tuple[int, ...]
    connect: str
    run: str
    height_m: float = 0.4
    height_step_m: float = 0.1
    max_height_m: float = 2.0
    takeoff_s: float = 2.0
    land_s: float = 2.0
    duration_s: float = 0.0  # 0: until interrupted
    max_speed: float = 0.5
    max_yaw_rate_dps: float = 90.0
    geofence_m: float = 0.0  # 0: off
    min_vbat: float = 3.2
    seed: int = 0
    loss: float = 0.0
    wait_agents_s: float = 30.0
    as_world: bool = False
    check_decks: bool = True
    cache_dir: str | None = None


def _diff24(a: int, b: int) -> int:
    """``a - b`` of two 24-bit wrapping millisecond timestamps."""
    return ((a - b + (1 << 23)) & 0xFFFFFF) - (1 << 23)


@dataclass
class _Link:
    """One Crazyflie: its cflib object, the frames it produces and the setpoints it gets."""

    uav: int
    index: int
    uri: str
    height_m: float
    cf: Any = None
    lock: threading.Lock = field(default_factory=threading.Lock)
    send_lock: threading.Lock = field(default_factory=threading.Lock)
    last_tx: float = -math.inf
    publishing: bool = False
    tick: int = 0
    frames: int = 0
    t0_ms: int | None = None
    t_ms: int = 0
    last_raw_ms: int = 0
    pending: tuple[int, dict[str, float]] | None = None
    state: tuple[int, dict[str, float]] | None = None
    setpoint: Setpoint | None = None
    setpoint_rx: float = -math.inf
    outbox: list[bytes] = field(default_factory=list)
    inbox: list[bytes] = field(default_factory=list)
    last_log_rx: float = -math.inf
    lost: str | None = None
    low_vbat: int = 0
    min_vbat: float = 0.0
    yaw_sign: float = 1.0
    z_cmd: float = 0.0
    log_configs: list[Any] = field(default_factory=list)
    counters: dict[str, int] = field(
        default_factory=lambda: {
            "frames": 0,
            "log_samples": 0,
            "stale_pairs": 0,
            "setpoints_in": 0,
            "setpoints_rejected": 0,
            "commands_out": 0,
            "radio_in_dropped": 0,
        }
    )
    publish: Callable[[bytes], None] | None = None


def _connect(link: _Link, cache_dir: str | None) -> None:
    """Open the cflib link and wait (bounded) until the TOCs and parameter values are in."""
    from cflib.crazyflie import Crazyflie

    cf = Crazyflie(rw_cache=cache_dir)
    connected = threading.Event()
    fully = threading.Event()
    failed: list[str] = []

    def on_failed(uri: str, msg: str) -> None:
        failed.append(str(msg).splitlines()[0] if msg else "connection failed")
        connected.set()

    def on_lost(uri: str, msg: str) -> None:
        link.lost = str(msg).splitlines()[0] if msg else "link lost"

    cf.connected.add_callback(lambda uri: connected.set())
    cf.fully_connected.add_callback(lambda uri: fully.set())
    cf.connection_failed.add_callback(on_failed)
    cf.connection_lost.add_callback(on_lost)
    link.cf = cf
    cf.open_link(link.uri)
    if not connected.wait(CONNECT_TIMEOUT_S) or failed:
        reason = failed[0] if failed else f"no answer within {CONNECT_TIMEOUT_S:g} s"
        raise BridgeError(f"{link.uri}: {reason}")
    if not fully.wait(PARAMS_TIMEOUT_S):
        raise BridgeError(f"{link.uri}: parameters not received within {PARAMS_TIMEOUT_S:g} s")


def _check_decks(link: _Link) -> None:
    """Refuse to fly without the Flow deck v2 and the Multi-ranger deck."""
    toc = link.cf.param.toc
    for name in DECKS:
        if toc.get_element_by_complete_name(name) is None:
            raise BridgeError(f"{link.uri}: firmware has no parameter {name}")
        if str(link.cf.param.get_value(name, timeout=PARAMS_TIMEOUT_S)) != "1":
            raise BridgeError(f"{link.uri}: {name.split('.bc')[1]} deck not detected")


def _reset_estimator(link: _Link, stop: threading.Event) -> None:
    """``kalman.resetEstimation`` 1 then 0, then wait until the position variance settles."""
    from cflib.crazyflie.log import LogConfig

    cf = link.cf
    cf.param.set_value("kalman.resetEstimation", "1")
    time.sleep(0.1)
    cf.param.set_value("kalman.resetEstimation", "0")
    names = ("kalman.varPX", "kalman.varPY", "kalman.varPZ")
    if any(cf.log.toc.get_element_by_complete_name(n) is None for n in names):
        stop.wait(2.0)
        return
    history: list[tuple[float, ...]] = []
    settled = threading.Event()

    def on_data(ts: int, data: dict[str, float], conf: Any) -> None:
        history.append(tuple(float(data[n]) for n in names))
        recent = np.array(history[-ESTIMATOR_WINDOW:])
        spread = recent.max(axis=0) - recent.min(axis=0)
        if len(recent) >= ESTIMATOR_WINDOW and bool(np.all(spread < ESTIMATOR_SPREAD_M2)):
            settled.set()

    conf = LogConfig(name="variance", period_in_ms=LOG_PERIOD_MS)
    for n in names:
        conf.add_variable(n, "float")
    cf.log.add_config(conf)
    conf.data_received_cb.add_callback(on_data)
    conf.start()
    deadline = time.monotonic() + ESTIMATOR_TIMEOUT_S
    while not settled.is_set() and not stop.is_set() and time.monotonic() < deadline:
        settled.wait(0.05)
    conf.stop()
    conf.delete()
    if not settled.is_set() and not stop.is_set():
        raise BridgeError(f"{link.uri}: the estimator did not converge")


def _on_ranges(link: _Link, ts: int, data: dict[str, float]) -> None:
    now = time.monotonic()
    with link.lock:
        link.last_log_rx = now
        link.counters["log_samples"] += 1
        if link.pending is not None:  # its state sample never came: use the latest one
            link.counters["stale_pairs"] += 1
            _emit(link, link.pending, link.state)
        link.pending = (ts, data)
        if link.state is not None and abs(_diff24(ts, link.state[0])) <= PAIR_TOLERANCE_MS:
            _emit(link, link.pending, link.state)
            link.pending = None


def _on_state(link: _Link, ts: int, data: dict[str, float]) -> None:
    with link.lock:
        link.counters["log_samples"] += 1
        vbat = data.get("pm.vbat")
        link.low_vbat = link.low_vbat + 1 if vbat is not None and vbat < link.min_vbat else 0
        link.state = (ts, data)
        if link.pending is not None and abs(_diff24(ts, link.pending[0])) <= PAIR_TOLERANCE_MS:
            _emit(link, link.pending, link.state)
            link.pending = None


def _emit(
    link: _Link,
    ranges: tuple[int, dict[str, float]],
    state: tuple[int, dict[str, float]] | None,
) -> None:
    """Publish one SensorFrame (caller holds ``link.lock``)."""
    ts, r = ranges
    if link.t0_ms is None:
        # the Crazyflie's clock, unwrapped: frames are numbered by it (a simulated Crazyflie's
        # clock is the world's, so the agents' ticks are the world's)
        link.t0_ms, link.last_raw_ms, link.t_ms = ts, ts, ts
    link.t_ms += (ts - link.last_raw_ms) & 0xFFFFFF
    link.last_raw_ms = ts
    if not link.publishing or link.publish is None:
        return
    s = state[1] if state is not None else {}
    mm = tuple(
        int(min(max(int(r.get(f"range.{n}", NO_RETURN_MM)), 0), NO_RETURN_MM)) for n in RANGE_VARS
    )
    est = (
        float(s.get("stateEstimate.x", 0.0)),
        float(s.get("stateEstimate.y", 0.0)),
        math.radians(float(s.get("stateEstimate.yaw", 0.0))),
    )
    radio, link.inbox = link.inbox[:MAX_RADIO_ITEMS], link.inbox[MAX_RADIO_ITEMS:]
    # one tick a sample; re-synchronised to the Crazyflie's clock only when they part by
    # more than a tick (the log timer jitters by milliseconds around its 100 ms period)
    on_clock = round(link.t_ms / (RADIO_DT_S * 1000.0))
    if link.frames == 0 or abs(on_clock - link.tick) > 1:
        link.tick = on_clock
    frame = SensorFrame(
        tick=link.tick,
        t_s=link.t_ms / 1000.0,
        uav=link.uav,
        ranges_mm=mm,
        est=est,
        radio=tuple(radio),
    )
    link.tick += 1
    link.frames += 1
    link.counters["frames"] += 1
    link.publish(frame.encode())


def _start_logging(link: _Link) -> None:
    """The two 10 Hz log blocks; raise BridgeError unless both start within the timeout."""
    from cflib.crazyflie.log import LogConfig

    cf = link.cf
    ranges = LogConfig(name="ranges", period_in_ms=LOG_PERIOD_MS)
    for n in RANGE_VARS:
        ranges.add_variable(f"range.{n}", "uint16_t")
    state = LogConfig(name="state", period_in_ms=LOG_PERIOD_MS)
    for n in STATE_VARS:
        state.add_variable(n, "float")
    if cf.log.toc.get_element_by_complete_name("pm.vbat") is not None:
        state.add_variable("pm.vbat", "float")
    errors: list[str] = []
    for conf, handler in ((ranges, _on_ranges), (state, _on_state)):
        try:
            cf.log.add_config(conf)
        except (KeyError, AttributeError) as exc:
            raise BridgeError(f"{link.uri}: log block {conf.name}: {exc}") from None

        def on_data(ts: int, data: dict[str, float], c: Any, h: Any = handler) -> None:
            h(link, int(ts), data)

        conf.data_received_cb.add_callback(on_data)
        conf.error_cb.add_callback(lambda c, msg: errors.append(f"{c.name}: {msg}"))
        conf.start()
        link.log_configs.append(conf)
    deadline = time.monotonic() + LOG_START_TIMEOUT_S
    while time.monotonic() < deadline and not errors:
        if all(c.started for c in link.log_configs):
            return
        time.sleep(0.02)
    raise BridgeError(f"{link.uri}: log blocks did not start: {errors or 'timeout'}")


def _on_setpoint(link: _Link, opt: BridgeOptions, sample: zenoh.Sample) -> None:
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
        _safe(partial(_command, link, opt, time.monotonic()))


def _hover(
    link: _Link, vx: float, vy: float, yaw_dps: float, z: float, flying_only: bool = False
) -> None:
    """One hover setpoint; with ``flying_only`` not once landing has begun."""
    with link.send_lock:
        if flying_only and not link.publishing:
            return
        link.z_cmd = z
        link.last_tx = time.monotonic()
        link.cf.commander.send_hover_setpoint(vx, vy, yaw_dps, z)
        link.counters["commands_out"] += 1


def _command(link: _Link, opt: BridgeOptions, now: float) -> None:
    """Send the agent's latest setpoint, or hover when it is stale (only while flying)."""
    with link.lock:
        sp = link.setpoint if now - link.setpoint_rx <= HOLD_S else None
    if sp is None:
        _hover(link, 0.0, 0.0, 0.0, link.height_m, flying_only=True)
        return
    vx, vy = sp.vx, sp.vy
    speed = math.hypot(vx, vy)
    if speed > opt.max_speed:
        vx, vy = vx * opt.max_speed / speed, vy * opt.max_speed / speed
    yaw = max(-opt.max_yaw_rate_dps, min(opt.max_yaw_rate_dps, math.degrees(sp.yaw_rate)))
    _hover(link, vx, vy, link.yaw_sign * yaw, link.height_m, flying_only=True)


def _ramp(
    links: list[_Link],
    z_to: Callable[[_Link], float],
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
            _safe(partial(_hover, link, 0.0, 0.0, 0.0, z0 + (z_to(link) - z0) * k / n))
        t_next += COMMAND_PERIOD_S
        time.sleep(max(0.0, t_next - time.monotonic()))


def _safe(fn: Callable[[], object]) -> None:
    """Run ``fn``, reporting instead of raising (used where every UAV must still land)."""
    try:
        fn()
    except Exception as exc:  # a dead link must not keep the others from landing
        print(f"bridge: {type(exc).__name__}: {exc}", file=sys.stderr)


def _land(links: list[_Link], seconds: float) -> None:
    """Ramp down to the floor, then stop the motors and release the commander."""
    flying = [lk for lk in links if lk.cf is not None and lk.cf.link is not None]
    for lk in flying:
        with lk.send_lock:
            lk.publishing = False
    _ramp([lk for lk in flying if lk.z_cmd > 0.0], lambda lk: 0.0, seconds, None)
    for lk in flying:
        _safe(lk.cf.commander.send_stop_setpoint)
        _safe(lk.cf.commander.send_notify_setpoint_stop)


def _kill(links: list[_Link]) -> None:
    """The kill switch: motors off now."""
    for lk in links:
        if lk.cf is not None and lk.cf.link is not None:
            for _ in range(3):
                _safe(lk.cf.commander.send_stop_setpoint)


def _wait_agents(session: zenoh.Session, opt: BridgeOptions, stop: threading.Event) -> None:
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


def run_bridge(
    session: zenoh.Session,
    opt: BridgeOptions,
    stop: threading.Event,
    kill: threading.Event | None = None,
    report: Callable[[str], None] | None = None,
) -> int:
    """Fly the Crazyflies of ``opt`` for the agents of ``opt.run``; return the exit status."""
    import cflib.crtp

    yaw_sign = _yawrate_sign()
    kill = kill or threading.Event()
    say = report or (lambda msg: print(f"bridge: {msg}", file=sys.stderr))
    if opt.cache_dir is None:  # cflib warns on every connect that it cannot cache
        logging.getLogger("cflib.crazyflie.toccache").setLevel(logging.ERROR)
    cflib.crtp.init_drivers()
    heights = flight_heights(len(opt.uris), opt.height_m, opt.height_step_m, opt.max_height_m)
    levels = len(set(heights.round(3)))
    if opt.height_step_m > 0 and levels < len(heights):
        say(
            f"{len(heights)} UAVs share {levels} heights "
            f"({opt.height_m:g}-{heights.max():g} m under --max-height {opt.max_height_m:g})"
        )
    links = [
        _Link(
            uav=u,
            index=i,
            uri=uri,
            height_m=float(heights[i]),
            min_vbat=opt.min_vbat,
            yaw_sign=yaw_sign,
        )
        for i, (u, uri) in enumerate(zip(opt.ids, opt.uris, strict=True))
    ]
    medium = Medium(
        len(links), RADIO_DT_S, np.random.default_rng(opt.seed), MediumParams(loss=opt.loss)
    )
    block = zenoh.CongestionControl.BLOCK
    resources: list[Any] = [session.liveliness().declare_token(keys.alive(opt.run, "bridge", 0))]
    if opt.as_world:
        resources.append(session.liveliness().declare_token(keys.alive(opt.run, "world", 0)))
    over = threading.Event()  # a simulated world's mission has ended: land
    resources.append(session.declare_subscriber(keys.monitor_done(opt.run), lambda _: over.set()))
    status = 0
    previous_hook = threading.excepthook
    threading.excepthook = partial(_cflib_self_join_tolerated, previous_hook, say)
    try:
        for lk in links:
            pub = session.declare_publisher(
                keys.sensor(opt.run, lk.uav), congestion_control=block, express=True
            )
            resources.append(pub)
            lk.publish = pub.put
            resources.append(
                session.declare_subscriber(
                    keys.setpoint(opt.run, lk.uav), partial(_on_setpoint, lk, opt)
                )
            )
        for lk in links:
            _connect(lk, opt.cache_dir)
            if opt.check_decks:
                _check_decks(lk)
            _reset_estimator(lk, stop)
            _start_logging(lk)
            say(f"uav {lk.uav}: {lk.uri} connected, estimator reset, logging at 10 Hz")
        _wait_agents(session, opt, stop)
        if stop.is_set():
            return 130
        say("taking off")
        _ramp(links, lambda lk: lk.height_m, opt.takeoff_s, stop)
        for lk in links:
            lk.publishing = True
            lk.last_log_rx = time.monotonic()
        say("flying")
        status = _fly(links, medium, opt, stop, kill, over, say)
    except BridgeError as exc:
        say(str(exc))
        status = 1
    finally:
        if kill.is_set():
            _kill(links)
            say("killed: motors stopped")
        else:
            _land(links, opt.land_s)
            say("landed")
        for lk in links:
            if lk.cf is not None:
                _safe(lk.cf.close_link)
        for r in reversed(resources):
            _safe(r.undeclare)
        total = {k: sum(lk.counters[k] for lk in links) for k in links[0].counters}
        say(", ".join(f"{k} {v}" for k, v in total.items()))
        threading.excepthook = previous_hook
    if status == 0 and stop.is_set():
        status = 130
    return status


def _cflib_self_join_tolerated(
    previous: Callable[[threading.ExceptHookArgs], Any],
    say: Callable[[str], None],
    args: threading.ExceptHookArgs,
) -> None:
    """``threading.excepthook`` while the bridge runs: one line for a known cflib fault,
    the previous hook for anything else. cflib (0.1.34) sends its latency pings from a thread
    of their own; a link error met there closes the link from that thread, whose stop then
    joins the thread with itself ("cannot join current thread"). The link is lost either
    way, and the bridge deals with that (it lands the others)."""
    thread = args.thread
    if (
        args.exc_type is RuntimeError
        and "join current thread" in str(args.exc_value)
        and thread is not None
        and thread.name == "ping_thread"
    ):
        say("cflib's ping thread failed to join itself after a link error (a cflib fault)")
        return
    previous(args)


def _fly(
    links: list[_Link],
    medium: Medium,
    opt: BridgeOptions,
    stop: threading.Event,
    kill: threading.Event,
    over: threading.Event,
    say: Callable[[str], None],
) -> int:
    """The flight loop: setpoints at 20 Hz, the radio medium at 10 Hz, safety checks."""
    t_start = time.monotonic()
    t_next = t_start
    radio_tick = 0
    alive = np.ones(len(links), dtype=bool)
    while not stop.is_set() and not kill.is_set():
        now = time.monotonic()
        if opt.duration_s > 0 and now - t_start >= opt.duration_s:
            return 0
        if over.is_set():
            say("the mission is over")
            return 0
        for lk in links:
            if lk.lost is not None:
                say(f"uav {lk.uav}: link lost ({lk.lost}): landing all")
                return 1
            if now - lk.last_log_rx > SILENT_LINK_S:
                say(f"uav {lk.uav}: no log data for {SILENT_LINK_S:g} s: landing all")
                return 1
            if lk.low_vbat >= LOW_BATTERY_SAMPLES:
                say(f"uav {lk.uav}: battery below {opt.min_vbat:g} V: landing all")
                return 1
            if opt.geofence_m > 0 and lk.state is not None:
                s = lk.state[1]
                r = math.hypot(s.get("stateEstimate.x", 0.0), s.get("stateEstimate.y", 0.0))
                if r > opt.geofence_m:
                    say(f"uav {lk.uav}: {r:.2f} m from its start, outside the geofence")
                    return 1
            if now - lk.last_tx >= 0.9 * COMMAND_PERIOD_S:
                _command(lk, opt, now)
        if now - t_start >= radio_tick * RADIO_DT_S:
            for lk in links:
                with lk.lock:
                    out, lk.outbox = lk.outbox, []
                medium.send(lk.index, out)
            inboxes = medium.deliver(alive, radio_tick)
            for lk in links:
                with lk.lock:
                    room = 4 * MAX_RADIO_ITEMS - len(lk.inbox)
                    lk.counters["radio_in_dropped"] += max(0, len(inboxes[lk.index]) - room)
                    lk.inbox.extend(inboxes[lk.index][: max(room, 0)])
            radio_tick += 1
        t_next += COMMAND_PERIOD_S
        wait = t_next - time.monotonic()
        if wait < -COMMAND_PERIOD_S:
            t_next = time.monotonic()
        stop.wait(max(0.0, wait))
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="nanoswarm bridge", description="fly Crazyflies for the agents of a run")
    p.add_argument("--uri", action="append", required=True, help="cflib URI, once per UAV")
    p.add_argument("--connect", required=True, help="router locator, e.g. tcp/127.0.0.1:7447")
    p.add_argument("--peer-listen", default=None, help=PEER_LISTEN_HELP)
    p.add_argument("--run", required=True)
    p.add_argument("--ids", type=int, nargs="+", default=None, help="agent ids (default 0..N-1)")
    p.add_argument("--height", type=float, default=0.4, help="height of the first UAV [m]")
    p.add_argument("--height-step", type=float, default=0.1, help="extra height per UAV [m]")
    p.add_argument(
        "--max-height",
        type=float,
        default=2.0,
        help="no UAV above this [m]: the steps start again at --height",
    )
    p.add_argument("--takeoff-s", type=float, default=2.0)
    p.add_argument("--land-s", type=float, default=2.0)
    p.add_argument("--duration", type=float, default=0.0, help="seconds of flight, 0 = until ^C")
    p.add_argument("--max-speed", type=float, default=0.5, help="[m/s]")
    p.add_argument("--max-yaw-rate", type=float, default=90.0, help="[deg/s]")
    p.add_argument("--geofence", type=float, default=0.0, help="radius from start [m], 0 = off")
    p.add_argument("--min-vbat", type=float, default=3.2, help="land below this battery [V]")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--loss", type=float, default=0.0, help="extra radio loss in the medium")
    p.add_argument("--wait-agents", type=float, default=30.0, help="[s], 0 = do not wait")
    p.add_argument("--as-world", action="store_true", help="also hold the world's token")
    p.add_argument("--no-deck-check", action="store_true")
    p.add_argument("--cache", default=_default_cache(), help="cflib TOC cache folder ('' for none)")
    return p


def _options(args: argparse.Namespace) -> BridgeOptions:
    """Validated options; ValueError names the bad input."""
    uris = tuple(args.uri)
    ids = tuple(args.ids) if args.ids is not None else tuple(range(len(uris)))
    if len(ids) != len(uris):
        raise ValueError(f"--ids: {len(ids)} ids for {len(uris)} URIs")
    if len(set(ids)) != len(ids) or not all(0 <= i < MAX_UAVS for i in ids):
        raise ValueError(f"--ids {' '.join(map(str, ids))}: must be distinct, 0..{MAX_UAVS - 1}")
    for u in uris:
        if not u.startswith(("radio://", "udp://", "usb://", "tcp://")):
            raise ValueError(f"--uri {u!r}: not a cflib URI")
    checks = {
        "--height": (args.height, 0.1, 2.0),
        "--height-step": (args.height_step, 0.0, 0.5),
        "--max-height": (args.max_height, 0.1, 3.0),
        "--takeoff-s": (args.takeoff_s, 0.1, 30.0),
        "--land-s": (args.land_s, 0.1, 30.0),
        "--duration": (args.duration, 0.0, 86400.0),
        "--max-speed": (args.max_speed, 0.0, 2.0),
        "--max-yaw-rate": (args.max_yaw_rate, 0.0, 360.0),
        "--geofence": (args.geofence, 0.0, 1000.0),
        "--min-vbat": (args.min_vbat, 0.0, 4.2),
        "--loss": (args.loss, 0.0, 0.999),
        "--wait-agents": (args.wait_agents, 0.0, 3600.0),
    }
    for name, (v, lo, hi) in checks.items():
        if not (math.isfinite(v) and lo <= v <= hi):
            raise ValueError(f"{name} {v}: must be in [{lo:g}, {hi:g}]")
    if args.max_height < args.height:
        raise ValueError(f"--max-height {args.max_height}: below --height {args.height}")
    if 0.0 < args.height_step < 0.01:
        raise ValueError(f"--height-step {args.height_step}: 0, or at least 0.01 m")
    keys.run_prefix(args.run)
    return BridgeOptions(
        uris=uris,
        ids=ids,
        connect=args.connect,
        run=args.run,
        height_m=args.height,
        height_step_m=args.height_step,
        max_height_m=args.max_height,
        takeoff_s=args.takeoff_s,
        land_s=args.land_s,
        duration_s=args.duration,
        max_speed=args.max_speed,
        max_yaw_rate_dps=args.max_yaw_rate,
        geofence_m=args.geofence,
        min_vbat=args.min_vbat,
        seed=args.seed,
        loss=args.loss,
        wait_agents_s=args.wait_agents,
        as_world=args.as_world,
        check_decks=not args.no_deck_check,
        cache_dir=args.cache or None,
    )


def _default_cache() -> str:
    """``$XDG_CACHE_HOME/nanoswarm/cflib`` (``~/.cache/...``): TOCs by CRC, for fast connects."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "nanoswarm", "cflib")


def main(argv: list[str] | None = None) -> int:
    """``nanoswarm bridge``: see the module docstring."""
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:
        return int(exc.code) if isinstance(exc.code, int) else 2
    try:
        opt = _options(args)
    except ValueError as exc:
        print(f"nanoswarm bridge: {exc}", file=sys.stderr)
        return 2
    die_with_parent()
    stop = stop_on_signals()
    kill = threading.Event()

    def on_quit(signum: int, frame: FrameType | None) -> None:
        kill.set()
        stop.set()

    signal.signal(signal.SIGQUIT, on_quit)
    # old firmware makes cflib warn on every legacy setpoint: once is enough
    warnings.filterwarnings("once", category=DeprecationWarning, module=r"cflib\..*")
    with open_client(opt.connect, args.peer_listen) as session:
        return run_bridge(session, opt, stop, kill)


if __name__ == "__main__":
    sys.exit(main())
