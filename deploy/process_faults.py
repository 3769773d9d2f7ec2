"""The launcher's process faults: ``kill``, ``restart`` and ``freeze`` at their simulated times.

``kill`` is SIGKILL; ``restart`` kills the agent if alive and starts a new process with the
same id (logging to ``agent<id>.<n>.log``); ``freeze`` is SIGSTOP, then SIGCONT ``for_s``
later. The records say when each was applied and, with the world's verdict on who is alive
(``Truth.alive``), how long the world took to drop, re-admit or re-join the agent
(wall-clock seconds): the summary's ``faults.process``.
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import time
from collections.abc import Callable
from typing import IO, Any

from deploy.children import TERM_GRACE_S, Child
from world.faults import Fault, FaultSchedule


class ProcessFaults:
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
                self._resume(f, pid, t_s)
        while self.todo and t_s >= self.todo[0].start_s:
            f = self.todo.pop(0)
            assert f.agent is not None
            if f.agent < len(self.agents):
                self._apply(f, f.agent, t_s)

    def _resume(self, f: Fault, pid: int, t_s: float) -> None:
        self.frozen.remove((f, pid))
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGCONT)
        rec = self._record(f)
        rec.update(resumed_at_s=round(t_s, 3), _resumed_wall=time.monotonic())
        self._say(f"resumed agent {f.agent} at {t_s:.1f} s")

    def _apply(self, f: Fault, i: int, t_s: float) -> None:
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
            return
        child.reported = True
        if child.alive():
            child.signal(signal.SIGKILL)
            child.wait(TERM_GRACE_S)
        if f.kind == "kill":
            self._say(f"killed agent {i} at {t_s:.1f} s")
            return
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
