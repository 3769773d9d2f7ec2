"""The world process: steps the simulation and talks to agents and observers over Zenoh.

Each tick it publishes every live agent's :class:`SensorFrame`, collects the agents'
:class:`Setpoint` answers, steps the :class:`~world.sim.Simulation` and publishes
:class:`Truth` for observers. At ``speed == 0`` it waits for every live agent (lockstep; the
same seed gives the same run); at ``speed > 0`` it paces ticks at ``speed`` times real time
and applies whatever answers arrived. An agent is live while its liveliness token exists;
a dead or frozen one is noticed within the link lease (about 1 s) and no longer waited for;
one whose token comes back (a frozen process resumed, a restarted one) is waited for again.
In lockstep a frame not answered within half a second is sent again (an agent answers a
repeated tick from its cache), and a live agent is waited for up to 30 s: a loaded machine
slows the run but does not change it.

``--faults FILE`` applies the schedule's radio faults and sensor dropouts (the launcher applies
the process faults). When an agent's token comes back after a scheduled restart, the world
resets that UAV's flow-deck estimator: the new process starts a new map where it restarts.
Malformed setpoints are counted and dropped; the count travels to the monitor as an eighth
element of ``Truth.radio`` (after the medium's seven counters).
"""

from __future__ import annotations

import argparse
import contextlib
import math
import queue
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import zenoh

from protocol import keys
from protocol.lifecycle import (
    OneLineParser,
    announce_ready,
    die_with_parent,
    profiled,
    stop_on_signals,
)
from protocol.messages import MessageError, SensorFrame, Setpoint, Truth, decode_as
from protocol.zconfig import PEER_LISTEN_HELP, direct, open_client, wait_matching
from world.estimator import EstimatorParams
from world.faults import FaultError, FaultSchedule, load_faults
from world.medium import MediumParams
from world.sim import SimParams, Simulation
from world.worldfile import World, WorldError, load_world

READY_TIMEOUT_S = 60.0
#: lockstep: how long the world waits for a live agent's answer before stepping without it.
#: A dead or frozen agent's token goes within the lease (~1 s) and ends the wait sooner; an
#: agent that is alive but slow (a loaded machine) is waited for, so the run stays the seed's.
LOCKSTEP_ANSWER_TIMEOUT_S = 30.0
#: lockstep: a frame not answered within this is sent again (a frame published before the
#: router knew the agent's subscriber is lost; the agent answers a repeat from its cache)
LOCKSTEP_RESEND_S = 0.5
FINAL_ACK_TIMEOUT_S = 5.0
BRIDGE_LAND_TIMEOUT_S = 10.0  # CRTP: serve the Crazyflies this long for the bridge to land


@dataclass
class _Events:
    """Setpoints and liveliness changes from Zenoh's threads, in arrival order."""

    q: queue.Queue[tuple[str, object]] = field(default_factory=lambda: queue.Queue(maxsize=4096))
    rejected: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)

    def on_setpoint(self, sample: zenoh.Sample) -> None:
        try:
            msg = decode_as(sample.payload.to_bytes(), Setpoint)
        except MessageError:
            with self.lock:
                self.rejected += 1
            return
        try:
            self.q.put_nowait(("sp", msg))
        except queue.Full:  # runs on Zenoh's thread: never block it
            with self.lock:
                self.rejected += 1

    def on_alive(self, sample: zenoh.Sample) -> None:
        parsed = keys.parse_alive(str(sample.key_expr))
        if parsed is None:
            return
        up = sample.kind == zenoh.SampleKind.PUT
        self.q.put(("alive", (parsed[0], parsed[1], up)))


