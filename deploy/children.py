"""The run's child processes: starting one, reading its readiness line, the fork server that
starts agents, the stand-in for `subprocess.Popen` of an agent it forked, and stopping them
all (`Children`)."""

from __future__ import annotations

import contextlib
import json
import os
import select
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Protocol

#: how long a child may take to act on SIGTERM before it is killed [s]
TERM_GRACE_S = 5.0
#: how long the monitor may take to write its files once the world has finished [s]
MONITOR_FINISH_TIMEOUT_S = 60.0


def killed_by(status: int | None) -> str:
    """``, killed by SIGNAME`` for the exit status of a process a signal ended (a negative
    status, as `subprocess` reports it); '' otherwise."""
    if status is None or status >= 0:
        return ""
    try:
        return f", killed by {signal.Signals(-status).name}"
    except ValueError:
        return f", killed by signal {-status}"


class LaunchError(RuntimeError):
    """A child failed to start."""


class Child:
    """One process of the run: its role's name, its process (or `Forked`), its log file."""

    def __init__(self, name: str, proc: subprocess.Popen[bytes], log: IO[bytes]) -> None:
        self.name = name
        self.proc = proc
        self.log = log
        self.reported = False

    def alive(self) -> bool:
        return self.proc.poll() is None

    def signal(self, sig: int) -> None:
        if self.alive():
            with contextlib.suppress(ProcessLookupError):
                self.proc.send_signal(sig)

    def wait(self, timeout: float) -> int | None:
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            return None

    def last_words(self) -> str:
        """``: LINE``, the last line of its log ('' for an empty or unreadable log)."""
        try:
            with open(self.log.name, "rb") as f:
                f.seek(max(0, os.fstat(f.fileno()).st_size - 4096))
                tail = f.read().decode(errors="replace")
        except (OSError, TypeError, AttributeError):
            return ""
        lines = [ln.strip() for ln in tail.splitlines() if ln.strip()]
        return f": {lines[-1][:300]}" if lines else ""


class Forked:
    """The part of `subprocess.Popen` the launcher uses, for an agent that the fork server
    (`deploy.forkserver`) started and that this process adopted as its subreaper."""

    stdout = None

    def __init__(self, pid: int) -> None:
        self.pid = pid
        self.returncode: int | None = None

    def poll(self) -> int | None:
        if self.returncode is None:
            try:
                pid, status = os.waitpid(self.pid, os.WNOHANG)
            except ChildProcessError:  # not ours (any more): count it as gone
                self.returncode = -1
            else:
                if pid:
                    self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float) -> int:
        if self.poll() is None:
            try:
                fd = os.pidfd_open(self.pid)
            except (ProcessLookupError, OSError):
                fd = -1
            if fd >= 0:
                try:
                    ready, _, _ = select.select([fd], [], [], timeout)
                finally:
                    os.close(fd)
                if not ready:
                    raise subprocess.TimeoutExpired(str(self.pid), timeout)
            if self.poll() is None:
                raise subprocess.TimeoutExpired(str(self.pid), timeout)
        assert self.returncode is not None
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            os.kill(self.pid, sig)


class ChildSpec(Protocol):
    """A role's process: its log's name, its module (``python -m``), its arguments."""

    @property
    def name(self) -> str: ...

    @property
    def module(self) -> str: ...

    def args(self) -> list[str]: ...


def spawn(
    spec: ChildSpec,
    logs: Path,
    pgid: int,
    stdout: int = subprocess.DEVNULL,
    stdin: int = subprocess.DEVNULL,
    env_extra: dict[str, str] | None = None,
) -> Child:
    """Start ``spec`` in process group ``pgid`` (0: a group of its own) with its stderr in
    ``logs/<name>.log``."""
    log = (logs / f"{spec.name}.log").open("wb")
    env = dict(os.environ, PYTHONUNBUFFERED="1", **(env_extra or {}))
    proc = subprocess.Popen(
        [sys.executable, "-m", spec.module, *spec.args()],
        stdin=stdin,
        stdout=stdout,
        stderr=log,
        process_group=pgid,
        env=env,
    )
    return Child(spec.name, proc, log)


@dataclass(frozen=True)
class _ForkServerSpec:
    run: str
    name = "forkserver"
    module = "deploy.forkserver"

    def args(self) -> list[str]:
        return ["--run", self.run, "agent.process"]  # the agents share this command line


