"""The agent process: one UAV's onboard software as its own OS process.

It subscribes only to its own sensor frames (it cannot reach truth), answers each with a
setpoint, and publishes telemetry for the monitor; a frame repeated (the world's lockstep
resends one it has no answer to) gets the same setpoint again, without a second decision.
It stops when the world's liveliness token has been gone for ``WORLD_GONE_GRACE_S``, on
SIGTERM/SIGINT, or after ``IDLE_TIMEOUT_S`` without a frame.
Malformed frames are counted and dropped.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import queue
import sys
import threading
import time

import numpy.ma  # noqa: F401 -- np.unique's first call imports it: load it before agents fork
import zenoh

from agent.onboard import AgentParams, Onboard
from protocol import keys
from protocol.layout import parse_layout
from protocol.lifecycle import (
    OneLineParser,
    batch_scheduling,
    die_with_parent,
    profiled,
    stop_on_signals,
)
from protocol.messages import MessageError, SensorFrame, decode_as
from protocol.zconfig import PEER_LISTEN_HELP, direct, open_client, wait_matching

IDLE_TIMEOUT_S = 30.0
_yield_cpu = getattr(os, "sched_yield", lambda: None)  # POSIX; elsewhere a no-op
MONITOR_MATCH_TIMEOUT_S = 2.0  # the first telemetry waits this long for the monitor's subscriber
WORLD_GONE_GRACE_S = 2.0  # two leases: a process frozen past its lease reconnects within it


def run_agent(
    session: zenoh.Session,
    run: str,
    uav: int,
    seed: int,
    stop: threading.Event,
    map_size: int = 100,
    layout: tuple[tuple[float, float, float], ...] | None = None,
) -> int:
    frames: queue.Queue[bytes] = queue.Queue(maxsize=256)
    dropped = [0]
    world_gone = threading.Event()

    def on_frame(sample: zenoh.Sample) -> None:
        try:
            frames.put_nowait(sample.payload.to_bytes())
        except queue.Full:  # 256 frames behind: the world has long given up on them
            dropped[0] += 1

    def on_world(sample: zenoh.Sample) -> None:
        # said in the log: a frozen agent that does not come back is otherwise silent
        if sample.kind == zenoh.SampleKind.DELETE:
            world_gone.set()
            print(f"agent: the world's token went ({time.strftime('%H:%M:%S')})", file=sys.stderr)
        else:  # back: e.g. this process was frozen past its lease and has reconnected
            if world_gone.is_set():
                print("agent: the world's token is back", file=sys.stderr)
            world_gone.clear()

    block = zenoh.CongestionControl.BLOCK
    sub = session.declare_subscriber(keys.sensor(run, uav), direct(on_frame))
    wsub = session.liveliness().declare_subscriber(keys.alive(run, "world", 0), on_world)
    sp_pub = session.declare_publisher(
        keys.setpoint(run, uav), congestion_control=block, express=True
    )
    tel_pub = session.declare_publisher(
        keys.telemetry(run, uav), congestion_control=block, express=True
    )
    token = session.liveliness().declare_token(keys.alive(run, "agent", uav))
    onboard = Onboard(uav, seed, AgentParams(map_size=map_size, layout=layout))
    idle = 0.0
    last_tick = -1  # the last tick answered, and its answer (for a repeated frame)
    last_sp: bytes | None = None
    repeats = 0
    tel_matched = False
    timing = {"tick_s": 0.0, "publish_s": 0.0, "ticks": 0.0}
    try:
        gone_for = 0.0
        while not stop.is_set() and idle < IDLE_TIMEOUT_S:
            try:
                # once the world is gone, answer what is queued (its final frame) and stop --
                # unless it comes back within WORLD_GONE_GRACE_S (a link lost and regained)
                data = frames.get(timeout=0.05 if world_gone.is_set() else 0.25)
            except queue.Empty:
                if world_gone.is_set():
                    gone_for += 0.05
                    if gone_for >= WORLD_GONE_GRACE_S:
                        print(
                            f"agent: stopping, the world has been gone {WORLD_GONE_GRACE_S} s",
                            file=sys.stderr,
                        )
                        break
                    continue
                gone_for = 0.0
                idle += 0.25
                continue
            idle = gone_for = 0.0
            try:
                frame = decode_as(data, SensorFrame)
            except MessageError:
                onboard.rejected += 1
                continue
            if frame.uav != uav:
                onboard.rejected += 1
                continue
            if frame.tick == last_tick and last_sp is not None:
                sp_pub.put(last_sp)  # the world sent it again (lockstep): the same answer
                repeats += 1
                continue
            last_tick = frame.tick
            t0 = time.perf_counter()
            sp = onboard.decide(frame)
            t1 = time.perf_counter()
            last_sp = sp.encode()
            sp_pub.put(last_sp)  # the world waits for this; the rest can follow
            # ... after the agents still deciding: with more agents than cores, one waiting
            # for a core decides before this one maps (paper mission, five interleaved pairs
            # of runs: 10.97 -> 10.20 s; 64 UAVs unchanged within noise)
            _yield_cpu()
            tel = onboard.finish(frame)
            if tel is not None:
                try:
                    data = tel.encode()
                except MessageError:  # maps too large for a message: send the pose alone
                    data = dataclasses.replace(tel, slam_map=None, coverage_map=None).encode()
                if not tel_matched:  # the world started on the monitor's token: it is there
                    tel_matched = True
                    if not wait_matching([tel_pub], MONITOR_MATCH_TIMEOUT_S, stop):
                        print("agent: no monitor subscribes to the telemetry", file=sys.stderr)
                tel_pub.put(data)
            timing["tick_s"] += t1 - t0
            timing["publish_s"] += time.perf_counter() - t1
            timing["ticks"] += 1
    finally:
        print(
            "agent: "
            + ", ".join(f"{k} {v:.2f}" for k, v in timing.items())
            + f", frames dropped (queue full) {dropped[0]}, repeated frames answered {repeats}",
            file=sys.stderr,
        )
        token.undeclare()
        sub.undeclare()
        wsub.undeclare()
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="nanoswarm agent", description="one UAV's onboard software")
    p.add_argument("--connect", required=True)
    p.add_argument("--peer-listen", default=None, help=PEER_LISTEN_HELP)
    p.add_argument("--run", required=True)
    p.add_argument("--id", type=int, required=True)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--map-size", type=int, default=100, help="SLAM map side [cells of 10 cm]")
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
    args = build_parser().parse_args(argv)
    die_with_parent()
    batch_scheduling()
    stop = stop_on_signals()
    with profiled("agent"), open_client(args.connect, args.peer_listen) as session:
        return run_agent(session, args.run, args.id, args.seed, stop, args.map_size, args.layout)


if __name__ == "__main__":
    sys.exit(main())