def run_world(
    session: zenoh.Session,
    run: str,
    world: World,
    n_agents: int,
    seed: int,
    duration_s: float,
    speed: float,
    loss: float,
    stop: threading.Event,
    wait_monitor: bool = True,
    faults: FaultSchedule | None = None,
    crtp_ports: list[int] | None = None,
    flow_drift: float = 1.0,
) -> int:
    """Fly one mission; return the process exit status.

    With ``crtp_ports`` (one simulated Crazyflie per UAV, see :mod:`world.crtp`) the agents
    are reached through the cflib bridge instead: the world feeds each endpoint's log
    variables and flies the hover setpoints its commander received, in real time; the
    Crazyflies' clock is the simulation's, so the bridge's frames carry the world's ticks.
    """
    params = SimParams(
        medium=MediumParams(loss=loss), estimator=EstimatorParams().scaled(flow_drift)
    )
    schedule = faults or FaultSchedule()
    sim = Simulation(world, n_agents, seed, params, schedule)
    ev = _Events()
    crtp = [CrtpLink(port, lambda: sim.t_s) for port in crtp_ports] if crtp_ports else None
    if crtp is not None:
        announce_ready("crtp")  # the Crazyflies listen: the bridge may connect
        if speed <= 0:
            speed = 1.0  # cflib and the radio run in real time
    acked = threading.Event()
    final_tick = round(duration_s / params.dt)

    def on_done(sample: zenoh.Sample) -> None:
        # the monitor acknowledges the final tick by its number; anything else is garbage
        data = sample.payload.to_bytes()
        if data.isdigit() and int(data[:12]) <= final_tick:
            acked.set()
        else:
            with ev.lock:
                ev.rejected += 1

    subs = [
        session.declare_subscriber(keys.monitor_done(run), on_done),
        session.declare_subscriber(keys.setpoints_all(run), direct(ev.on_setpoint)),
        session.liveliness().declare_subscriber(keys.alive_all(run), ev.on_alive, history=True),
    ]
    block = zenoh.CongestionControl.BLOCK
    sensor_pubs = [
        session.declare_publisher(keys.sensor(run, i), congestion_control=block, express=True)
        for i in range(n_agents)
    ]
    truth_pub = session.declare_publisher(keys.truth(run), congestion_control=block, express=True)
    token = session.liveliness().declare_token(keys.alive(run, "world", 0))
    alive = np.zeros(n_agents, dtype=bool)
    was_down = np.zeros(n_agents, dtype=bool)
    restarts_done = np.zeros(n_agents, dtype=np.int64)
    monitor_up = False
    bridge_up = False

    def handle_alive(role: str, ident: str, up: bool) -> None:
        nonlocal monitor_up, bridge_up
        if role == "agent" and ident.isdigit() and int(ident) < n_agents:
            i = int(ident)
            if up and was_down[i]:
                due = sum(1 for t in schedule.restarts_of(i) if t <= sim.t_s + 1e-9)
                if due > restarts_done[i]:
                    restarts_done[i] = due
                    sim.estimator.reset(i)
                    print(f"world: agent {i} restarted at {sim.t_s:.1f} s", file=sys.stderr)
                else:
                    print(f"world: agent {i} back at {sim.t_s:.1f} s", file=sys.stderr)
            elif not up and alive[i]:
                was_down[i] = True
                print(f"world: agent {i} gone at {sim.t_s:.1f} s", file=sys.stderr)
            alive[i] = up
        elif role == "monitor":
            monitor_up = up
        elif role == "bridge":
            bridge_up = up

    # 1. wait until every agent (and the monitor) is up
    deadline = time.monotonic() + READY_TIMEOUT_S
    while not stop.is_set() and time.monotonic() < deadline:
        if alive.all() and (monitor_up or not wait_monitor):
            break
        try:
            kind, item = ev.q.get(timeout=0.2)
        except queue.Empty:
            continue
        if kind == "alive":
            handle_alive(*item)  # type: ignore[misc]
    if not alive.any():
        print("world: no agent came up", file=sys.stderr)
        token.undeclare()
        return 1
    sim.alive[:] = alive
    # tokens are up; the subscriptions behind them may not have reached this session yet
    listened = [truth_pub] if monitor_up else []
    if crtp is None:
        listened += [sensor_pubs[i] for i in range(n_agents) if alive[i]]
    if not wait_matching(listened, max(deadline - time.monotonic(), 1.0), stop):
        print("world: a subscriber announced by its token has not been seen", file=sys.stderr)

    n_ticks = final_tick
    t_start = time.monotonic()
    sent_final = False
    timing = {"sense_publish_s": 0.0, "wait_s": 0.0, "step_s": 0.0}
    for tick in range(n_ticks + 1):
        if stop.is_set():
            break
        t_a = time.perf_counter()
        reading = sim.sense()
        live_ids = [i for i in range(n_agents) if alive[i]]
        sent: dict[int, bytes] = {}
        for i in live_ids if crtp is None else ():
            frame = SensorFrame(
                tick=tick,
                t_s=sim.t_s,
                uav=i,
                ranges_mm=tuple(int(v) for v in reading.ranges_mm[i]),
                est=(float(reading.est[i, 0]), float(reading.est[i, 1]), float(reading.est[i, 2])),
                radio=tuple(reading.inbox[i]),
            )
            sent[i] = frame.encode()
            sensor_pubs[i].put(sent[i])
        if crtp is not None:
            for i, link in enumerate(crtp):
                link.feed(reading.ranges_mm[i], reading.est[i], float(sim.heights[i]))
        final = tick == n_ticks
        t_b = time.perf_counter()
        timing["sense_publish_s"] += t_b - t_a
        # collect the answers — the final tick's too, so that every agent has finished it
        pending = set(live_ids) if crtp is None else set()
        lockstep = speed <= 0 or final
        if lockstep:
            tick_deadline = time.monotonic() + LOCKSTEP_ANSWER_TIMEOUT_S
        else:
            tick_deadline = t_start + (tick + 1) * params.dt / speed
        resend_at = time.monotonic() + LOCKSTEP_RESEND_S
        while pending and not stop.is_set():
            now = time.monotonic()
            if now >= tick_deadline:
                if lockstep:
                    print(
                        f"world: tick {tick}: no answer from {sorted(pending)} in "
                        f"{LOCKSTEP_ANSWER_TIMEOUT_S:.0f} s, stepping without",
                        file=sys.stderr,
                    )
                break
            if lockstep and now >= resend_at:
                for i in pending & sent.keys():
                    sensor_pubs[i].put(sent[i])
                resend_at = now + LOCKSTEP_RESEND_S
            try:
                wait = min(tick_deadline, resend_at) - now if lockstep else tick_deadline - now
                kind, item = ev.q.get(timeout=max(wait, 0.0))
            except queue.Empty:
                continue
            if kind == "alive":
                handle_alive(*item)  # type: ignore[misc]
                pending &= {i for i in range(n_agents) if alive[i]}
                continue
            sp = item
            assert isinstance(sp, Setpoint)
            if sp.tick == tick and sp.uav in pending:
                sim.command(sp.uav, sp.vx, sp.vy, sp.yaw_rate, sp.radio)
                pending.discard(sp.uav)
        if crtp is not None:
            _drain_alive(ev, handle_alive)
            if speed > 0 and not final:
                stop.wait(max(t_start + (tick + 1) * params.dt / speed - time.monotonic(), 0.0))
            for i, link in enumerate(crtp):
                vx, vy, yaw_rate = link.command()
                sim.command(i, vx, vy, yaw_rate, ())
        t_c = time.perf_counter()
        timing["wait_s"] += t_c - t_b
        # the tick's truth once the agents have answered: published while they decide, it
        # took a core from them (paper mission, five interleaved pairs: 10.29 -> 9.93 s)
        truth_pub.put(truth_message(sim, tick, final, reading.est, ev.rejected).encode())
        sent_final = final
        sim.alive[:] = alive
        if not final:
            sim.step()
        timing["step_s"] += time.perf_counter() - t_c
        if speed > 0 and not final:
            wait = t_start + (tick + 1) * params.dt / speed - time.monotonic()
            if wait > 0:
                stop.wait(wait)
    if not sent_final:
        truth_pub.put(truth_message(sim, sim.tick, True, sim.estimator.pose, ev.rejected).encode())
    print(
        "world: "
        + ", ".join(f"{k} {v:.2f}" for k, v in timing.items())
        + f", ticks {sim.tick}, missed setpoints {int(sim.missed_setpoints.sum())}"
        + f", rejected messages {ev.rejected}",
        file=sys.stderr,
    )
    # the session may drop what is still queued when it closes: wait for the monitor's word
    if monitor_up:
        acked.wait(FINAL_ACK_TIMEOUT_S)
    if crtp is not None:  # the bridge lands on the monitor's word: serve it until it has gone
        _drain_alive(ev, handle_alive)
        deadline = time.monotonic() + BRIDGE_LAND_TIMEOUT_S
        while bridge_up and not stop.is_set() and time.monotonic() < deadline:
            with contextlib.suppress(queue.Empty):
                kind, item = ev.q.get(timeout=0.05)
                if kind == "alive":
                    handle_alive(*item)  # type: ignore[misc]
    token.undeclare()
    for s in subs:
        s.undeclare()
    for link in crtp or ():
        link.close()
    return 0