class ForkServer:
    """Starts agents through `deploy.forkserver` (one import for all of them)."""

    def __init__(self, logs: Path, pgid: int, run: str) -> None:
        self.logs = logs
        self.child = spawn(
            _ForkServerSpec(run),
            logs,
            pgid,
            stdout=subprocess.PIPE,
            stdin=subprocess.PIPE,
            env_extra={"OPENBLAS_NUM_THREADS": "1"},
        )

    def ready(self, timeout: float) -> None:
        wait_line(self.child, "READY forkserver", timeout)

    def spawn(self, agent: ChildSpec, timeout: float) -> Child:
        """Ask for an agent (an `agent.process` spec)."""
        return self.spawn_all([agent], timeout)[0]

    def spawn_all(self, agents: Sequence[ChildSpec], timeout: float) -> list[Child]:
        """Ask for every agent at once, then read their pids: the server forks them back to
        back, not one per round trip with this process."""
        proc = self.child.proc
        assert proc.stdin is not None and proc.stdout is not None
        logs = [(self.logs / f"{a.name}.log").open("wb") for a in agents]
        out: list[Child] = []
        try:
            for a in agents:
                req = {"argv": a.args(), "log": str(self.logs / f"{a.name}.log")}
                proc.stdin.write((json.dumps(req) + "\n").encode())
            proc.stdin.flush()
            for a, log in zip(agents, logs, strict=True):
                line = read_line(self.child, timeout)
                if not line.startswith("PID "):
                    raise LaunchError(
                        f"the fork server did not start {a.name}: {line or 'no answer'}"
                    )
                out.append(Child(a.name, Forked(int(line[4:])), log))  # type: ignore[arg-type]
        except (OSError, LaunchError) as exc:
            for log in logs[len(out) :]:  # the agents not started
                log.close()
            if isinstance(exc, OSError):
                raise LaunchError(f"the fork server is gone ({exc}); see its log") from exc
            raise
        return out


def read_line(child: Child, timeout: float) -> str:
    """One line from the child's stdout within ``timeout`` [s] ('' if none)."""
    assert child.proc.stdout is not None
    fd = child.proc.stdout.fileno()
    deadline = time.monotonic() + timeout
    buf = b""
    while b"\n" not in buf:
        left = deadline - time.monotonic()
        if left <= 0 or not child.alive():
            return ""
        ready, _, _ = select.select([fd], [], [], min(left, 0.1))
        if ready:
            chunk = os.read(fd, 1)  # byte by byte: never read past the line
            if not chunk:
                return ""
            buf += chunk
    return buf.decode(errors="replace").strip()


def wait_line(child: Child, expected: str, timeout: float) -> None:
    """Wait for the readiness line ``expected`` on the child's stdout."""
    assert child.proc.stdout is not None
    fd = child.proc.stdout.fileno()
    deadline = time.monotonic() + timeout
    buf = b""
    while time.monotonic() < deadline:
        if not child.alive():
            break
        ready, _, _ = select.select([fd], [], [], 0.1)
        if ready:
            chunk = os.read(fd, 4096)
            if not chunk:
                break
            buf += chunk
            if expected.encode() in buf:
                return
    status = child.proc.poll()
    said = child.last_words() or " (see its log)"
    how = "did not become ready"
    if status is not None:
        how = f"exited with status {status}{killed_by(status)} at start-up"
    raise LaunchError(f"{child.name} {how}{said}")


class Children:
    """Every process of a run, in the order they started (the router, whose process group
    they all join, first)."""

    def __init__(self) -> None:
        self.all: list[Child] = []

    def add(self, child: Child) -> Child:
        self.all.append(child)
        return child

    def release(self) -> None:
        """Ask everyone but the world and the monitor to stop (`tear_down` waits for them)."""
        for c in self.all:
            if c.name not in ("world", "monitor"):
                c.signal(signal.SIGTERM)

    def tear_down(self) -> None:
        """The bridge first (it lands its Crazyflies while the world still serves them), then
        the world (the monitor then finishes on its own), the monitor, the agents and the
        router; then whatever is left of the process group is killed."""
        for child in self.all:  # a frozen child cannot act on SIGTERM
            child.signal(signal.SIGCONT)
        by_name = {c.name: c for c in self.all}
        order = ["bridge", "world", "monitor"]
        for name in order:
            c = by_name.get(name)
            if c is not None:
                _stop(c, MONITOR_FINISH_TIMEOUT_S if name == "monitor" else TERM_GRACE_S)
        rest = [c for c in self.all if c.name not in order]
        for c in rest:
            c.signal(signal.SIGTERM)
        for c in rest:
            if c.wait(TERM_GRACE_S) is None:
                c.signal(signal.SIGKILL)
                c.wait(TERM_GRACE_S)
        if self.all:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self.all[0].proc.pid, signal.SIGKILL)

    def close_files(self) -> None:
        """Close the logs and the pipes of every child."""
        for c in self.all:
            c.log.close()
            for pipe in (c.proc.stdout, getattr(c.proc, "stdin", None)):
                if pipe is not None:
                    with contextlib.suppress(OSError):
                        pipe.close()


def stop_group(p: subprocess.Popen[bytes] | subprocess.Popen[str], timeout_s: float) -> None:
    """Stop the process group that ``p`` leads (started with ``start_new_session``): SIGTERM,
    SIGKILL after ``timeout_s``, then SIGKILL to whatever of the group is left."""
    if p.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGTERM)
        try:
            p.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=timeout_s)
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(p.pid, signal.SIGKILL)


def _stop(c: Child, grace_s: float) -> None:
    """SIGTERM, and SIGKILL if the child is still there after ``grace_s``."""
    c.signal(signal.SIGTERM)
    if c.wait(grace_s) is None:
        c.signal(signal.SIGKILL)
        c.wait(TERM_GRACE_S)
