"""The agent process: one UAV's onboard software as its own OS process.

It subscribes only to its own sensor frames (it cannot reach truth), answers each with a
setpoint, and publishes telemetry for the monitor; a frame repeated (the world's lockstep
resends one it has no answer to) gets the same setpoint again, without a second decision.
It stops when the world's liveliness token has been gone for ``WORLD_GONE_GRACE_S``, on
SIGTERM/SIGINT, or after ``IDLE_TIMEOUT_S`` without a frame.
Malformed frames are counted and dropped.

The onboard is the one ``--onboard`` names (and ``--explorer``, `agent.loader`), run by an
`agent.host.OnboardHost`. One that cannot be built exits with status 2 and one line before
the agent joins the run; one that fails in flight (`agent.host.OnboardError`) sends its
line in a last telemetry, logs it and exits with status 1: the world flies on without it.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import queue
import sys
import threading
import time
from dataclasses import dataclass

import numpy.ma  # noqa: F401 -- np.unique's first call imports it: load it before agents fork
import zenoh

from agent.host import OnboardError, OnboardHost
from agent.interface import OnboardConfig
from agent.loader import LoadError, OnboardChoice, resolve
from protocol import keys, map_window
from protocol.access import agent_name
from protocol.layout import parse_layout
from protocol.lifecycle import (
    OneLineParser,
    batch_scheduling,
    die_with_parent,
    profiled,
    stop_on_signals,
)
from protocol.messages import MessageError, SensorFrame, Telemetry, decode_as
from protocol.zconfig import (
    PEER_LISTEN_HELP,
    TLS_HELP,
    direct,
    open_client,
    tls_option,
    wait_matching,
)

IDLE_TIMEOUT_S = 30.0
_yield_cpu = getattr(os, "sched_yield", lambda: None)  # POSIX; elsewhere a no-op
MONITOR_MATCH_TIMEOUT_S = 2.0  # the first telemetry waits this long for the monitor's subscriber
WORLD_GONE_GRACE_S = 2.0  # two leases: a process frozen past its lease reconnects within it


@dataclass(frozen=True)
class AgentRole:
    """Who this process is in which run: the keys it uses."""

    run: str
    uav: int


class AgentLoop:
    """The agent's loop over its sensor frames, in phases: :meth:`next_frame` waits for one
    (and notices the world gone), :meth:`answer` decides and publishes the setpoint, then
    the telemetry; :meth:`close` logs the loop's counters and leaves the session clean."""

    def __init__(
        self, session: zenoh.Session, role: AgentRole, host: OnboardHost, stop: threading.Event
    ) -> None:
        self.role, self.host, self.stop = role, host, stop
        self.frames: queue.Queue[bytes] = queue.Queue(maxsize=256)
        self.dropped = 0  # frames lost to a full queue
        self.repeats = 0  # frames sent again by the world, answered with the same setpoint
        self.world_gone = threading.Event()
        self.failed: str | None = None  # the onboard's error, once it has failed
        self.last_tick = -1  # the last tick answered, and its answer (for a repeated frame)
        self.last_sp: bytes | None = None
        self.tel_matched = False
        self.timing = {"tick_s": 0.0, "publish_s": 0.0, "ticks": 0.0}
        run, uav, block = role.run, role.uav, zenoh.CongestionControl.BLOCK
        self.sub = session.declare_subscriber(keys.sensor(run, uav), direct(self._on_frame))
        self.wsub = session.liveliness().declare_subscriber(
            keys.alive(run, "world", 0), self._on_world
        )
        self.sp_pub = session.declare_publisher(
            keys.setpoint(run, uav), congestion_control=block, express=True
        )
        self.tel_pub = session.declare_publisher(
            keys.telemetry(run, uav), congestion_control=block, express=True
        )
        self.token = session.liveliness().declare_token(keys.alive(run, "agent", uav))

    def _on_frame(self, sample: zenoh.Sample) -> None:
        try:
            self.frames.put_nowait(sample.payload.to_bytes())
        except queue.Full:  # 256 frames behind: the world has long given up on them
            self.dropped += 1

    def _on_world(self, sample: zenoh.Sample) -> None:
        # said in the log: a frozen agent that does not come back is otherwise silent
        if sample.kind == zenoh.SampleKind.DELETE:
            self.world_gone.set()
            print(f"agent: the world's token went ({time.strftime('%H:%M:%S')})", file=sys.stderr)
        else:  # back: e.g. this process was frozen past its lease and has reconnected
            if self.world_gone.is_set():
                print("agent: the world's token is back", file=sys.stderr)
            self.world_gone.clear()

    def run(self) -> int:
        """Answer frames until stopped, idle for ``IDLE_TIMEOUT_S``, the world is gone (0) or
        the onboard has failed (1)."""
        try:
            while self.failed is None and (data := self.next_frame()) is not None:
                self.answer(data)
        finally:
            self.close()
        return 0 if self.failed is None else 1

    def next_frame(self) -> bytes | None:
        """The next frame's bytes, or None when the loop is to end."""
        idle = gone_for = 0.0
        while not self.stop.is_set() and idle < IDLE_TIMEOUT_S:
            gone = self.world_gone.is_set()
            try:
                # once the world is gone, answer what is queued (its final frame) and stop --
                # unless it comes back within WORLD_GONE_GRACE_S (a link lost and regained)
                return self.frames.get(timeout=0.05 if gone else 0.25)
            except queue.Empty:
                if not gone:
                    gone_for = 0.0
                    idle += 0.25
                    continue
                gone_for += 0.05
                if gone_for >= WORLD_GONE_GRACE_S:
                    print(
                        f"agent: stopping, the world has been gone {WORLD_GONE_GRACE_S} s",
                        file=sys.stderr,
                    )
                    return None
        return None

    def answer(self, data: bytes) -> None:
        """Decode a frame, publish its setpoint (once per tick), then its telemetry."""
        try:
            frame = decode_as(data, SensorFrame)
        except MessageError:
            self.host.rejected += 1
            return
        if frame.uav != self.role.uav:
            self.host.rejected += 1
            return
        if frame.tick == self.last_tick and self.last_sp is not None:
            self.sp_pub.put(self.last_sp)  # the world sent it again (lockstep): the same answer
            self.repeats += 1
            return
        self.last_tick = frame.tick
        t0 = time.perf_counter()
        try:
            sp = self.host.decide(frame)
        except OnboardError as exc:
            self._fail(frame, str(exc))
            return
        t1 = time.perf_counter()
        self.last_sp = sp.encode()
        self.sp_pub.put(self.last_sp)  # the world waits for this; the rest can follow
        # ... after the agents still deciding: with more agents than cores, one waiting for
        # a core decides before this one maps
        _yield_cpu()
        try:
            tel = self.host.finish(frame)
        except OnboardError as exc:
            self._fail(frame, str(exc))
            return
        if tel is not None:
            self._publish_telemetry(tel)
        self.timing["tick_s"] += t1 - t0
        self.timing["publish_s"] += time.perf_counter() - t1
        self.timing["ticks"] += 1

    def _fail(self, frame: SensorFrame, line: str) -> None:
        """The onboard failed: say so in the log and in a last telemetry; the loop ends."""
        self.failed = line
        print(f"agent {self.role.uav} failed: {line}", file=sys.stderr)
        self._publish_telemetry(Telemetry(frame.tick, self.role.uav, frame.est, error=line))

    def _publish_telemetry(self, tel: Telemetry) -> None:
        tel = map_window.crop(tel)  # the maps' untouched rows and columns stay home
        try:
            data = tel.encode()
        except MessageError:  # maps too large for a message: send the pose alone
            data = dataclasses.replace(tel, slam_map=None, coverage_map=None).encode()
        if not self.tel_matched:  # the world started on the monitor's token: it is there
            self.tel_matched = True
            if not wait_matching([self.tel_pub], MONITOR_MATCH_TIMEOUT_S, self.stop):
                print("agent: no monitor subscribes to the telemetry", file=sys.stderr)
        self.tel_pub.put(data)

    def close(self) -> None:
        """Log the loop's counters; undeclare the token and the subscribers."""
        print(
            "agent: "
            + ", ".join(f"{k} {v:.2f}" for k, v in self.timing.items())
            + f", frames dropped (queue full) {self.dropped},"
            + f" repeated frames answered {self.repeats}",
            file=sys.stderr,
        )
        self.token.undeclare()
        self.sub.undeclare()
        self.wsub.undeclare()


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="nanoswarm agent", description="one UAV's onboard software")
    p.add_argument("--connect", required=True)
    p.add_argument("--peer-listen", default=None, help=PEER_LISTEN_HELP)
    p.add_argument("--tls", default=None, help=TLS_HELP)
    p.add_argument("--run", required=True)
    p.add_argument("--id", type=int, required=True)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--map-size", type=int, default=100, help="SLAM map side [cells of 10 cm]")
    p.add_argument(
        "--onboard",
        default="paper",
        help="the onboard software: a registered name or module:Class (agent.loader)",
    )
    p.add_argument(
        "--explorer",
        default=None,
        help="replace the paper onboard's exploration step: a name or module:Class",
    )
    p.add_argument(
        "--layout",
        type=_layout_arg,
        default=None,
        help="start poses of agents 0, 1, ... as 'x,y,yaw;x,y,yaw;...' [m, m, rad], one frame",
    )
    return p


def _layout_arg(text: str) -> tuple[tuple[float, float, float], ...]:
    try:
        return parse_layout(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    name = agent_name(args.id)
    tls = tls_option(parser, args.tls, name, [args.id], [args.connect, args.peer_listen])
    die_with_parent()
    batch_scheduling()
    stop = stop_on_signals()
    config = OnboardConfig(map_size=args.map_size, layout=args.layout)
    try:  # before the agent joins the run: what is wrong with the onboard is bad input
        resolved = resolve(OnboardChoice(args.onboard, args.explorer))
        host = OnboardHost(resolved, args.id, args.seed, config)
    except (LoadError, OnboardError) as exc:
        print(f"nanoswarm agent: {exc}", file=sys.stderr)
        return 2
    with profiled("agent"), open_client(args.connect, args.peer_listen, tls) as session:
        return AgentLoop(session, AgentRole(args.run, args.id), host, stop).run()


if __name__ == "__main__":
    sys.exit(main())
