"""The launcher's supervision of a run: follow it until the world finishes, then judge its end.

The :class:`Supervisor` follows the world's clock on the truth topic (:class:`TruthClock`),
applies the process faults on the way, reports agents that die (the mission goes on without
them), draws the progress bar, and fails the run when the monitor or the router exits, or
the run overruns its wall-time budget. Once the world has finished and the monitor has
written the summary (its liveliness token goes), the agents and the router are released
while the monitor still writes its recording and report.
"""

from __future__ import annotations

import contextlib
import json
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, TextIO, cast

import zenoh

from deploy.children import MONITOR_FINISH_TIMEOUT_S, Child, killed_by
from deploy.monitor import progress_key
from deploy.process_faults import ProcessFaults
from deploy.specs import RunLink, RunOptions
from deploy.terminal import Progress
from protocol import access, keys
from protocol.messages import MessageError, Truth, decode_as
from protocol.zconfig import Tls, open_client

#: once the monitor has finished, the world's last duties: its final acknowledgement and
#: (``--crtp``) serving the Crazyflies while the bridge lands (world.process's 5 s and 10 s)
WORLD_FINISH_TIMEOUT_S = 30.0
#: a monitor that exited 0: how long its acknowledgement of the final tick may trail its exit
MONITOR_DONE_GRACE_S = 1.0
#: how often the supervisor looks when no truth message wakes it [s of wall time]
POLL_S = 0.1


