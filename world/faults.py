"""Fault schedules: what goes wrong during a run, and when (``nanoswarm run --faults FILE``).

A schedule is a JSON file ``{"faults": [entry, ...]}``; each entry is one of

=================  =========================================================================
kind               fields (times in simulated seconds)
=================  =========================================================================
``loss``           ``p`` in [0, 1]; optional ``agents`` (packets from or to them); window
``burst``          ``p_enter``, ``p_exit`` in (0, 1] (Gilbert–Elliott, per tick); optional
                   ``p_bad`` (loss in the bad state, default 1) and ``agents``; window
``partition``      ``groups`` (disjoint lists of ids; packets between groups are lost, an
                   agent in no group hears nobody); window
``blackout``       every packet lost (optional ``agents``: only from or to them); window
``kill``           ``agent``, ``at_s``: the agent process is killed (SIGKILL)
``restart``        ``agent``, ``at_s``: the agent is (killed if alive and) started again; it
                   begins a new map at the pose where it restarts
``freeze``         ``agent``, ``at_s``, ``for_s`` > 0: SIGSTOP, then SIGCONT ``for_s`` later
``sensor_dropout`` ``agent``; window: its Multi-ranger beams report no return (32767 mm)
=================  =========================================================================

A window is ``start_s`` (default 0) to ``end_s`` (default: the end of the run), half-open.
Unknown keys are errors (they are usually typos); ``"comment"`` is allowed anywhere.

The radio faults act through :class:`RadioFaults`, a ``Medium.extra_loss`` filter whose
Gilbert–Elliott chains draw from the generator the world gives it, so the same seed gives
the same losses. Everything here is pure apart from :func:`load_faults` reading the file.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from protocol.jsonfile import JsonFileError, read_json

RADIO_KINDS = ("loss", "burst", "partition", "blackout")
PROCESS_KINDS = ("kill", "restart", "freeze")
KINDS = (*RADIO_KINDS, *PROCESS_KINDS, "sensor_dropout")
MAX_AGENT_ID = 1023

_WINDOW = {"start_s", "end_s"}
_FIELDS: dict[str, tuple[set[str], set[str]]] = {  # kind: (required, optional)
    "loss": ({"p"}, _WINDOW | {"agents"}),
    "burst": ({"p_enter", "p_exit"}, _WINDOW | {"agents", "p_bad"}),
    "partition": ({"groups"}, _WINDOW),
    "blackout": (set(), _WINDOW | {"agents"}),
    "kill": ({"agent", "at_s"}, set()),
    "restart": ({"agent", "at_s"}, set()),
    "freeze": ({"agent", "at_s", "for_s"}, set()),
    "sensor_dropout": ({"agent"}, _WINDOW),
}


class FaultError(ValueError):
    """A fault schedule that cannot be used; the message is one line naming file and entry."""


@dataclass(frozen=True)
class Fault:
    """One entry of a schedule, validated.

    ``start_s``/``end_s``: the window [s] (for ``kill``/``restart`` both are ``at_s``; for
    ``freeze`` the window is ``at_s`` to ``at_s + for_s``). ``agents``: the agents a radio
    fault is restricted to (None: all). ``agent``: the target of a process or sensor fault.
    """

    index: int
    kind: str
    start_s: float = 0.0
    end_s: float = math.inf
    p: float = 0.0
    p_enter: float = 0.0
    p_exit: float = 1.0
    p_bad: float = 1.0
    agents: tuple[int, ...] | None = None
    groups: tuple[tuple[int, ...], ...] = ()
    agent: int | None = None

    def active(self, t_s: float) -> bool:
        """Whether the window holds simulated time ``t_s``."""
        return self.start_s <= t_s < self.end_s

    def involves(self, sender: int, receiver: int) -> bool:
        """Whether a radio fault applies to the link ``sender`` → ``receiver``."""
        return self.agents is None or sender in self.agents or receiver in self.agents

    def ids(self) -> set[int]:
        """Every agent id the entry names."""
        out = set(self.agents or ())
        out.update(i for g in self.groups for i in g)
        if self.agent is not None:
            out.add(self.agent)
        return out

    def describe(self) -> dict[str, Any]:
        """The entry as the summary reports it (JSON-ready; an open window end is null)."""
        d: dict[str, Any] = {"index": self.index, "kind": self.kind}
        if self.kind in PROCESS_KINDS:
            d["agent"] = self.agent
            d["at_s"] = self.start_s
            if self.kind == "freeze":
                d["for_s"] = round(self.end_s - self.start_s, 6)
            return d
        d["start_s"] = self.start_s
        d["end_s"] = self.end_s if math.isfinite(self.end_s) else None
        if self.kind == "loss":
            d["p"] = self.p
        if self.kind == "burst":
            d.update(p_enter=self.p_enter, p_exit=self.p_exit, p_bad=self.p_bad)
        if self.kind == "partition":
            d["groups"] = [list(g) for g in self.groups]
        if self.agents is not None:
            d["agents"] = list(self.agents)
        if self.agent is not None:
            d["agent"] = self.agent
        return d


@dataclass(frozen=True)
class FaultSchedule:
    """A validated schedule: the entries in file order."""

    faults: tuple[Fault, ...] = ()
    source: str = "<none>"

    def of_kind(self, *kinds: str) -> list[Fault]:
        return [f for f in self.faults if f.kind in kinds]

    @property
    def radio(self) -> list[Fault]:
        return self.of_kind(*RADIO_KINDS)

    @property
    def process(self) -> list[Fault]:
        """Process faults in the order they happen (kill, restart, freeze)."""
        return sorted(self.of_kind(*PROCESS_KINDS), key=lambda f: (f.start_s, f.index))

    def restarts_of(self, agent: int) -> list[float]:
        """Times [s] of the scheduled restarts of ``agent``, in order."""
        return sorted(f.start_s for f in self.of_kind("restart") if f.agent == agent)

    def dropout(self, n: int, t_s: float) -> NDArray[np.bool_]:
        """``(n,)``: which agents' Multi-rangers are out at simulated time ``t_s``."""
        out = np.zeros(n, dtype=bool)
        for f in self.of_kind("sensor_dropout"):
            if f.agent is not None and f.agent < n and f.active(t_s):
                out[f.agent] = True
        return out

    def check_agents(self, n: int) -> None:
        """Raise :class:`FaultError` when an entry names an agent id ``>= n``."""
        for f in self.faults:
            bad = sorted(i for i in f.ids() if i >= n)
            if bad:
                raise FaultError(
                    f"{self.source}: faults[{f.index}] ({f.kind}): agent {bad[0]} does not "
                    f"exist (the run has {n} agents, ids 0 to {n - 1})"
                )

    def describe(self) -> list[dict[str, Any]]:
        return [f.describe() for f in self.faults]


