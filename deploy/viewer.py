"""A live Rerun viewer for `nanoswarm run --viewer`, listening on 127.0.0.1 only.

`open_viewer` starts the ``rerun`` CLI binary as a child process in its own process group:

- ``native``: the desktop viewer (``rerun --bind 127.0.0.1 --port P``), which hosts its own
  gRPC server on P; needs a display (``DISPLAY`` or ``WAYLAND_DISPLAY``).
- ``web``: ``rerun --serve-web --bind 127.0.0.1 --port P --web-viewer-port Q``: a gRPC proxy on
  P and the web viewer over HTTP on Q; open `Viewer.url` in a browser.
- ``auto``: native where a display exists (falling back to web if it fails to start), else web.

Rerun's Python servers (``rr.serve_grpc``/``rr.serve_web_viewer``) bind every interface, so they
are not used. Readiness is detected by polling the ports, never by sleeping a fixed time.
The child is stopped by SIGTERM (then SIGKILL) to its process group on `Viewer.close`.
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
import shutil
import signal
import socket
import subprocess
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from urllib.parse import quote

HOST = "127.0.0.1"


class ViewerError(RuntimeError):
    """The viewer could not be started or did not become ready in time."""


def rerun_binary() -> str:
    """Path of the ``rerun`` executable shipped with rerun-sdk (no Python wrapper process)."""
    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.origin is not None:
        exe = Path(spec.origin).parent / "rerun"
        if exe.exists():
            return str(exe)
    found = shutil.which("rerun")
    if found is None:
        raise ViewerError("the rerun CLI is not installed (pip install rerun-sdk)")
    return found


def free_port(host: str = HOST) -> int:
    """A TCP port that was free on ``host`` a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def has_display(env: Mapping[str, str] | None = None) -> bool:
    """Whether a graphical display is available (``DISPLAY`` or ``WAYLAND_DISPLAY`` set)."""
    e = os.environ if env is None else env
    return bool(e.get("DISPLAY") or e.get("WAYLAND_DISPLAY"))


def port_open(port: int, host: str = HOST, timeout_s: float = 0.2) -> bool:
    """Whether a TCP connection to ``host:port`` succeeds."""
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            return True
    except OSError:
        return False


@dataclass
class Viewer:
    """A running viewer child process.

    Attributes:
        mode: ``"native"`` or ``"web"``.
        url: what to show the user (the web viewer's address, or the gRPC URL when native).
        grpc_url: the gRPC proxy to give `deploy.recording.Recorder` as ``viewer_url``.
        process: the child (leader of its own process group).
    """

    mode: str
    url: str
    grpc_url: str
    process: subprocess.Popen[bytes]
    ports: tuple[int, ...] = field(default=())

    def alive(self) -> bool:
        """Whether the child is still running."""
        return self.process.poll() is None

    def wait(self, timeout_s: float | None = None) -> int | None:
        """Wait for the child to exit by itself (e.g. the user closes the native window)."""
        try:
            return self.process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            return None

    def close(self, timeout_s: float = 3.0) -> None:
        """Stop the child's process group: SIGTERM, then SIGKILL after ``timeout_s``."""
        p = self.process
        if p.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGTERM)
            try:
                p.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=timeout_s)
        # Reap any grandchildren left in the group.
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(p.pid, signal.SIGKILL)

    def __enter__(self) -> Viewer:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def _start(
    mode: str,
    grpc_port: int,
    web_port: int,
    timeout_s: float,
    log_path: Path | None,
    memory_limit: str,
) -> Viewer:
    exe = rerun_binary()
    grpc_url = f"rerun+http://{HOST}:{grpc_port}/proxy"
    if mode == "web":
        args = [
            exe,
            "--serve-web",
            "--bind",
            HOST,
            "--port",
            str(grpc_port),
            "--web-viewer-port",
            str(web_port),
            "--server-memory-limit",
            memory_limit,
        ]
        ports: tuple[int, ...] = (grpc_port, web_port)
        url = f"http://{HOST}:{web_port}/?url={quote(grpc_url, safe='')}"
    else:
        args = [exe, "--bind", HOST, "--port", str(grpc_port), "--memory-limit", memory_limit]
        ports = (grpc_port,)
        url = grpc_url
    out = open(log_path, "ab") if log_path is not None else subprocess.DEVNULL  # noqa: SIM115
    try:
        proc = subprocess.Popen(
            args,
            stdin=subprocess.DEVNULL,
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
    finally:
        if log_path is not None and not isinstance(out, int):
            out.close()
    viewer = Viewer(mode=mode, url=url, grpc_url=grpc_url, process=proc, ports=ports)
    deadline = time.monotonic() + timeout_s
    pending = list(ports)
    while pending:
        if proc.poll() is not None:
            viewer.close()
            raise ViewerError(f"rerun ({mode}) exited with status {proc.returncode} at start-up")
        if time.monotonic() > deadline:
            viewer.close()
            raise ViewerError(f"rerun ({mode}) did not listen on {HOST}:{pending} in {timeout_s} s")
        if port_open(pending[0]):
            pending.pop(0)
        else:
            time.sleep(0.05)
    return viewer


def open_viewer(
    mode: str = "auto",
    *,
    grpc_port: int | None = None,
    web_port: int | None = None,
    timeout_s: float = 20.0,
    log_path: Path | None = None,
    memory_limit: str = "1GiB",
) -> Viewer:
    """Start a viewer bound to 127.0.0.1 and wait until it listens.

    Args:
        mode: ``"auto"``, ``"native"`` or ``"web"`` (see the module docstring).
        grpc_port, web_port: ports to use (default: free ones picked on 127.0.0.1).
        timeout_s: how long to wait for the ports to accept connections [s].
        log_path: file to append the viewer's stdout/stderr to (default: discarded).
        memory_limit: the viewer's (native) or proxy's (web) memory cap, e.g. ``"1GiB"``.

    Returns:
        The running `Viewer`; use it as a context manager or call `Viewer.close`.

    Raises:
        ValueError: unknown mode.
        ViewerError: the CLI is missing, exited early or did not become ready in time.
    """
    if mode not in ("auto", "native", "web"):
        raise ValueError(f"viewer mode must be auto, native or web, not {mode!r}")
    chosen = ("native" if has_display() else "web") if mode == "auto" else mode
    gp = grpc_port if grpc_port is not None else free_port()
    wp = web_port if web_port is not None else free_port()
    while wp == gp:
        wp = free_port()
    try:
        return _start(chosen, gp, wp, timeout_s, log_path, memory_limit)
    except ViewerError:
        if mode != "auto" or chosen != "native":
            raise
        gp = free_port()
        wp = free_port()
        while wp == gp:
            wp = free_port()
        return _start("web", gp, wp, timeout_s, log_path, memory_limit)
