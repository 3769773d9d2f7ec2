"""The launcher's supervision against stand-in processes: how a run's end is judged."""

from __future__ import annotations

import dataclasses
import io
import os
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from deploy.children import Child, wait_line
from deploy.forkserver import agent_signals
from deploy.specs import RunLink, RunOptions
from deploy.supervisor import Roles, Supervisor
from protocol.zconfig import endpoint, free_port
from tests.conftest import child_env


@pytest.fixture
def router() -> Iterator[tuple[Child, str]]:
    loc = endpoint(free_port())
    proc = subprocess.Popen(
        [sys.executable, "-m", "deploy.router", "--listen", loc],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        env=child_env(),
    )
    child = Child("router", proc, io.BytesIO())  # type: ignore[arg-type]
    try:
        wait_line(child, "READY router", 30.0)
        yield child, loc
    finally:
        child.signal(15)
        if child.wait(10.0) is None:
            proc.kill()
            proc.wait(5.0)
        assert proc.stdout is not None
        proc.stdout.close()


def _supervise(
    router: tuple[Child, str], world_cmd: list[str], monitor_cmd: list[str], done: bool
) -> tuple[int, str]:
    """The supervisor over a stand-in world and monitor; ``done``: the monitor's
    acknowledgement of the final tick has arrived. Returns the status and what the launcher
    printed."""
    child, loc = router
    world = Child("world", subprocess.Popen(world_cmd), io.BytesIO())  # type: ignore[arg-type]
    monitor = Child("monitor", subprocess.Popen(monitor_cmd), io.BytesIO())  # type: ignore[arg-type]
    out = io.StringIO()
    opts = dataclasses.replace(RunOptions(), duration=5.0, quiet=True)
    sup = Supervisor(opts, RunLink(loc, "rtest"), out, threading.Event())
    sup.clock.done = done
    try:
        roles = Roles(world=world, monitor=monitor, router=child, agents=[])
        status = sup.supervise(roles, None, lambda: None)
    finally:
        for c in (world, monitor):
            c.signal(15)
            c.wait(10.0)
    return status, out.getvalue()


def test_that_a_world_still_landing_the_bridge_after_the_monitor_is_done_is_a_success(
    router: tuple[Child, str],
) -> None:
    """Over CRTP the world serves the bridge's landing after the monitor has acknowledged
    the final tick and written its files: the monitor's exit is not a failure then."""
    status, printed = _supervise(router, ["sh", "-c", "sleep 1.5"], ["true"], done=True)
    assert (status, printed) == (0, "")


def test_that_the_world_failing_after_the_monitor_is_done_is_a_failure(
    router: tuple[Child, str],
) -> None:
    status, printed = _supervise(router, ["sh", "-c", "sleep 1.5; exit 3"], ["true"], done=True)
    assert status == 1 and "world exited with status 3" in printed


def test_that_a_monitor_gone_without_the_final_tick_is_a_failure(
    router: tuple[Child, str],
) -> None:
    status, printed = _supervise(router, ["sh", "-c", "sleep 20"], ["true"], done=False)
    assert status == 1 and "monitor exited with status 0" in printed


def test_that_a_child_a_signal_ended_is_reported_with_the_signals_name(
    router: tuple[Child, str],
) -> None:
    killed = ["sh", "-c", "kill -9 $$"]
    status, printed = _supervise(router, ["sh", "-c", "sleep 20"], killed, done=False)
    assert status == 1 and "monitor exited with status -9, killed by SIGKILL" in printed


def test_that_the_run_is_timed_and_reported_before_a_viewer_is_kept_open(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from deploy import launcher
    from deploy.children import LaunchError

    order: list[str] = []

    def no_processes(self: launcher.Mission) -> Roles:
        raise LaunchError("stand-in")

    monkeypatch.setattr(launcher.Mission, "spawn", no_processes)
    monkeypatch.setattr(launcher.Mission, "collect", lambda self, t0: order.append("timed"))
    monkeypatch.setattr(launcher.Mission, "_keep_viewer", lambda self, s: order.append("viewer"))
    opts = dataclasses.replace(RunOptions(), out=tmp_path / "run", viewer=True)
    status = launcher.run_mission(opts, io.StringIO(), lambda: order.append("reported"))

    assert status == 1
    assert order == ["timed", "reported", "viewer"]


def test_that_an_agent_forked_by_the_fork_server_survives_a_write_to_a_closed_connection() -> None:
    # a frozen agent's router connection is closed while it is stopped; its first write after
    # SIGCONT must fail with EPIPE (which Zenoh handles), as in a process started with
    # ``python -m``, and not kill it with SIGPIPE
    r, w = os.pipe()
    os.close(r)
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        code = 1
        try:
            agent_signals()
            os.write(w, b"x")
        except BrokenPipeError:
            code = 0
        finally:
            os._exit(code)
    os.close(w)
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0
