"""Process lifetime helpers shared by every role: stop flags, parent death, readiness lines.

Every role's ``main`` calls :func:`die_with_parent` so that it dies when the launcher does
(Linux ``PR_SET_PDEATHSIG``), and :func:`stop_on_signals` so that SIGTERM and SIGINT set a
flag the role's bounded loop checks, letting it close its Zenoh session and write its files.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import difflib
import os
import re
import signal
import sys
import threading
from collections.abc import Iterator, Sequence
from types import FrameType
from typing import NoReturn

_PR_SET_PDEATHSIG = 1


class OneLineParser(argparse.ArgumentParser):
    """argparse whose bad input is one line on stderr, ``PROG: error: MESSAGE``, and status 2
    (not the whole usage), with the nearest option or subcommand for a mistyped one ("did you
    mean --agents?"): every ``nanoswarm`` command parses with it."""

    def error(self, message: str) -> NoReturn:
        sys.stderr.write(f"{self.prog}: error: {message}{self._suggestion(message)}\n")
        raise SystemExit(2)

    def _suggestion(self, message: str) -> str:
        """ "; did you mean X?" for the first unknown option or choice with a near one."""
        unknown = re.match(r"unrecognized arguments: (.*)", message)
        if unknown:
            for word in unknown.group(1).split():
                if word.startswith("--"):
                    near = _nearest(word.split("=")[0], _option_strings(self))
                    if near:
                        return f"; did you mean {near}?"
            return ""
        choice = re.search(r"invalid choice: '([^']*)' \(choose from (.*)\)", message)
        if choice:
            near = _nearest(choice.group(1), re.findall(r"'([^']*)'", choice.group(2)))
            return f"; did you mean {near}?" if near else ""
        return ""


def _option_strings(parser: argparse.ArgumentParser) -> list[str]:
    """Every long option of ``parser`` and of its subcommands' parsers."""
    out: list[str] = []
    for action in parser._actions:
        out += [o for o in action.option_strings if o.startswith("--")]
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                out += _option_strings(sub)
    return sorted(set(out))


def _nearest(word: str, candidates: Sequence[str]) -> str | None:
    found = difflib.get_close_matches(word, candidates, n=1, cutoff=0.6)
    return found[0] if found else None


def die_with_parent(sig: int = signal.SIGTERM) -> None:
    """Ask the kernel to send ``sig`` to this process when its parent exits (Linux only)."""
    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
    if os.getppid() == 1:  # the parent is already gone
        os.kill(os.getpid(), sig)


def batch_scheduling() -> bool:
    """Mark this process CPU-bound and non-interactive for the kernel (Linux ``SCHED_BATCH``,
    no privileges needed): it no longer preempts the running process when it wakes, and runs
    longer slices. For agents: dozens of them time-share two cores, and fewer switches leave
    each one's numpy working set in the caches. Returns whether it took effect."""
    try:
        os.sched_setscheduler(0, os.SCHED_BATCH, os.sched_param(0))
    except (OSError, AttributeError):
        return False
    return True


def set_from_handler(event: threading.Event) -> None:
    """Set ``event`` from a signal handler. A handler runs in the main thread between two of
    its bytecodes, possibly while that thread holds the event's own lock inside
    ``event.wait``; ``event.set()`` there would wait for that lock forever. A short thread sets
    it instead: the handler returns once it is set (the usual case) or after at most 0.1 s, and
    then the thread sets it as soon as the main thread lets go of the lock."""
    setter = threading.Thread(target=event.set, name="set-from-signal", daemon=True)
    setter.start()
    setter.join(0.1)


def stop_on_signals(*sigs: int) -> threading.Event:
    """An event set by SIGTERM/SIGINT (or ``sigs``) instead of raising in the main loop."""
    stop = threading.Event()

    def handler(signum: int, frame: FrameType | None) -> None:
        set_from_handler(stop)

    for s in sigs or (signal.SIGTERM, signal.SIGINT):
        signal.signal(s, handler)
    return stop


def announce_ready(role: str) -> None:
    """Print the readiness line a parent process waits for."""
    sys.stdout.write(f"READY {role}\n")
    sys.stdout.flush()


PROFILE_ENV = "NANOSWARM_PROFILE"


@contextlib.contextmanager
def profiled(role: str) -> Iterator[None]:
    """Profile this process's main thread with cProfile when ``$NANOSWARM_PROFILE`` names a
    directory: the statistics go to ``DIR/ROLE-PID.prof`` on the way out (read them with
    ``python -m pstats``). Unset, this does nothing. The clock is the thread's CPU time, so a
    process waiting for a core (or for a message) is not charged for it; Zenoh's and rerun's
    own threads are not in the profile."""
    out = os.environ.get(PROFILE_ENV)
    if not out:
        yield
        return
    import cProfile
    import time

    prof = cProfile.Profile(time.thread_time)
    prof.enable()
    try:
        yield
    finally:
        prof.disable()
        os.makedirs(out, exist_ok=True)
        prof.dump_stats(os.path.join(out, f"{role}-{os.getpid()}.prof"))
