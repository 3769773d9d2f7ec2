"""The monitor process: scores the mission against truth and writes the run's files.

It subscribes to truth and to every agent's telemetry, scores them (`deploy.scoring`),
feeds the recording (`deploy.outputs`), publishes progress for the launcher, and at the end
(the world's final tick, the world vanishing, or SIGTERM/SIGINT) writes ``summary.json``
(`deploy.summary`: every key, null where nothing defines it yet), then finishes the Rerun
recording and draws ``report.png`` and ``report.svg``. Malformed messages, and telemetry
whose UAV is not its key's, are counted and dropped.

With ``--faults FILE`` the summary's ``faults`` section lists what the schedule injects and
what the monitor observed (`deploy.fault_observer`); the launcher adds what it did.
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

from deploy.outputs import Outputs
from deploy.recording_budget import DEFAULT_BUDGET_MB, BudgetConfig
from deploy.scoring import Mission, Scorer
from deploy.summary import OptionsSummary, Summary, write_summary
from protocol import keys
from protocol.access import MONITOR
from protocol.lifecycle import OneLineParser, die_with_parent, profiled, stop_on_signals
from protocol.messages import TICK_S, MessageError, Telemetry, Truth, decode_as
from protocol.zconfig import PEER_LISTEN_HELP, TLS_HELP, open_client, tls_option
from world.faults import FaultError, load_faults
from world.worldfile import WorldError, load_world

FINAL_TELEMETRY_WAIT_S = 10.0  # only waited when an agent alive at the end is behind
NO_TRUTH_TIMEOUT_S = 120.0
PROGRESS_EVERY_S = 0.25
QUEUE_GET_S = 0.1  # how long the loop waits for a message before it looks at the clock


def progress_key(run: str) -> str:
    return keys.progress(run)


@dataclass(frozen=True)
class MonitorConfig:
    run: str  # the run's name in the key space
    mission: Mission
    out: Path  # the folder of summary.json, recording.rrd and report.png/.svg
    viewer_url: str | None = None  # gRPC URL of a live Rerun viewer
    budget_mb: float = DEFAULT_BUDGET_MB  # the recording's size budget [MB]


class Monitor:
    """The process's loop, from its subscriptions to its files; `run` lists the phases."""

    def __init__(self, session: zenoh.Session, config: MonitorConfig, stop: threading.Event):
        self.session = session
        self.config = config
        self.stop = stop
        self.scorer = Scorer(config.mission)
        self.queue: queue.Queue[tuple[str, Any]] = queue.Queue(maxsize=8192)
        self.world_seen = threading.Event()
        self.world_gone = threading.Event()
        self.outputs: Outputs | None = None
        self.final_at: float | None = None  # when the mission ended (monotonic clock)
        self.last_truth_wall = time.monotonic()
        self.last_progress = 0.0

    def run(self) -> int:
        """Score the run until its end, write its files; the exit status."""
        # 1. subscribe, announce the monitor, open the recording
        run = self.config.run
        subs = [
            self.session.declare_subscriber(keys.truth(run), self._on_truth),
            self.session.declare_subscriber(keys.telemetry_all(run), self._on_tel),
            self.session.liveliness().declare_subscriber(
                keys.alive_all(run), self._on_alive, history=True
            ),
        ]
        self.progress = self.session.declare_publisher(progress_key(run))
        self.done = self.session.declare_publisher(keys.monitor_done(run))
        token = self.session.liveliness().declare_token(keys.alive(run, "monitor", 0))
        t0 = time.monotonic()
        self._open_outputs()
        self.last_truth_wall = time.monotonic()
        # 2. the loop; 3. whatever ended it, the summary
        try:
            self._loop()
        finally:
            t_end = time.monotonic()
            summary = self.scorer.summary(t_end - t0)
            if self.outputs is not None:
                summary.recording = self.outputs.budget.summary()
            written = _write_summary(self.config.out, summary)
            token.undeclare()
            for s in subs:
                s.undeclare()
        # 4. the recording's end and the report
        status = self._close_outputs(summary, t_end)
        return status if written else 1

    # -- the subscribers' callbacks (Zenoh's threads): into the queue --------------------------

    def _on_truth(self, sample: zenoh.Sample) -> None:
        self.queue.put(("truth", sample.payload.to_bytes()))

    def _on_tel(self, sample: zenoh.Sample) -> None:
        self.queue.put(("tel", (keys.uav_of(str(sample.key_expr)), sample.payload.to_bytes())))

    def _on_alive(self, sample: zenoh.Sample) -> None:
        parsed = keys.parse_alive(str(sample.key_expr))
        if parsed is not None and parsed[0] == "world":
            self.queue.put(("world", sample.kind == zenoh.SampleKind.PUT))

    # -- the loop --------------------------------------------------------------------------------

    def _open_outputs(self) -> None:
        m = self.config.mission
        try:
            self.outputs = Outputs(
                m, self.config.out, self.config.viewer_url, BudgetConfig(self.config.budget_mb)
            )
        except Exception as exc:  # a recording failure must not cost the summary
            print(f"monitor: no recording ({type(exc).__name__}: {exc})", file=sys.stderr)

    def _loop(self) -> None:
        while not self.stop.is_set():
            now = time.monotonic()
            if self._ended(now):
                break
            try:
                kind, item = self.queue.get(timeout=QUEUE_GET_S)
            except queue.Empty:
                continue
            if kind == "world":
                self._world_alive(item)
                continue
            try:
                self._message(kind, item, now)
            except MessageError:
                self.scorer.rejected += 1
                continue
            if now - self.last_progress > PROGRESS_EVERY_S and self.scorer.last_truth is not None:
                self.last_progress = now
                payload = {
                    "t_s": self.scorer.last_truth.t_s,
                    "coverage": self.scorer.coverage.fraction,
                }
                self.progress.put(json.dumps(payload))

    def _ended(self, now: float) -> bool:
        """Whether the loop is over: the last telemetry is in (or overdue), or the world
        went silent."""
        if self.final_at is not None and self.scorer.telemetry_caught_up():
            return True
        if self.final_at is not None and now - self.final_at > FINAL_TELEMETRY_WAIT_S:
            behind = self.scorer.telemetry_behind()
            print(
                f"monitor: gave up waiting for the last telemetry of {behind} (agent: tick)",
                file=sys.stderr,
            )
            return True
        if self.world_gone.is_set() and self.final_at is None and self.queue.empty():
            # (what the world sent before it went is scored first: a loaded machine may have
            # left this loop far behind it)
            self.final_at = now
        return now - self.last_truth_wall > NO_TRUTH_TIMEOUT_S

    def _world_alive(self, up: bool) -> None:
        """The world's liveliness token came or went: its going ends the mission."""
        if up:
            self.world_seen.set()
        elif self.world_seen.is_set():
            self.world_gone.set()

    def _message(self, kind: str, item: Any, now: float) -> None:
        """Decode and score one message; raise `MessageError` for a malformed one, or for
        telemetry whose UAV is not its key's."""
        if kind == "truth":
            msg = decode_as(item, Truth)
            self.scorer.on_truth(msg)
            self.last_truth_wall = now
            if self.outputs is not None:
                self.outputs.truth(msg, self.scorer.coverage)
            if msg.final and self.final_at is None:
                self.final_at = now
                self.done.put(str(msg.tick))
        else:
            key_uav, data = item
            tel = decode_as(data, Telemetry)
            if tel.uav != key_uav:
                raise MessageError(f"telemetry of uav {tel.uav} on uav {key_uav}'s key")
            self.scorer.on_telemetry(tel)
            if self.outputs is not None and tel.uav < self.scorer.n:
                self.outputs.telemetry(tel, tel.tick * TICK_S, self.scorer.agents[tel.uav])

    def _close_outputs(self, summary: Summary, t_end: float) -> int:
        if self.outputs is None:
            return 0
        t_sum = time.monotonic()
        try:
            self.outputs.close(self.scorer, summary)
        except OSError as exc:
            where = exc.filename or self.config.out
            print(f"monitor: {where}: cannot write ({exc.strerror})", file=sys.stderr)
            return 1
        except Exception as exc:
            print(
                f"monitor: recording/report failed ({type(exc).__name__}: {exc})", file=sys.stderr
            )
            return 1
        print(
            f"monitor: final truth to loop end {t_end - (self.final_at or t_end):.2f} s, "
            f"summary {t_sum - t_end:.2f} s, recording and report "
            f"{time.monotonic() - t_sum:.2f} s",
            file=sys.stderr,
        )
        return 0


