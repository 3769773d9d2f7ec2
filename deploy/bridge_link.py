"""The bridge's link to one Crazyflie: the cflib connection and what travels over CRTP.

:func:`connect` opens the cflib link and waits for the TOCs and parameters;
:func:`check_decks` refuses to fly without the Flow deck v2 and the Multi-ranger deck;
:func:`reset_estimator` resets the Kalman estimator (``kalman.resetEstimation`` 1 then 0) and
waits for it to converge; :func:`start_logging` starts two log blocks at 10 Hz
(``range.front/back/left/right/up/zrange`` as uint16: 12 bytes; ``stateEstimate.x/y/yaw``
and ``pm.vbat`` as float: 16 bytes — each within cflib's 26 data bytes a block). Each pair
of log samples becomes the agent's :class:`~protocol.messages.SensorFrame`, numbered by the
Crazyflie's log clock (one tick a sample).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from protocol.messages import MAX_RADIO_ITEMS, NO_RETURN_MM, TICK_S, SensorFrame, Setpoint

#: the log blocks' period: one sample a tick, a multiple of the firmware's 10 ms period unit
LOG_PERIOD_MS = round(TICK_S * 1000)
CONNECT_TIMEOUT_S = 10.0
PARAMS_TIMEOUT_S = 10.0
LOG_START_TIMEOUT_S = 3.0
ESTIMATOR_TIMEOUT_S = 10.0
ESTIMATOR_WINDOW = 10  # samples whose spread must be below the threshold
ESTIMATOR_SPREAD_M2 = 1e-3
PAIR_TOLERANCE_MS = 50  # the two blocks of one period are this close in firmware time
RANGE_VARS = ("front", "back", "left", "right", "up", "zrange")
STATE_VARS = ("stateEstimate.x", "stateEstimate.y", "stateEstimate.yaw")
DECKS = ("deck.bcFlow2", "deck.bcMultiranger")


class BridgeError(RuntimeError):
    """A Crazyflie that cannot fly: no link, missing deck, estimator not converging."""


def yawrate_sign() -> float:
    """+1 when cflib's ``send_hover_setpoint`` takes the yaw rate positive CCW.

    cflib ≥ 0.1.28 (with ``TYPE_HOVER_LEGACY``) sends the firmware's hover type 10 unchanged,
    or the legacy type 5 negated to firmware older than CRTP 9 (whose decoder negates it
    back): positive is CCW either way. Older cflib sent type 5 unchanged: positive was CW.
    """
    from cflib.crazyflie import commander

    return 1.0 if hasattr(commander, "TYPE_HOVER_LEGACY") else -1.0


def _diff24(a: int, b: int) -> int:
    """``a - b`` of two 24-bit wrapping millisecond timestamps."""
    return ((a - b + (1 << 23)) & 0xFFFFFF) - (1 << 23)


@dataclass
class Link:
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


def connect(link: Link, cache_dir: str | None) -> None:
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


def check_decks(link: Link) -> None:
    """Refuse to fly without the Flow deck v2 and the Multi-ranger deck."""
    toc = link.cf.param.toc
    for name in DECKS:
        if toc.get_element_by_complete_name(name) is None:
            raise BridgeError(f"{link.uri}: firmware has no parameter {name}")
        if str(link.cf.param.get_value(name, timeout=PARAMS_TIMEOUT_S)) != "1":
            raise BridgeError(f"{link.uri}: {name.split('.bc')[1]} deck not detected")


def reset_estimator(link: Link, stop: threading.Event) -> None:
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


def _on_ranges(link: Link, ts: int, data: dict[str, float]) -> None:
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


def _on_state(link: Link, ts: int, data: dict[str, float]) -> None:
    with link.lock:
        link.counters["log_samples"] += 1
        vbat = data.get("pm.vbat")
        link.low_vbat = link.low_vbat + 1 if vbat is not None and vbat < link.min_vbat else 0
        link.state = (ts, data)
        if link.pending is not None and abs(_diff24(ts, link.pending[0])) <= PAIR_TOLERANCE_MS:
            _emit(link, link.pending, link.state)
            link.pending = None


def _emit(
    link: Link,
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
    on_clock = round(link.t_ms / (TICK_S * 1000.0))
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


def start_logging(link: Link) -> None:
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


def cflib_self_join_tolerated(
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
