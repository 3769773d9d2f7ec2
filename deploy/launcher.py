"""``nanoswarm run``: start a router, the monitor, the world and N agents; supervise; tear down.

Every child is its own OS process in one process group (the router's), dies with the
launcher (``PR_SET_PDEATHSIG``), and logs its stderr to ``<out>/logs/<role>.log``. The
launcher keeps going when an agent dies and reports it; on Ctrl-C, or when the world, the
monitor or the router fails, it stops them all — world first, so the monitor still scores
what happened and writes the summary — and kills whatever is left by process group.

With a fault schedule, the launcher applies its process faults at their simulated times (it
follows the world's clock on the truth topic): ``kill`` (SIGKILL), ``restart`` (kill if
alive, then a new agent process with the same id, logging to ``agent<id>.<n>.log``) and
``freeze`` (SIGSTOP, SIGCONT ``for_s`` later). It watches the world's verdict
(``Truth.alive``) and adds to the summary's ``faults`` section, as ``process``, when it acted
and how long the world took to drop, re-admit or re-join the agent (wall-clock seconds).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import secrets
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, TextIO, cast

import zenoh

from deploy.children import Child, ForkServer, LaunchError, spawn, wait_line
from deploy.forkserver import become_subreaper
from deploy.monitor import progress_key
from protocol import keys
from protocol.layout import format_layout
from protocol.messages import MAX_MAP_SIDE, MessageError, Truth, decode_as
from protocol.zconfig import endpoint, free_port, open_client
from world.faults import Fault, FaultSchedule, load_faults
from world.worldfile import WorldError, load_world

ROUTER_READY_TIMEOUT_S = 15.0
#: the most agents that link directly (as Zenoh peers) to the world, the monitor and each
#: other. Peers form a full mesh: measured on warehouse, 20 s, peers vs clients of the router,
#: real-time factor 2.96 / 2.82 (8 agents), 1.95 / 2.32 (16), 0.67 / 1.12 (32); 64 peers ran
#: at 0.02x. The paper mission (3 agents) gains ~6 % as peers.
PEER_AGENTS_MAX = 8
MONITOR_FINISH_TIMEOUT_S = 60.0
#: once the monitor has finished, the world's last duties: its final acknowledgement and
#: (``--crtp``) serving the Crazyflies while the bridge lands (world.process's 5 s and 10 s)
WORLD_FINISH_TIMEOUT_S = 30.0
#: a monitor that exited 0: how long its acknowledgement of the final tick may trail its exit
MONITOR_DONE_GRACE_S = 1.0
TERM_GRACE_S = 5.0


def agent_link_args(common: list[str], n_agents: int) -> list[str]:
    """The agents' share of the roles' common arguments: ``--peer-listen`` dropped when the
    swarm is larger than `PEER_AGENTS_MAX` (its agents then stay clients of the router)."""
    if n_agents <= PEER_AGENTS_MAX or "--peer-listen" not in common:
        return list(common)
    k = common.index("--peer-listen")
    return common[:k] + common[k + 2 :]


@dataclass(frozen=True)
class RunOptions:
    world: str = "two_rooms"
    agents: int = 3
    seed: int = 0
    duration: float = 180.0
    speed: float = 0.0
    out: Path = Path("runs/latest")
    loss: float = 0.0
    flow_drift: float = 1.0  # the simulated flow deck's errors times this
    faults: Path | None = None
    viewer: bool = False
    quiet: bool = False
    crtp: bool = False
    map_size: int | None = None  # SLAM map side [cells]; None: 100, or what the world needs
    known_starts: bool = False  # tell every agent the start layout (agent.swarm.layout_prior)


class _Clock:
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
        #: next process fault); otherwise it looks every 0.1 s wall, not every tick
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


class _ProcessFaults:
    """Applies kill/restart/freeze at their simulated times; records what it saw."""

    def __init__(
        self,
        schedule: FaultSchedule,
        agents: list[Child],
        respawn: Callable[[int, str], Child],
        stream: IO[str],
    ) -> None:
        self.todo = schedule.process
        self.agents = agents
        self.respawn = respawn
        self.stream = stream
        self.frozen: list[tuple[Fault, int]] = []  # (fault, pid stopped)
        self.records: list[dict[str, Any]] = []
        self.spawned = [0] * len(agents)

    def next_s(self) -> float:
        """Simulated time [s] of the next thing to apply (``inf``: nothing left)."""
        times = [f.end_s for f, _ in self.frozen] + [f.start_s for f in self.todo[:1]]
        return min(times, default=math.inf)

    def due(self, t_s: float) -> None:
        """Apply everything due at simulated time ``t_s`` (call from the main thread)."""
        for f, pid in list(self.frozen):
            if t_s >= f.end_s:
                self.frozen.remove((f, pid))
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGCONT)
                rec = self._record(f)
                rec.update(resumed_at_s=round(t_s, 3), _resumed_wall=time.monotonic())
                self._say(f"resumed agent {f.agent} at {t_s:.1f} s")
        while self.todo and t_s >= self.todo[0].start_s:
            f = self.todo.pop(0)
            assert f.agent is not None
            i = f.agent
            if i >= len(self.agents):
                continue
            child = self.agents[i]
            rec = {
                "index": f.index,
                "kind": f.kind,
                "agent": i,
                "at_s": f.start_s,
                "applied_at_s": round(t_s, 3),
                "_wall": time.monotonic(),
                "was_alive": child.alive(),
            }
            self.records.append(rec)
            if f.kind == "freeze":
                if child.alive():
                    child.signal(signal.SIGSTOP)
                    self.frozen.append((f, child.proc.pid))
                self._say(f"froze agent {i} at {t_s:.1f} s for {f.end_s - f.start_s:g} s")
                continue
            child.reported = True
            if child.alive():
                child.signal(signal.SIGKILL)
                child.wait(TERM_GRACE_S)
            if f.kind == "kill":
                self._say(f"killed agent {i} at {t_s:.1f} s")
                continue
            self.spawned[i] += 1
            self.agents[i] = self.respawn(i, f"agent{i}.{self.spawned[i]}")
            rec["_spawn_wall"] = time.monotonic()
            self._say(f"restarted agent {i} at {t_s:.1f} s")

    def _record(self, f: Fault) -> dict[str, Any]:
        for r in self.records:
            if r["index"] == f.index:
                return r
        raise KeyError(f.index)  # pragma: no cover - a resumed fault was applied first

    def _say(self, what: str) -> None:
        print(f"nanoswarm: fault: {what}", file=self.stream)

    def report(self, flips: list[tuple[int, bool, float, float]]) -> list[dict[str, Any]]:
        """The records with the world's reactions (wall-clock latencies in seconds)."""
        out = []
        for r in self.records:
            i, w0 = r["agent"], r["_wall"]
            rec = {k: v for k, v in r.items() if not k.startswith("_")}
            down = next((f for f in flips if f[0] == i and not f[1] and f[3] >= w0 - 0.05), None)
            if r["was_alive"]:
                rec["dropped_at_s"] = round(down[2], 3) if down else None
                rec["detection_latency_s"] = round(down[3] - w0, 3) if down else None
            since = r.get("_resumed_wall", r.get("_spawn_wall"))
            if since is not None:
                up = next((f for f in flips if f[0] == i and f[1] and f[3] >= since - 0.05), None)
                rec["readmitted_at_s"] = round(up[2], 3) if up else None
                rec["readmission_latency_s"] = round(up[3] - since, 3) if up else None
            out.append(rec)
        return out

    def resume_all(self) -> None:
        for _, pid in self.frozen:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGCONT)
        self.frozen.clear()