def _drain_alive(ev: _Events, handle: Callable[[str, str, bool], None]) -> None:
    """Apply the liveliness changes queued so far (setpoints do not come this way in CRTP)."""
    while True:
        try:
            kind, item = ev.q.get_nowait()
        except queue.Empty:
            return
        if kind == "alive":
            handle(*item)  # type: ignore[misc]


class CrtpLink:
    """One simulated UAV served as a Crazyflie over CRTP/UDP (``udp://127.0.0.1:<port>``)."""

    def __init__(self, port: int, clock: Callable[[], float]) -> None:
        from world.crtp import Command, CrtpEndpoint

        self._lock = threading.Lock()
        self._cmd: Command | None = None

        def on_command(cmd: Command) -> None:
            with self._lock:
                self._cmd = cmd

        self.endpoint = CrtpEndpoint(port, on_command=on_command, clock=clock)
        self.endpoint.start()

    def feed(self, ranges_mm: np.ndarray, est: np.ndarray, height_m: float) -> None:
        """This tick's log variables: the ranger, the estimator (yaw in degrees)."""
        from world.crtp import SensorValues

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


def truth_message(
    sim: Simulation, tick: int, final: bool, est: np.ndarray, rejected: int = 0
) -> Truth:
    """The state at which the sensor frames of ``tick`` were taken."""
    from protocol.messages import RadioCounters

    m = sim.motion
    return Truth(
        tick=tick,
        t_s=sim.t_s,
        poses=tuple(tuple(float(v) for v in p) for p in m.pose),
        est=tuple(tuple(float(v) for v in p) for p in est),
        alive=tuple(bool(a) for a in sim.alive),
        wall_contacts=m.wall_contacts,
        uav_contacts=m.uav_contacts,
        radio=RadioCounters(*sim.medium.counters()),
        final=final,
        radio_bytes_by_uav=tuple(int(b) for b in sim.medium.bytes_by_uav),
        missed_setpoints=tuple(int(m) for m in sim.missed_setpoints),
        rejected_messages=int(rejected),
    )


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="nanoswarm world", description="the world process")
    p.add_argument("--connect", required=True, help="router locator, e.g. tcp/127.0.0.1:7447")
    p.add_argument("--peer-listen", default=None, help=PEER_LISTEN_HELP)
    p.add_argument("--run", required=True)
    p.add_argument("--world", default="two_rooms")
    p.add_argument("--agents", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=float, default=180.0)
    p.add_argument("--speed", type=float, default=0.0)
    p.add_argument("--loss", type=float, default=0.0)
    p.add_argument("--flow-drift", type=float, default=1.0, help="flow-deck errors times this")
    p.add_argument("--faults", default=None, help="fault schedule (JSON)")
    p.add_argument("--no-monitor", action="store_true", help="do not wait for a monitor")
    p.add_argument(
        "--crtp-ports",
        default=None,
        help="serve each UAV as a Crazyflie on udp://127.0.0.1:PORT (comma-separated, one a UAV)",
    )
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    die_with_parent()
    stop = stop_on_signals()
    try:
        world = load_world(args.world)
        faults = load_faults(args.faults, args.agents) if args.faults else None
    except (WorldError, FaultError) as exc:
        print(str(exc), file=sys.stderr)
        return 2
    with profiled("world"), open_client(args.connect, args.peer_listen) as session:
        return run_world(
            session,
            args.run,
            world,
            args.agents,
            args.seed,
            args.duration,
            args.speed,
            args.loss,
            stop,
            wait_monitor=not args.no_monitor,
            faults=faults,
            crtp_ports=[int(p) for p in args.crtp_ports.split(",")] if args.crtp_ports else None,
            flow_drift=args.flow_drift,
        )


if __name__ == "__main__":
    sys.exit(main())