def load_faults(path: str | Path, n_agents: int | None = None) -> FaultSchedule:
    """Read and validate a schedule file.

    Args:
        path: the JSON file.
        n_agents: when given, every agent id named must be below it.

    Raises:
        FaultError: unreadable file, not JSON, or a malformed entry (the message names the
            file and ``faults[<index>]``).
    """
    p = Path(path)
    try:
        obj = read_json(p)
    except JsonFileError as exc:
        raise FaultError(str(exc)) from None
    schedule = parse_faults(obj, str(p))
    if n_agents is not None:
        schedule.check_agents(n_agents)
    return schedule


def parse_faults(obj: Any, source: str = "<faults>") -> FaultSchedule:
    """Validate a decoded schedule (see the module docstring); raise :class:`FaultError`."""
    if not isinstance(obj, dict) or "faults" not in obj:
        raise FaultError(f'{source}: expected an object {{"faults": [...]}}')
    extra = set(obj) - {"faults", "comment"}
    if extra:
        raise FaultError(f"{source}: unknown key {sorted(extra)[0]!r} (expected 'faults')")
    entries = obj["faults"]
    if not isinstance(entries, list):
        raise FaultError(f"{source}: 'faults' must be a list")
    faults = tuple(_entry(e, k, source) for k, e in enumerate(entries))
    return FaultSchedule(faults, source)


class _EntryError(Exception):
    pass


def _entry(e: Any, k: int, source: str) -> Fault:
    kind = e.get("kind") if isinstance(e, dict) else None
    label = f"{source}: faults[{k}]" + (f" ({kind})" if isinstance(kind, str) else "")
    try:
        return _parse_entry(e, k)
    except _EntryError as exc:
        raise FaultError(f"{label}: {exc}") from None


def _parse_entry(e: Any, k: int) -> Fault:
    if not isinstance(e, dict):
        raise _EntryError("expected an object with a 'kind'")
    kind = e.get("kind")
    if kind not in KINDS:
        raise _EntryError(f"unknown kind {kind!r:.40} (one of {', '.join(KINDS)})")
    required, optional = _FIELDS[kind]
    keys = set(e) - {"kind", "comment"}
    missing = sorted(required - keys)
    if missing:
        raise _EntryError(f"missing {missing[0]!r}")
    unknown = sorted(keys - required - optional)
    if unknown:
        raise _EntryError(f"unknown key {unknown[0]!r:.40}")
    if kind in PROCESS_KINDS:
        agent = _agent(e["agent"], "agent")
        at = _time(e["at_s"], "at_s")
        end = at
        if kind == "freeze":
            for_s = _time(e["for_s"], "for_s")
            if for_s <= 0:
                raise _EntryError(f"for_s must be positive, got {for_s:g}")
            end = at + for_s
        return Fault(k, kind, start_s=at, end_s=end, agent=agent)
    start = _time(e.get("start_s", 0.0), "start_s")
    end = _time(e["end_s"], "end_s") if "end_s" in e and e["end_s"] is not None else math.inf
    if end <= start:
        raise _EntryError(f"end_s {end:g} must be after start_s {start:g}")
    agents = _agents(e["agents"], "agents") if "agents" in e else None
    if kind == "loss":
        return Fault(k, kind, start, end, p=_prob(e["p"], "p"), agents=agents)
    if kind == "burst":
        p_enter = _prob(e["p_enter"], "p_enter", open_lo=True)
        p_exit = _prob(e["p_exit"], "p_exit", open_lo=True)
        p_bad = _prob(e.get("p_bad", 1.0), "p_bad")
        return Fault(
            k, kind, start, end, p_enter=p_enter, p_exit=p_exit, p_bad=p_bad, agents=agents
        )
    if kind == "partition":
        return Fault(k, kind, start, end, groups=_groups(e["groups"]))
    if kind == "blackout":
        return Fault(k, kind, start, end, agents=agents)
    return Fault(k, kind, start, end, agent=_agent(e["agent"], "agent"))