def run_mission(opts: RunOptions, stream: IO[str] = sys.stderr) -> int:
    """Fly one mission; return the exit status (0 ran to its end, 1 failure, 130 interrupted)."""
    world = load_world(opts.world)
    if opts.agents > len(world.starts):
        raise WorldError(
            f"{opts.world}: has {len(world.starts)} starts, fewer than --agents {opts.agents}"
        )
    schedule = load_faults(opts.faults, opts.agents) if opts.faults is not None else None
    fault_args = ["--faults", str(opts.faults)] if opts.faults is not None else []
    fault_report: list[dict[str, Any]] = []
    if opts.crtp and opts.speed != 1.0:
        print("nanoswarm: --crtp flies in real time (--speed 1)", file=stream)
        opts = dataclasses.replace(opts, speed=1.0)
    map_size = opts.map_size or min(world.map_cells_needed(opts.agents), MAX_MAP_SIDE)
    out = opts.out
    logs = out / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    run = f"r{os.getpid()}{secrets.token_hex(3)}"
    loc = endpoint(free_port())
    interrupted = threading.Event()
    previous = signal.signal(signal.SIGINT, lambda s, f: interrupted.set())
    prev_term = signal.signal(signal.SIGTERM, lambda s, f: interrupted.set())
    t0 = time.monotonic()
    clock = _Clock()
    children: list[Child] = []
    status = 1
    stack = contextlib.ExitStack()
    try:
        router = spawn("router", "deploy.router", ["--listen", loc], logs, 0, subprocess.PIPE)
        children.append(router)
        pgid = router.proc.pid
        # the others start while the router comes up: a client retries its connection for
        # a few seconds (protocol.zconfig), so their imports overlap the router's start-up
        # on one host the run's processes link directly (Zenoh peers on loopback, see
        # protocol.zconfig): frames and setpoints skip the router's hop
        common = ["--connect", loc, "--run", run, "--peer-listen", "tcp/127.0.0.1:0"]
        agent_common = agent_link_args(common, opts.agents)
        # agents fork from one process that has imported their code (deploy.forkserver)
        forks = ForkServer(logs, pgid, run) if become_subreaper() else None
        if forks is not None:
            children.append(forks.child)
        world_spec = opts.world
        viewer_args: list[str] = []
        if opts.viewer:
            from deploy.viewer import ViewerError, open_viewer

            try:
                viewer = stack.enter_context(open_viewer("auto", log_path=logs / "viewer.log"))
            except ViewerError as exc:  # the mission and its recording go on without it
                print(f"nanoswarm: no live viewer ({exc})", file=stream)
            else:
                viewer_args = ["--viewer-url", viewer.grpc_url]
                print(f"nanoswarm: live viewer ({viewer.mode}) at {viewer.url}", file=stream)
        monitor = spawn(
            "monitor",
            "deploy.monitor",
            [
                *common,
                "--world",
                world_spec,
                "--agents",
                str(opts.agents),
                "--seed",
                str(opts.seed),
                "--out",
                str(out),
                *viewer_args,
                *fault_args,
                "--link",
                "crtp" if opts.crtp else "direct",
            ],
            logs,
            pgid,
        )
        children.append(monitor)

        def agent_args(i: int) -> list[str]:
            args = [*agent_common, "--id", str(i), "--seed", str(opts.seed)]
            args += ["--map-size", str(map_size)]
            if opts.known_starts:
                args += ["--layout", format_layout(world.starts[: opts.agents])]
            return args

        def spawn_agent(i: int, name: str) -> Child:
            if forks is not None:
                child = forks.spawn(name, agent_args(i), ROUTER_READY_TIMEOUT_S)
            else:
                child = spawn(name, "agent.process", agent_args(i), logs, pgid)
            children.append(child)
            return child

        ports = _free_udp_ports(opts.agents) if opts.crtp else []
        crtp_args = ["--crtp-ports", ",".join(map(str, ports))] if opts.crtp else []
        world_p = spawn(
            "world",
            "world.process",
            [
                *common,
                "--world",
                world_spec,
                "--agents",
                str(opts.agents),
                "--seed",
                str(opts.seed),
                "--duration",
                str(opts.duration),
                "--speed",
                str(opts.speed),
                "--loss",
                str(opts.loss),
                "--flow-drift",
                str(opts.flow_drift),
                *fault_args,
                *crtp_args,
            ],
            logs,
            pgid,
            subprocess.PIPE if opts.crtp else subprocess.DEVNULL,
        )
        children.append(world_p)
        # the world starts before the agents' code is imported (it waits for them): its
        # imports overlap the fork server's
        if forks is not None:
            forks.ready(ROUTER_READY_TIMEOUT_S)
        if forks is not None:
            agents = forks.spawn_all(
                [(f"agent{i}", agent_args(i)) for i in range(opts.agents)], ROUTER_READY_TIMEOUT_S
            )
            children.extend(agents)
        else:
            agents = [spawn_agent(i, f"agent{i}") for i in range(opts.agents)]
        faults = (
            _ProcessFaults(schedule, agents, spawn_agent, stream)
            if schedule is not None and schedule.process
            else None
        )
        if opts.crtp:
            wait_line(world_p, "READY crtp", ROUTER_READY_TIMEOUT_S)
            # the cflib bridge stands between the agents and the Crazyflies the world serves
            bridge = spawn(
                "bridge",
                "deploy.bridge",
                [
                    *common,
                    *(a for port in ports for a in ("--uri", f"udp://127.0.0.1:{port}")),
                    "--duration",
                    str(opts.duration + 5.0),
                    "--takeoff-s",
                    "1",
                    "--land-s",
                    "1",
                    "--seed",
                    str(opts.seed),
                    "--loss",
                    str(opts.loss),
                    "--cache",
                    str(out / "cflib"),
                ],
                logs,
                pgid,
            )
            children.append(bridge)
        wait_line(router, "READY router", ROUTER_READY_TIMEOUT_S)
        status = _supervise(
            opts,
            loc,
            run,
            world_p,
            monitor,
            router,
            agents,
            interrupted,
            stream,
            faults,
            fault_report,
            clock,
            lambda: _release(children),
        )
    except LaunchError as exc:
        print(f"nanoswarm: {exc}", file=stream)
        status = 1
    finally:
        _teardown(children)
        if opts.viewer and status == 0 and not interrupted.is_set() and sys.stdin.isatty():
            print("nanoswarm: the viewer stays open; Ctrl-C to close it", file=stream)
            interrupted.wait(24 * 3600.0)
            interrupted.clear()
        stack.close()
        signal.signal(signal.SIGINT, previous)
        signal.signal(signal.SIGTERM, prev_term)
        for c in children:
            c.log.close()
            if c.proc.stdout is not None:
                c.proc.stdout.close()
    t_end = time.monotonic()
    phases = None
    if clock.first_wall is not None and clock.last_wall is not None:
        phases = {
            "startup_s": round(clock.first_wall - t0, 3),
            "mission_s": round(clock.last_wall - clock.first_wall, 3),
            "shutdown_s": round(t_end - clock.last_wall, 3),
        }
    _patch_summary(out / "summary.json", t_end - t0, fault_report if faults else None, phases)
    if interrupted.is_set():
        status = 130
    return status


