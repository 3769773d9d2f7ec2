"""The Rerun viewer, listening on 127.0.0.1 only: live for `nanoswarm run --viewer`, and on a
recording for ``nanoswarm view RUN_DIR|FILE.rrd`` (`view`).

`open_viewer` starts the ``rerun`` CLI binary as a child process in its own process group:

- ``native``: the desktop viewer (``rerun --bind 127.0.0.1 --port P``), which hosts its own
  gRPC server on P; needs a display (``DISPLAY`` or ``WAYLAND_DISPLAY``).
- ``web``: ``rerun --serve-web --bind 127.0.0.1 --port P --web-viewer-port Q``: a gRPC proxy on
  P and the web viewer over HTTP on Q; open `Viewer.url` in a browser.
- ``auto``: native where a display exists (falling back to web if it fails to start), else web.

Rerun's Python servers (``rr.serve_grpc``/``rr.serve_web_viewer``) bind every interface, so they
are not used. Readiness is detected by polling the ports, never by sleeping a fixed time.
The child is stopped by SIGTERM (then SIGKILL) to its process group on `Viewer.close`, and
by the kernel when its parent dies (``PR_SET_PDEATHSIG``). It runs with configuration and
data folders of its own (`viewer_env`), in which Rerun's analytics are switched off (the
viewer is what reports usage; the logging SDK sends nothing).
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib.util
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import TracebackType
from urllib.parse import quote

from deploy.checks import input_file_problem
from deploy.children import stop_group

HOST = "127.0.0.1"
_PR_SET_PDEATHSIG = 1
#: the least memory the server of `view` buffers a recording in, and its multiple of the
#: file's size (the server drops the oldest data beyond its limit)
VIEW_MEMORY_MIN_MIB = 1024
VIEW_MEMORY_PER_FILE_BYTE = 8
#: a native viewer that cannot open its window exits within this time [s] (``auto``: then
#: the web viewer)
NATIVE_GRACE_S = 0.5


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


def _analytics_off(config: Path) -> bool:
    try:
        return json.loads(config.read_text()).get("analytics_enabled") is False
    except (OSError, ValueError, AttributeError):
        return False


def viewer_env() -> dict[str, str]:
    """The environment of every ``rerun`` process the project starts: this one's, with
    ``XDG_CONFIG_HOME`` and ``XDG_DATA_HOME`` in a folder of the project's own (under the
    user's cache, else the temporary folder) whose Rerun configuration has analytics off
    (written once by ``rerun analytics disable``; the user's own configuration is left as
    it is). Rerun 0.41 reads no environment variable that turns them off for good.

    Raises:
        ViewerError: no such folder could be made.
    """
    cache = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    candidates = (Path(cache), Path(tempfile.gettempdir()) / f"nanoswarm-{os.getuid()}")
    for base in candidates:
        home = base / "nanoswarm" / "rerun"
        env = dict(os.environ, XDG_CONFIG_HOME=str(home / "config"))
        env["XDG_DATA_HOME"] = str(home / "data")
        config = home / "config" / "rerun" / "analytics.json"
        if not _analytics_off(config):
            with contextlib.suppress(OSError, subprocess.SubprocessError):
                subprocess.run(
                    [rerun_binary(), "analytics", "disable"],
                    env=env,
                    stdin=subprocess.DEVNULL,
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                    timeout=30,
                    check=False,
                )
        if _analytics_off(config):
            return env
    raise ViewerError("could not make a Rerun configuration with its analytics off")


def _dies_with_this_process() -> Callable[[], None]:
    """A ``preexec_fn`` asking the kernel to send the child SIGTERM when this process dies
    (libc is loaded here: the child between fork and exec only calls it)."""
    libc = ctypes.CDLL(None, use_errno=True)
    parent = os.getpid()

    def preexec() -> None:
        libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        if os.getppid() != parent:  # it died before the call
            os._exit(1)

    return preexec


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
        stop_group(self.process, timeout_s)

    def __enter__(self) -> Viewer:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


@dataclass(frozen=True)
class _Launch:
    """One ``rerun`` child to start: its mode, ports and options (see `open_viewer`)."""

    mode: str
    grpc_port: int
    web_port: int
    timeout_s: float = 20.0
    log_path: Path | None = None
    memory_limit: str = "1GiB"
    recordings: tuple[Path, ...] = ()

    @property
    def grpc_url(self) -> str:
        return f"rerun+http://{HOST}:{self.grpc_port}/proxy"

    @property
    def ports(self) -> tuple[int, ...]:
        """The ports it listens on once ready."""
        return (self.grpc_port, self.web_port) if self.mode == "web" else (self.grpc_port,)

    @property
    def url(self) -> str:
        """What to show the user: the web page (its gRPC source as a query), or gRPC."""
        if self.mode == "web":
            return f"http://{HOST}:{self.web_port}/?url={quote(self.grpc_url, safe='')}"
        return self.grpc_url

    def command(self, exe: str) -> list[str]:
        """The ``rerun`` command line, every server bound to `HOST`."""
        files = [str(p) for p in self.recordings]
        if self.mode == "web":
            args = [exe, "--serve-web", *files, "--bind", HOST, "--port", str(self.grpc_port)]
            args += ["--web-viewer-port", str(self.web_port)]
            return [*args, "--server-memory-limit", self.memory_limit]
        args = [exe, *files, "--bind", HOST, "--port", str(self.grpc_port)]
        return [*args, "--memory-limit", self.memory_limit]


def _start(launch: _Launch) -> Viewer:
    """Start the ``rerun`` child of ``launch`` and wait until all its ports accept
    connections (polled), closing it on failure.

    Raises:
        ViewerError: it exited, or did not listen within ``launch.timeout_s``.
    """
    args, env = launch.command(rerun_binary()), viewer_env()
    log = launch.log_path
    out = open(log, "ab") if log is not None else subprocess.DEVNULL  # noqa: SIM115
    try:
        proc = subprocess.Popen(
            args,
            stdin=subprocess.DEVNULL,
            stdout=out,
            stderr=subprocess.STDOUT,
            env=env,
            start_new_session=True,
            preexec_fn=_dies_with_this_process(),  # libc is loaded before the fork
        )
    finally:
        if not isinstance(out, int):
            out.close()
    viewer = Viewer(launch.mode, launch.url, launch.grpc_url, proc, launch.ports)
    deadline = time.monotonic() + launch.timeout_s
    pending = list(launch.ports)
    while pending:
        what = f"rerun ({launch.mode})"
        if proc.poll() is not None:
            viewer.close()
            raise ViewerError(f"{what} exited with status {proc.returncode} at start-up")
        if time.monotonic() > deadline:
            viewer.close()
            raise ViewerError(f"{what} did not listen on {HOST}:{pending} in {launch.timeout_s} s")
        if port_open(pending[0]):
            pending.pop(0)
        else:
            time.sleep(0.05)
    return viewer


def _free_ports() -> tuple[int, int]:
    """Two distinct ports free on `HOST` a moment ago."""
    gp, wp = free_port(), free_port()
    while wp == gp:
        wp = free_port()
    return gp, wp


def open_viewer(
    mode: str = "auto",
    *,
    ports: tuple[int, int] | None = None,
    timeout_s: float = 20.0,
    log_path: Path | None = None,
    memory_limit: str = "1GiB",
    recordings: Sequence[Path] = (),
) -> Viewer:
    """Start a viewer bound to 127.0.0.1 and wait until it listens.

    Args:
        mode: ``"auto"``, ``"native"`` or ``"web"`` (see the module docstring).
        ports: the gRPC and web ports to use (default: free ones picked on 127.0.0.1).
        timeout_s: how long to wait for the ports to accept connections [s].
        log_path: file to append the viewer's stdout/stderr to (default: discarded).
        memory_limit: the viewer's (native) or proxy's (web) memory cap, e.g. ``"1GiB"``.
        recordings: ``.rrd`` files the viewer opens (none: it shows what is streamed to it).

    Returns:
        The running `Viewer`; use it as a context manager or call `Viewer.close`.

    Raises:
        ValueError: unknown mode.
        ViewerError: the CLI is missing, exited early or did not become ready in time.
    """
    if mode not in ("auto", "native", "web"):
        raise ValueError(f"viewer mode must be auto, native or web, not {mode!r}")
    chosen = ("native" if has_display() else "web") if mode == "auto" else mode
    gp, wp = ports if ports is not None else _free_ports()
    launch = _Launch(chosen, gp, wp, timeout_s, log_path, memory_limit, tuple(recordings))
    try:
        viewer = _start(launch)
        if mode == "auto" and chosen == "native" and viewer.wait(NATIVE_GRACE_S) is not None:
            viewer.close()  # its process group
            raise ViewerError("the native viewer closed at start-up (no usable display)")
        return viewer
    except ViewerError:
        if mode != "auto" or chosen != "native":
            raise
        gp, wp = _free_ports()
        return _start(replace(launch, mode="web", grpc_port=gp, web_port=wp))


def recording_of(target: Path) -> Path:
    """The recording ``nanoswarm view`` opens: ``target`` itself, or a run folder's
    ``recording.rrd``.

    Raises:
        ViewerError: there is no such file.
    """
    rrd = target / "recording.rrd" if target.is_dir() else target
    bad = input_file_problem(rrd)
    if bad is not None:
        what = "has no recording.rrd" if target.is_dir() else bad
        raise ViewerError(f"view {target}: {what}")
    return rrd


def view(target: Path, mode: str = "auto", log_path: Path | None = None) -> int:
    """``nanoswarm view``: open a run's recording in the native viewer where there is a
    display, else in the web viewer on 127.0.0.1 (its address printed); return when the
    window is closed or at Ctrl-C (status 0). Raises `ViewerError` as `open_viewer`."""
    rrd = recording_of(target)
    mib = max(VIEW_MEMORY_MIN_MIB, VIEW_MEMORY_PER_FILE_BYTE * rrd.stat().st_size // 2**20)
    viewer = open_viewer(mode, log_path=log_path, memory_limit=f"{mib}MiB", recordings=[rrd])
    where = f"open {viewer.url} in a browser" if viewer.mode == "web" else "a window"
    sys.stderr.write(f"nanoswarm: {rrd} in the {viewer.mode} viewer: {where}; Ctrl-C closes it\n")
    try:
        viewer.wait()
    except KeyboardInterrupt:
        pass
    finally:
        viewer.close()
    return 0