def _number(v: Any, name: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise _EntryError(f"{name} must be a finite number, got {v!r:.40}")
    return float(v)


def _time(v: Any, name: str) -> float:
    t = _number(v, name)
    if t < 0:
        raise _EntryError(f"{name} must be >= 0, got {t:g}")
    return t


def _prob(v: Any, name: str, open_lo: bool = False) -> float:
    p = _number(v, name)
    if p > 1 or p < 0 or (open_lo and p == 0):
        raise _EntryError(f"{name} must be in {'(' if open_lo else '['}0, 1], got {p:g}")
    return p


def _agent(v: Any, name: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= MAX_AGENT_ID:
        raise _EntryError(f"{name} must be an agent id (an integer >= 0), got {v!r:.40}")
    return v


def _agents(v: Any, name: str) -> tuple[int, ...]:
    if not isinstance(v, list) or not v:
        raise _EntryError(f"{name} must be a non-empty list of agent ids")
    ids = tuple(_agent(x, name) for x in v)
    if len(set(ids)) != len(ids):
        raise _EntryError(f"{name} names an agent twice")
    return ids


def _groups(v: Any) -> tuple[tuple[int, ...], ...]:
    if not isinstance(v, list) or not v:
        raise _EntryError("groups must be a non-empty list of lists of agent ids")
    groups = tuple(_agents(g, "groups") for g in v)
    seen: set[int] = set()
    for g in groups:
        if seen & set(g):
            raise _EntryError(f"agent {sorted(seen & set(g))[0]} is in two groups")
        seen |= set(g)
    return groups


class RadioFaults:
    """The schedule's radio faults as a ``Medium.extra_loss`` filter.

    Call :meth:`advance` once per tick before the medium delivers; it steps every active
    Gilbert–Elliott chain (one per ordered link and ``burst`` entry: good → bad with
    ``p_enter``, bad → good with ``p_exit``; a chain starts good when its window opens).
    """

    def __init__(
        self, faults: Iterable[Fault], n: int, dt: float, rng: np.random.Generator
    ) -> None:
        self.faults = [f for f in faults if f.kind in RADIO_KINDS]
        self.n = n
        self.dt = dt
        self._rng = rng
        self._bad: dict[int, NDArray[np.bool_]] = {}
        self._tick = -1
        self._active: list[Fault] = []
        self._group = {
            f.index: _group_of(f.groups, n) for f in self.faults if f.kind == "partition"
        }

    def advance(self, tick: int) -> None:
        """Enter tick ``tick``: update the active faults and step the burst chains."""
        if tick == self._tick:
            return
        self._tick = tick
        t_s = tick * self.dt
        self._active = [f for f in self.faults if f.active(t_s)]
        for f in self.faults:
            if f.kind != "burst":
                continue
            if not f.active(t_s):
                self._bad.pop(f.index, None)
                continue
            bad = self._bad.get(f.index)
            if bad is None:
                self._bad[f.index] = np.zeros((self.n, self.n), dtype=bool)
                continue
            u = self._rng.random((self.n, self.n))
            self._bad[f.index] = np.where(bad, u >= f.p_exit, u < f.p_enter)

    def extra_loss(self, sender: int, receiver: int, tick: int) -> float:
        """Probability in [0, 1] that the faults lose a packet on ``sender`` → ``receiver``."""
        if tick != self._tick:
            self.advance(tick)
        keep = 1.0
        for f in self._active:
            if f.kind == "partition":
                g = self._group[f.index]
                if g[sender] < 0 or g[sender] != g[receiver]:
                    return 1.0
                continue
            if not f.involves(sender, receiver):
                continue
            if f.kind == "blackout":
                return 1.0
            if f.kind == "loss":
                keep *= 1.0 - f.p
            elif self._bad[f.index][sender, receiver]:
                keep *= 1.0 - f.p_bad
        return 1.0 - keep


def _group_of(groups: tuple[tuple[int, ...], ...], n: int) -> NDArray[np.int64]:
    """``(n,)``: each agent's group index, −1 for an agent in no group (cut off)."""
    g = np.full(n, -1, dtype=np.int64)
    for k, members in enumerate(groups):
        for i in members:
            if i < n:
                g[i] = k
    return g