def _supervise(
    opts: RunOptions,
    loc: str,
    run: str,
    world_p: Child,
    monitor: Child,
    router: Child,
    agents: list[Child],
    interrupted: threading.Event,
    stream: IO[str],
    faults: _ProcessFaults | None,
    fault_report: list[dict[str, Any]] | None,
    clock: _Clock,
    release: Callable[[], None],
) -> int:
    """Watch the run until the world finishes; apply the process faults on the way."""
    try:
        return _watch(
            opts,
            loc,
            run,
            world_p,
            monitor,
            router,
            agents,
            interrupted,
            stream,
            faults,
            clock,
            release,
        )
    finally:
        if faults is not None:
            faults.resume_all()
            if fault_report is not None:
                with clock.lock:
                    fault_report.extend(faults.report(list(clock.flips)))


def _watch(
    opts: RunOptions,
    loc: str,
    run: str,
    world_p: Child,
    monitor: Child,
    router: Child,
    agents: list[Child],
    interrupted: threading.Event,
    stream: IO[str],
    faults: _ProcessFaults | None,
    clock: _Clock,
    release: Callable[[], None],
) -> int:
    """The supervision loop; once the world has finished and the monitor has written the
    summary (its liveliness token goes), ``release`` stops the agents and the router while
    the monitor still writes its recording and report (they no longer need them)."""
    from deploy.terminal import Progress

    progress: dict[str, float] = {}
    bar = Progress(opts.duration, stream=cast(TextIO, stream)) if not opts.quiet else None

    def on_progress(sample: zenoh.Sample) -> None:
        with contextlib.suppress(ValueError, TypeError, KeyError, AttributeError):
            data = json.loads(sample.payload.to_bytes())
            progress.update(t_s=float(data["t_s"]), coverage=float(data["coverage"]))

    budget = 120.0 + (opts.duration / opts.speed * 2.0 if opts.speed > 0 else opts.duration * 5.0)
    deadline = time.monotonic() + budget
    t0 = time.monotonic()
    summary_written = threading.Event()

    def on_monitor(sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.DELETE:
            summary_written.set()
        else:  # (back) after a lost link: it has not finished
            summary_written.clear()

    with open_client(loc) as session:
        sub = session.declare_subscriber(progress_key(run), on_progress)
        # Without process faults only the truth topic's first tick matters here (the mission's
        # start; its end comes with the monitor's acknowledgement): following all 1,800 ticks
        # of a paper mission costs this process and the world ~0.3 s of CPU.
        tsub: zenoh.Subscriber[None] | None = session.declare_subscriber(
            keys.truth(run), clock.on_truth
        )
        dsub = session.declare_subscriber(keys.monitor_done(run), clock.on_done)
        msub = session.liveliness().declare_subscriber(keys.alive(run, "monitor", 0), on_monitor)
        if faults is not None:
            clock.wake_at_s = faults.next_s()
        announced = False
        monitor_finished = False
        monitor_exit_at: float | None = None
        while not interrupted.is_set():
            if not world_p.alive():
                break
            if not monitor.alive() and monitor.proc.returncode == 0:
                # it exits 0 once its files are written; if it had the final tick (its
                # acknowledgement may trail its exit a little), the world may still be
                # serving the bridge's landing (--crtp)
                if monitor_exit_at is None:
                    monitor_exit_at = time.monotonic()
                if clock.done:
                    monitor_finished = True
                    break
                if time.monotonic() - monitor_exit_at < MONITOR_DONE_GRACE_S:
                    clock.wake.wait(0.05)
                    clock.wake.clear()
                    continue
            for c in (monitor, router):
                if not c.alive():
                    print(
                        f"nanoswarm: {c.name} exited with status {c.proc.returncode}", file=stream
                    )
                    return 1
            for c in agents:
                if not c.alive() and not c.reported and world_p.alive():
                    c.reported = True
                    print(
                        f"nanoswarm: {c.name} died (exit status {c.proc.returncode}); "
                        "the mission goes on",
                        file=stream,
                    )
            if faults is None and tsub is not None and clock.first_wall is not None:
                tsub.undeclare()
                tsub = None
            if faults is not None and clock.t_s >= 0:
                faults.due(clock.t_s)
                clock.wake_at_s = faults.next_s()
            if time.monotonic() > deadline:
                print("nanoswarm: the mission exceeded its wall-time budget", file=stream)
                return 1
            if progress and not announced:
                announced = True
                print(
                    f"nanoswarm: mission started: {opts.agents} agents in {opts.world}, "
                    f"router {loc}, output in {opts.out}",
                    file=stream,
                )
            if bar is not None and progress:
                t = progress.get("t_s", 0.0)
                bar.update(t, progress.get("coverage"), t / max(time.monotonic() - t0, 1e-6))
            clock.wake.wait(0.1)
            clock.wake.clear()
        released = False
        if not interrupted.is_set() and not world_p.alive() and world_p.proc.returncode == 0:
            finish_by = time.monotonic() + MONITOR_FINISH_TIMEOUT_S
            while monitor.alive() and time.monotonic() < finish_by:
                if summary_written.wait(0.05):
                    released = True
                    break
        sub.undeclare()
        if tsub is not None:
            tsub.undeclare()
        dsub.undeclare()
        msub.undeclare()
        if bar is not None:
            bar.close()
    if released:
        release()
    if interrupted.is_set():
        return 130
    if monitor_finished:
        finish_by = time.monotonic() + WORLD_FINISH_TIMEOUT_S
        while world_p.alive() and time.monotonic() < finish_by:
            if interrupted.wait(0.05):
                return 130
        if world_p.alive():
            print("nanoswarm: the world did not finish in time", file=stream)
            return 1
    # the world has finished: let the monitor write its files
    world_status = world_p.proc.returncode
    if monitor.wait(MONITOR_FINISH_TIMEOUT_S) is None:
        print("nanoswarm: the monitor did not finish in time", file=stream)
        return 1
    if world_status != 0:
        print(f"nanoswarm: world exited with status {world_status}", file=stream)
        return 1
    return 0 if monitor.proc.returncode == 0 else 1


def _free_udp_ports(n: int) -> list[int]:
    """``n`` UDP ports free on 127.0.0.1 right now (for the simulated Crazyflies)."""
    socks = []
    try:
        for _ in range(n):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            socks.append(s)
        return [int(s.getsockname()[1]) for s in socks]
    finally:
        for s in socks:
            s.close()


def _release(children: list[Child]) -> None:
    """Ask everyone but the world and the monitor to stop (`_teardown` waits for them)."""
    for c in children:
        if c.name not in ("world", "monitor"):
            c.signal(signal.SIGTERM)


def _teardown(children: list[Child]) -> None:
    """The bridge first (it lands its Crazyflies while the world still serves them), then the
    world (the monitor then finishes on its own), the monitor, the agents and the router."""
    for child in children:  # a frozen child cannot act on SIGTERM
        child.signal(signal.SIGCONT)
    by_name = {c.name: c for c in children}
    order = ["bridge", "world", "monitor"]
    for name in order:
        c = by_name.get(name)
        if c is None:
            continue
        c.signal(signal.SIGTERM)
        if c.wait(MONITOR_FINISH_TIMEOUT_S if name == "monitor" else TERM_GRACE_S) is None:
            c.signal(signal.SIGKILL)
            c.wait(TERM_GRACE_S)
    rest = [c for c in children if c.name not in order]
    for c in rest:
        c.signal(signal.SIGTERM)
    for c in rest:
        if c.wait(TERM_GRACE_S) is None:
            c.signal(signal.SIGKILL)
            c.wait(TERM_GRACE_S)
    if children:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(children[0].proc.pid, signal.SIGKILL)


def _patch_summary(
    path: Path,
    wall_seconds: float,
    process_faults: list[dict[str, Any]] | None = None,
    phases: dict[str, float] | None = None,
) -> None:
    """Report the whole run's wall time (start-up included), where it went (``wall_phases``:
    launch to the world's first tick, first to last tick, last tick to the files written)
    and the process faults."""
    try:
        summary: dict[str, Any] = json.loads(path.read_text())
    except (OSError, ValueError):
        return
    summary["wall_seconds"] = round(wall_seconds, 3)
    sim = float(summary.get("sim_seconds") or 0.0)
    summary["realtime_factor"] = round(sim / wall_seconds, 3) if wall_seconds > 0 else 0.0
    summary["wall_phases"] = phases
    if process_faults is not None:
        if not isinstance(summary.get("faults"), dict):
            summary["faults"] = {"injected": [], "observed": {}}
        summary["faults"]["process"] = process_faults
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(summary, indent=2) + "\n")
    tmp.replace(path)
