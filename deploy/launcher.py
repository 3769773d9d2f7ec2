"""``nanoswarm run``: start a router, the monitor, the world and N agents; supervise; tear down.

Every child is its own OS process in one process group (the router's), dies with the
launcher (``PR_SET_PDEATHSIG``), and logs its stderr to ``<out>/logs/<role>.log``. Their
links are mutual TLS with certificates made for the run in a private folder under
``$TMPDIR/nanoswarm-tls-UID`` (removed at its end, or by the next run if the launcher was
killed: `deploy.certs.run_certs`; ``--certs DIR`` takes a set from ``nanoswarm certs``), and
each enforces the run's access control (:mod:`protocol.access`), unless ``--insecure``. The
run holds a lock on its output folder (`deploy.outdir`) from before its first process to
after its last file. The
launcher keeps going when an agent dies and reports it; on Ctrl-C, or when the world, the
monitor or the router fails, it stops them all — world first, so the monitor still scores
what happened and writes the summary — and kills whatever is left by process group.

With a fault schedule, the launcher applies its process faults at their simulated times (it
follows the world's clock on the truth topic; see :mod:`deploy.process_faults`) and adds to
the summary's ``faults`` section, as ``process``, when it acted and how the world reacted.

A :class:`Mission` is the run's phases: spawn (the child processes from their specs,
:mod:`deploy.specs`), supervise (:mod:`deploy.supervisor`), collect (the summary's wall-time
fields).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import secrets
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from types import FrameType
from typing import IO, Any

from deploy.checks import starts_apart
from deploy.children import (
    Child,
    Children,
    ChildSpec,
    ForkServer,
    LaunchError,
    spawn,
    wait_line,
)
from deploy.forkserver import become_subreaper
from deploy.process_faults import ProcessFaults
from deploy.specs import (
    PEER_LISTEN,
    PEER_LISTEN_TLS,
    AgentSpec,
    BridgeSpec,
    MonitorSpec,
    RouterSpec,
    RunLink,
    RunOptions,
    WorldSpec,
    free_udp_ports,
)
from deploy.summary import write_json
from deploy.supervisor import Roles, Supervisor
from protocol.layout import format_layout
from protocol.lifecycle import set_from_handler
from protocol.messages import MAX_MAP_SIDE
from protocol.zconfig import endpoint, free_port
from world.faults import load_faults
from world.worldfile import WorldError, load_world

ROUTER_READY_TIMEOUT_S = 15.0


class Mission:
    """One ``nanoswarm run`` (see the module docstring); raises WorldError for a world that
    cannot fly ``opts.agents``."""

    def __init__(
        self, opts: RunOptions, stream: IO[str], on_collected: Callable[[], None] | None = None
    ) -> None:
        self.world = load_world(opts.world)
        starts_apart(opts.world, self.world.starts, opts.agents)
        if opts.agents > len(self.world.starts):
            raise WorldError(
                f"{opts.world}: has {len(self.world.starts)} starts, fewer than --agents "
                f"{opts.agents}"
            )
        self.schedule = load_faults(opts.faults, opts.agents) if opts.faults is not None else None
        if opts.crtp and opts.speed != 1.0:
            print("nanoswarm: --crtp flies in real time (--speed 1)", file=stream)
            opts = dataclasses.replace(opts, speed=1.0)
        self.opts = opts
        self.stream = stream
        self.map_size = opts.map_size or min(self.world.map_cells_needed(opts.agents), MAX_MAP_SIDE)
        self._check_onboard()
        from deploy.outdir import OutLock

        self.out_lock = OutLock(opts.out, opts.overwrite)  # raises OutError (bad input)
        self.logs = opts.out / "logs"
        self.logs.mkdir(parents=True, exist_ok=True)
        self._certs = contextlib.ExitStack()  # the run's own certificates, gone at its end
        certs = opts.certs if opts.tls else None
        if opts.tls and certs is None:
            from deploy.certs import run_certs  # cryptography: only for a set of its own

            certs = Path(self._certs.enter_context(run_certs(opts.agents)))
        peer = PEER_LISTEN_TLS if opts.tls else PEER_LISTEN
        run = f"r{os.getpid()}{secrets.token_hex(3)}"
        self.link = RunLink(endpoint(free_port(), tls=opts.tls), run, peer, certs)
        self.interrupted = threading.Event()
        #: when Ctrl-C (or SIGTERM) came, or the supervision ended (monotonic clock [s])
        self.stopped_at: float | None = None
        self.children = Children()
        self.supervisor = Supervisor(opts, self.link, stream, self.interrupted)
        self.faults: ProcessFaults | None = None
        self.forks: ForkServer | None = None
        self.pgid = 0
        self._viewer = contextlib.ExitStack()
        #: called once the summary is complete, before a viewer is kept open
        self.on_collected = on_collected

    def _check_onboard(self) -> None:
        """Build a user's onboard once here: what is wrong with it (`agent.loader.LoadError`)
        shows before any process starts. The built-in ones are known to build."""
        from agent.loader import ONBOARDS, OnboardChoice, preflight

        o = self.opts
        if o.onboard in ONBOARDS and o.explorer is None:
            return
        from agent.interface import OnboardConfig

        config = OnboardConfig(self.map_size, layout=self._layout())
        preflight(OnboardChoice(o.onboard, o.explorer), config, o.seed)

    def _layout(self) -> tuple[tuple[float, float, float], ...] | None:
        if not self.opts.known_starts:
            return None
        starts = self.world.starts[: self.opts.agents]
        return tuple((float(x), float(y), float(th)) for x, y, th in starts)

    def fly(self) -> int:
        """Spawn, supervise, tear down, collect; return the exit status (0 ran to its end,
        1 failure, 130 interrupted)."""

        def on_signal(signum: int, frame: FrameType | None) -> None:
            if self.stopped_at is None:
                self.stopped_at = time.monotonic()
            set_from_handler(self.interrupted)

        previous = signal.signal(signal.SIGINT, on_signal)
        prev_term = signal.signal(signal.SIGTERM, on_signal)
        t0 = time.monotonic()
        status = 1
        try:
            roles = self.spawn()
            status = self.supervisor.supervise(roles, self.faults, self.children.release)
        except LaunchError as exc:
            print(f"nanoswarm: {exc}", file=self.stream)
            status = 1
        finally:
            if self.stopped_at is None:
                self.stopped_at = time.monotonic()
            self.children.tear_down()
            # the run's wall time ends here: the time a viewer then stays open is not its
            self.collect(t0)
            interrupted = self.interrupted.is_set()
            if self.on_collected is not None:
                self.on_collected()
            self._keep_viewer(status)
            self._viewer.close()
            signal.signal(signal.SIGINT, previous)
            signal.signal(signal.SIGTERM, prev_term)
            self.children.close_files()
            self._certs.close()
            self.out_lock.release()
        return 130 if interrupted else status

    # -- spawn ------------------------------------------------------------------------------
    def spawn(self) -> Roles:
        """Start the run's processes; each starts while the ones before it import their code
        (a client retries its connection to the router for a few seconds)."""
        o, link = self.opts, self.link
        # 1. the router, whose process group every other child joins
        router = self._start(RouterSpec(link.connect, link.tls, o.agents), subprocess.PIPE)
        self.pgid = router.proc.pid
        # 2. the fork server the agents fork from, once it has imported their code
        if become_subreaper():
            self.forks = ForkServer(self.logs, self.pgid, link.run)
            self.children.add(self.forks.child)
        # 3. the monitor; the world (it waits for the agents, so its imports overlap theirs)
        told = dataclasses.replace(o, map_size=self.map_size)  # the size the agents fly
        monitor = self._start(MonitorSpec(told, link, self._open_viewer()))
        ports = free_udp_ports(o.agents) if o.crtp else ()
        world_out = subprocess.PIPE if o.crtp else subprocess.DEVNULL
        world = self._start(WorldSpec(o, link, ports), world_out)
        # 4. the agents, and the process faults that act on them
        agents = self._spawn_agents()
        if self.schedule is not None and self.schedule.process:
            self.faults = ProcessFaults(self.schedule, agents, self._spawn_agent, self.stream)
        # 5. --crtp: the cflib bridge between the agents and the world's Crazyflies
        if o.crtp:
            wait_line(world, "READY crtp", ROUTER_READY_TIMEOUT_S)
            self._start(BridgeSpec(o, link, ports))
        wait_line(router, "READY router", ROUTER_READY_TIMEOUT_S)
        return Roles(world=world, monitor=monitor, router=router, agents=agents)

    def _start(self, spec: ChildSpec, stdout: int = subprocess.DEVNULL) -> Child:
        return self.children.add(spawn(spec, self.logs, self.pgid, stdout))

    def _agent(self, i: int, name: str) -> AgentSpec:
        o = self.opts
        layout = format_layout(self.world.starts[: o.agents]) if o.known_starts else None
        return AgentSpec(o, self.link, i, name, self.map_size, layout)

    def _spawn_agents(self) -> list[Child]:
        if self.forks is None:
            return [self._spawn_agent(i, f"agent{i}") for i in range(self.opts.agents)]
        self.forks.ready(ROUTER_READY_TIMEOUT_S)
        specs = [self._agent(i, f"agent{i}") for i in range(self.opts.agents)]
        agents = self.forks.spawn_all(specs, ROUTER_READY_TIMEOUT_S)
        for child in agents:
            self.children.add(child)
        return agents

    def _spawn_agent(self, i: int, name: str) -> Child:
        """Agent ``i`` with its log ``name``.log (a restart's name counts its restarts)."""
        spec = self._agent(i, name)
        if self.forks is not None:
            return self.children.add(self.forks.spawn(spec, ROUTER_READY_TIMEOUT_S))
        return self._start(spec)

    def _open_viewer(self) -> str | None:
        """``--viewer``: a live viewer's address for the monitor; the mission and its
        recording go on without one."""
        if not self.opts.viewer:
            return None
        from deploy.viewer import ViewerError, open_viewer

        try:
            viewer = self._viewer.enter_context(
                open_viewer("auto", log_path=self.logs / "viewer.log")
            )
        except ViewerError as exc:
            print(f"nanoswarm: no live viewer ({exc})", file=self.stream)
            return None
        print(f"nanoswarm: live viewer ({viewer.mode}) at {viewer.url}", file=self.stream)
        return viewer.grpc_url

    def _keep_viewer(self, status: int) -> None:
        """After a good run at a terminal, the viewer stays open until Ctrl-C."""
        if not self.opts.viewer or status != 0 or self.interrupted.is_set():
            return
        if sys.stdin.isatty():
            print("nanoswarm: the viewer stays open; Ctrl-C to close it", file=self.stream)
            self.interrupted.wait(24 * 3600.0)
            self.interrupted.clear()

    # -- collect ----------------------------------------------------------------------------
    def collect(self, t0: float) -> None:
        """The summary's wall time, where it went, and the process faults."""
        t_end = time.monotonic()
        clock = self.supervisor.clock
        phases = None
        if clock.first_wall is not None and clock.last_wall is not None:
            last = clock.last_wall
            if not clock.done and self.stopped_at is not None:
                # no final tick (interrupted, or the world failed): the mission ran until then
                last = max(last, self.stopped_at)
            phases = {
                "startup_s": round(clock.first_wall - t0, 3),
                "mission_s": round(last - clock.first_wall, 3),
                "shutdown_s": round(t_end - last, 3),
            }
        faults = self.supervisor.fault_report if self.faults else None
        path = self.opts.out / "summary.json"
        try:
            patch_summary(path, t_end - t0, faults, phases)
        except OSError as exc:
            print(
                f"nanoswarm: {path}: cannot add the wall times ({exc.strerror}); "
                "the monitor's summary stays",
                file=self.stream,
            )


def run_mission(
    opts: RunOptions, stream: IO[str] = sys.stderr, on_collected: Callable[[], None] | None = None
) -> int:
    """Fly one mission; return the exit status (0 ran to its end, 1 failure, 130 interrupted).
    ``on_collected`` is called once summary.json is complete (before a live viewer is kept
    open)."""
    return Mission(opts, stream, on_collected).fly()


def patch_summary(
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
    write_json(path, summary)