class TruthClock:
    """The world's simulated time and its verdict on who is alive, from the truth topic."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.wake = threading.Event()
        self.tick = -1
        self.t_s = -1.0
        self.alive: tuple[bool, ...] = ()
        #: ``(agent, alive, sim time [s], monotonic wall time [s])`` of every change
        self.flips: list[tuple[int, bool, float, float]] = []
        #: monotonic wall time [s] of the first and the latest truth message (tick 0, the end)
        self.first_wall: float | None = None
        self.last_wall: float | None = None
        #: the supervisor wakes on a truth message only from this simulated time on [s] (the
        #: next process fault); otherwise it looks every `POLL_S` of wall time, not every tick
        self.wake_at_s = math.inf
        #: the monitor has acknowledged the final tick
        self.done = False

    def on_done(self, sample: zenoh.Sample) -> None:
        """The monitor has the final tick (`keys.monitor_done`): the mission's end, for a
        supervisor that stopped following the truth topic after its first message."""
        now = time.monotonic()
        with self.lock:
            self.done = True
            if self.first_wall is not None:
                self.last_wall = max(self.last_wall or now, now)
        self.wake.set()

    def on_truth(self, sample: zenoh.Sample) -> None:
        try:
            msg = decode_as(sample.payload.to_bytes(), Truth)
        except MessageError:
            return  # garbage: the monitor counts it
        now = time.monotonic()
        with self.lock:
            if msg.tick <= self.tick:
                return
            if len(self.alive) == len(msg.alive):
                for i, (was, up) in enumerate(zip(self.alive, msg.alive, strict=True)):
                    if was != up:
                        self.flips.append((i, bool(up), msg.t_s, now))
            self.alive = msg.alive
            self.tick = msg.tick
            self.t_s = msg.t_s
            if self.first_wall is None:
                self.first_wall = now
            self.last_wall = now
            wake = msg.t_s >= self.wake_at_s or msg.final
        if wake:
            self.wake.set()

    def nap(self, seconds: float) -> None:
        """Sleep ``seconds``, or until a truth message worth waking for."""
        self.wake.wait(seconds)
        self.wake.clear()


@dataclass
class Roles:
    """The processes a run is judged by."""

    world: Child
    monitor: Child
    router: Child
    agents: list[Child]


class Supervisor:
    """Watches one run (see the module docstring); :attr:`clock` and :attr:`fault_report`
    hold what it saw."""

    def __init__(
        self, opts: RunOptions, link: RunLink, stream: IO[str], interrupted: threading.Event
    ) -> None:
        self.opts = opts
        self.link = link
        self.stream = stream
        self.interrupted = interrupted
        self.clock = TruthClock()
        self.fault_report: list[dict[str, Any]] = []
        self.progress: dict[str, float] = {}
        self.summary_written = threading.Event()
        self.monitor_finished = False
        self._monitor_exit_at: float | None = None
        self._t0 = 0.0
        self._deadline = math.inf

    def supervise(
        self, roles: Roles, faults: ProcessFaults | None, release: Callable[[], None]
    ) -> int:
        """Watch the run until the world finishes; apply the process faults on the way.
        ``release`` stops the processes the monitor no longer needs. Returns the exit status
        (0 the run ended well, 1 a failure, 130 interrupted)."""
        try:
            return self._watch(roles, faults, release)
        finally:
            if faults is not None:
                faults.resume_all()
                with self.clock.lock:
                    self.fault_report.extend(faults.report(list(self.clock.flips)))

    def _watch(
        self, roles: Roles, faults: ProcessFaults | None, release: Callable[[], None]
    ) -> int:
        o = self.opts
        bar = Progress(o.duration, stream=cast(TextIO, self.stream)) if not o.quiet else None
        self._t0 = time.monotonic()
        budget = 120.0 + (o.duration / o.speed * 2.0 if o.speed > 0 else o.duration * 5.0)
        self._deadline = self._t0 + budget
        tls = None
        if self.link.tls is not None:
            tls = Tls.of(self.link.tls, access.LAUNCHER, range(o.agents))
        with open_client(self.link.connect, tls=tls) as session:
            subs = self._subscribe(session, follow_truth=faults is not None)
            try:
                status = self._follow(roles, faults, bar, subs)
                if status is not None:
                    return status
                released = self._await_summary(roles)
            finally:
                for s in subs.values():
                    if s is not None:
                        s.undeclare()
            if bar is not None:
                bar.close()
        if released:
            release()
        return self._verdict(roles)

    def _subscribe(
        self, session: zenoh.Session, follow_truth: bool
    ) -> dict[str, zenoh.Subscriber[None] | None]:
        """The progress, the truth topic (without process faults only its first message
        matters: the mission's start), the monitor's acknowledgement and its token."""
        run, clock = self.link.run, self.clock
        alive = session.liveliness()
        return {
            "progress": session.declare_subscriber(progress_key(run), self._on_progress),
            "truth": session.declare_subscriber(keys.truth(run), clock.on_truth),
            "done": session.declare_subscriber(keys.monitor_done(run), clock.on_done),
            "monitor": alive.declare_subscriber(keys.alive(run, "monitor", 0), self._on_monitor),
        }

    def _on_progress(self, sample: zenoh.Sample) -> None:
        with contextlib.suppress(ValueError, TypeError, KeyError, AttributeError):
            data = json.loads(sample.payload.to_bytes())
            self.progress.update(t_s=float(data["t_s"]), coverage=float(data["coverage"]))

    def _on_monitor(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.DELETE:
            self.summary_written.set()
        else:  # (back) after a lost link: it has not finished
            self.summary_written.clear()

    def _follow(
        self,
        roles: Roles,
        faults: ProcessFaults | None,
        bar: Progress | None,
        subs: dict[str, zenoh.Subscriber[None] | None],
    ) -> int | None:
        """The supervision loop: None once the world has exited (or the monitor has
        finished, or Ctrl-C), else the status of a failure."""
        clock = self.clock
        announced = False
        if faults is not None:
            clock.wake_at_s = faults.next_s()
        while not self.interrupted.is_set():
            if not roles.world.alive():
                return self._world_gone(roles.world)
            wait = self._monitor_exited(roles.monitor)
            if wait is None:
                return None
            if wait:
                clock.nap(0.05)
                continue
            failed = self._failed(roles)
            if failed is not None:
                return failed
            truth = subs["truth"]
            if faults is None and truth is not None and clock.first_wall is not None:
                truth.undeclare()
                subs["truth"] = None
            if faults is not None and clock.t_s >= 0:
                faults.due(clock.t_s)
                clock.wake_at_s = faults.next_s()
            if time.monotonic() > self._deadline:
                print("nanoswarm: the mission exceeded its wall-time budget", file=self.stream)
                return 1
            if self.progress and not announced:
                announced = True
                self._announce()
            if bar is not None and self.progress:
                t = self.progress.get("t_s", 0.0)
                rtf = t / max(time.monotonic() - self._t0, 1e-6)
                bar.update(t, self.progress.get("coverage"), rtf)
            clock.nap(POLL_S)
        return None

    def _world_gone(self, world: Child) -> int | None:
        """1 when the world failed before its first tick (the monitor would wait for it in
        vain), else None: the run's end is judged as usual."""
        if world.proc.returncode == 0 or self.clock.first_wall is not None:
            return None
        print(
            f"nanoswarm: world exited with status {world.proc.returncode} at start-up"
            f"{world.last_words()}",
            file=self.stream,
        )
        return 1

    def _monitor_exited(self, monitor: Child) -> bool | None:
        """Once the monitor has exited 0 (its files written): None if it had the final tick
        (the world may still be serving the bridge's landing), True while its
        acknowledgement may still trail its exit; False otherwise."""
        if monitor.alive() or monitor.proc.returncode != 0:
            return False
        if self._monitor_exit_at is None:
            self._monitor_exit_at = time.monotonic()
        if self.clock.done:
            self.monitor_finished = True
            return None
        return time.monotonic() - self._monitor_exit_at < MONITOR_DONE_GRACE_S

    def _failed(self, roles: Roles) -> int | None:
        """1 when the monitor or the router has exited, or an agent before the first tick;
        report agents that died later."""
        for c in (roles.monitor, roles.router):
            if not c.alive():
                print(
                    f"nanoswarm: {c.name} exited with status {c.proc.returncode}"
                    f"{killed_by(c.proc.returncode)}{c.last_words()}",
                    file=self.stream,
                )
                return 1
        for c in roles.agents:
            if not c.alive() and self.clock.first_wall is None and c.proc.returncode != 0:
                # before the first tick: the world would wait for it (a minute) in vain
                print(
                    f"nanoswarm: {c.name} exited with status {c.proc.returncode}"
                    f"{killed_by(c.proc.returncode)} at start-up"
                    f"{_onboard_error(c) or c.last_words()}",
                    file=self.stream,
                )
                return 1
            if not c.alive() and not c.reported and roles.world.alive():
                c.reported = True
                print(
                    f"nanoswarm: {c.name} died (exit status {c.proc.returncode}"
                    f"{killed_by(c.proc.returncode)}"
                    f"{_onboard_error(c)}); the mission goes on",
                    file=self.stream,
                )
        return None

    def _announce(self) -> None:
        o = self.opts
        print(
            f"nanoswarm: mission started: {o.agents} agents in {o.world}, "
            f"router {self.link.connect}, output in {o.out}",
            file=self.stream,
        )

    def _await_summary(self, roles: Roles) -> bool:
        """After the world has exited 0: wait until the monitor has written the summary."""
        world = roles.world
        if self.interrupted.is_set() or world.alive() or world.proc.returncode != 0:
            return False
        finish_by = time.monotonic() + MONITOR_FINISH_TIMEOUT_S
        while roles.monitor.alive() and time.monotonic() < finish_by:
            if self.summary_written.wait(0.05):
                return True
        return False

    def _verdict(self, roles: Roles) -> int:
        """The run's exit status once the loop has ended."""
        if self.interrupted.is_set():
            return 130
        world, monitor = roles.world, roles.monitor
        if self.monitor_finished:
            finish_by = time.monotonic() + WORLD_FINISH_TIMEOUT_S
            while world.alive() and time.monotonic() < finish_by:
                if self.interrupted.wait(0.05):
                    return 130
            if world.alive():
                print("nanoswarm: the world did not finish in time", file=self.stream)
                return 1
        # the world has finished: let the monitor write its files
        world_status = world.proc.returncode
        if monitor.wait(MONITOR_FINISH_TIMEOUT_S) is None:
            print("nanoswarm: the monitor did not finish in time", file=self.stream)
            return 1
        if world_status != 0:
            print(f"nanoswarm: world exited with status {world_status}", file=self.stream)
            return 1
        return 0 if monitor.proc.returncode == 0 else 1


def _onboard_error(agent: Child) -> str:
    """``: LINE`` when the agent's log holds its onboard's error (`agent.process`)."""
    try:
        lines = Path(agent.log.name).read_text(errors="replace").splitlines()
    except (OSError, TypeError):
        return ""
    said = [ln for ln in lines if ln.startswith("agent ") and " failed: " in ln]
    return f": {said[-1].partition(' failed: ')[2]}" if said else ""