def _write_summary(out: Path, summary: Summary) -> bool:
    """``out/summary.json``, first of the run's files; whether it was written (a full disk
    is one line on stderr, naming the file)."""
    path = out / "summary.json"
    try:
        out.mkdir(parents=True, exist_ok=True)
        write_summary(path, summary)
    except OSError as exc:
        print(f"monitor: {path}: cannot write ({exc.strerror})", file=sys.stderr)
        return False
    return True


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="nanoswarm monitor", description="metrics, recording, summary")
    p.add_argument("--connect", required=True)
    p.add_argument("--peer-listen", default=None, help=PEER_LISTEN_HELP)
    p.add_argument("--tls", default=None, help=TLS_HELP)
    p.add_argument("--run", required=True)
    p.add_argument("--world", default="two_rooms")
    p.add_argument("--agents", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--viewer-url", default=None, help="gRPC URL of a live Rerun viewer")
    p.add_argument(
        "--recording-budget",
        type=float,
        default=DEFAULT_BUDGET_MB,
        help=f"the recording's size budget [MB] (default {DEFAULT_BUDGET_MB:g})",
    )
    p.add_argument(
        "--link",
        choices=("direct", "crtp"),
        default="direct",
        help="how agents reach their UAVs (reported in the summary)",
    )
    p.add_argument("--faults", default=None, help="fault schedule (JSON)")
    p.add_argument("--onboard", default="paper", help="the agents' onboard (for the summary)")
    p.add_argument("--explorer", default=None, help="their explorer (for the summary)")
    p.add_argument(
        "--options",
        type=json.loads,
        default=None,
        help="the run's other options for the summary, as a JSON object "
        '(e.g. \'{"duration_s": 180, "speed": 0}\'; keys: docs/summary.md, options.*)',
    )
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    uavs = range(max(args.agents, 0))
    tls = tls_option(parser, args.tls, MONITOR, uavs, [args.connect, args.peer_listen])
    die_with_parent()
    stop = stop_on_signals()
    # the monitor is off the lockstep's critical path (its queue absorbs a lag): let the
    # world and the agents have the CPU first
    os.nice(5)
    try:
        world = load_world(args.world)
        faults = load_faults(args.faults, args.agents) if args.faults else None
        options = OptionsSummary.given(
            args.options, Path(args.faults) if args.faults else None, args.viewer_url is not None
        )
    except (WorldError, FaultError, ValueError, TypeError) as exc:
        print(str(exc), file=sys.stderr)
        return 2
    mission = Mission(
        world, args.agents, args.seed, faults, args.link, args.onboard, args.explorer, options
    )
    if not 1.0 <= args.recording_budget < 1e6:
        parser.error(f"--recording-budget {args.recording_budget:g}: must be in [1, 1e6) MB")
    config = MonitorConfig(args.run, mission, args.out, args.viewer_url, args.recording_budget)
    with profiled("monitor"), open_client(args.connect, args.peer_listen, tls) as session:
        return Monitor(session, config, stop).run()


if __name__ == "__main__":
    status = main()
    # Everything is written and closed by now (summary, recording, report, the Zenoh
    # session); the interpreter's own teardown with rerun and matplotlib loaded is slow and
    # on the run's critical path: skip it.
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)
