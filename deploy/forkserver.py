"""Start agent processes by forking one that has already imported the agent's code.

An agent spends a fifth of a second of CPU importing numpy, Zenoh and its own code before
it can answer its first frame, and each would hold its own copy of the modules; the launcher
starts this process once instead, as ``python -m deploy.forkserver --run R agent.process``
(the arguments only mark its command line, which its agents share). It imports
`agent.process` and the default onboard (opening no Zenoh session and starting no thread),
prints ``READY forkserver``, then reads one JSON request per line on stdin,
``{"argv": [...], "log": PATH}``, and answers each with ``PID <pid>``: an agent process
running ``agent.process.main(argv)`` with its stderr in ``PATH``.

Each agent is still its own OS process, in the run's process group, named ``ns-agent``
(``/proc/PID/comm``). It is forked twice (the middle process exits at once), so it is
re-parented to the launcher, which must have made itself a *child subreaper*
(`become_subreaper`) and waits for it like for any other child. The server exits when its
stdin closes or on SIGTERM.
"""

from __future__ import annotations

import ctypes
import json
import os
import select
import signal
import sys

PR_SET_NAME = 15
PR_SET_CHILD_SUBREAPER = 36
#: the process names (``/proc/PID/comm``) of the server and of the agents it starts: their
#: command lines are the server's (``python -m deploy.forkserver --run R agent.process``)
SERVER_NAME = "ns-forkserver"
AGENT_NAME = "ns-agent"


def _prctl(option: int, arg: int | bytes) -> bool:
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return int(libc.prctl(option, arg, 0, 0, 0)) == 0
    except (OSError, AttributeError):
        return False


def become_subreaper() -> bool:
    """Make this process adopt its orphaned descendants (Linux); False where unsupported."""
    return _prctl(PR_SET_CHILD_SUBREAPER, 1)


def agent_signals() -> None:
    """The signal dispositions of a process started as ``python -m agent.process``: SIGTERM
    and SIGCHLD default, SIGINT raising KeyboardInterrupt, and SIGPIPE ignored, so that a write
    to a connection the router has closed (after a freeze, say) fails with EPIPE instead of
    killing the agent without a word."""
    for sig in (signal.SIGTERM, signal.SIGCHLD):
        signal.signal(sig, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGPIPE, signal.SIG_IGN)


def _run_agent(argv: list[str], log_path: str) -> int:
    """In the forked agent: its name, its own stdio, default signals, then the agent's main."""
    _prctl(PR_SET_NAME, AGENT_NAME.encode())
    devnull = os.open(os.devnull, os.O_RDWR)
    log = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    os.dup2(devnull, 0)
    os.dup2(devnull, 1)
    os.dup2(log, 2)
    os.close(devnull)
    os.close(log)
    agent_signals()
    from agent.process import main as agent_main

    return agent_main(argv)


def _await_adoption(middle: int, timeout_s: float = 5.0) -> None:
    """Wait until the middle process has exited, i.e. this one has been re-parented: the agent
    asks for a signal when its parent dies (`protocol.lifecycle.die_with_parent`), and that
    parent must be the launcher, not the middle process about to leave."""
    try:
        fd = os.pidfd_open(middle)
    except OSError:  # gone already
        return
    try:
        select.select([fd], [], [], timeout_s)
    finally:
        os.close(fd)


def _fork_agent(argv: list[str], log_path: str) -> int:
    """Fork the agent (twice, so that it is not this server's child); return its pid."""
    r, w = os.pipe()
    middle = os.fork()
    if middle == 0:  # the middle process: fork the agent, tell its pid, leave
        os.close(r)
        me = os.getpid()
        pid = os.fork()
        if pid == 0:
            os.close(w)
            _await_adoption(me)
            code = 1
            try:
                code = _run_agent(argv, log_path)
            except KeyboardInterrupt:
                code = 130
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else 1
            except BaseException:
                import traceback

                traceback.print_exc()
            finally:
                sys.stdout.flush()
                sys.stderr.flush()
            os._exit(code)
        os.write(w, f"{pid}\n".encode())
        os._exit(0)
    os.close(w)
    with os.fdopen(r, "rb") as pipe:
        line = pipe.readline()
    os.waitpid(middle, 0)
    return int(line)


def main() -> int:
    import agent.process  # noqa: F401 -- the point of this process: import once, fork many
    from agent.loader import OnboardChoice, resolve

    # the default onboard's code too (a twentieth of a second an agent, which 64 agents
    # starting at once would spend in turn); another onboard is imported by its agents
    resolve(OnboardChoice("paper", None))

    _prctl(PR_SET_NAME, SERVER_NAME.encode())

    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    out = sys.stdout
    out.write("READY forkserver\n")
    out.flush()
    for raw in sys.stdin:
        try:
            req = json.loads(raw)
            argv = [str(a) for a in req["argv"]]
            log_path = str(req["log"])
        except (ValueError, KeyError, TypeError) as exc:
            out.write(f"ERROR bad request: {exc}\n")
            out.flush()
            continue
        out.write(f"PID {_fork_agent(argv, log_path)}\n")
        out.flush()
    return 0


if __name__ == "__main__":
    # no BLAS thread pool to fork half of; the agents' matrices are small anyway
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    sys.exit(main())
