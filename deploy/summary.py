"""``summary.json``: the run's figures as a typed tree, documented field by field in
docs/summary.md.

The monitor fills a :class:`Summary` and writes it with :func:`write_summary`; each
dataclass field is a JSON key of the same name (``Realignment.with_`` is ``with``), in field
order. The launcher then adds what only it knows: ``wall_seconds``, ``realtime_factor`` and
``wall_phases`` over the whole run, and ``faults.process`` (:class:`ProcessFault`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any, TypedDict

#: the layout of the tree; a change of a key's meaning or a removed key raises it
SUMMARY_VERSION = 1
#: field metadata: the JSON key of a field whose name is a Python keyword
KEY = "key"
#: field metadata: the key is left out of the JSON while the field is None
OMIT_NONE = "omit_none"


@dataclass
class CoverageSummary:
    final: float
    t50_s: float | None
    t90_s: float | None
    series: list[list[float]]


@dataclass
class AgentSummary:
    id: int
    alive_at_end: bool
    distance_m: float
    ate_rmse_m: float | None
    odometry_ate_rmse_m: float | None
    map_precision: float | None
    map_wall_coverage: float | None
    radio_packets_sent: int
    radio_bytes_sent: int
    radio_packets_received: int
    state_bytes: int
    rejected_messages: int
    missed_setpoints: int
    pose_samples: int
    error: str | None = None


@dataclass
class IcpPair:
    i: int
    j: int
    trans_err_m: float
    rot_err_deg: float


@dataclass
class IcpSummary:
    pairs: list[IcpPair]
    trans_err_m_median: float | None
    rot_err_deg_median: float | None


@dataclass
class RadioSummary:
    packets_sent: int
    packets_delivered: int
    packets_dropped: int
    oversize_dropped: int
    budget_dropped: int
    collided: int
    lost: int
    max_bytes_per_s_per_agent: float


@dataclass
class SafetySummary:
    wall_contacts: int
    uav_contacts: int
    uav_min_distance_m: float | None


@dataclass
class RejectedBy:
    monitor: int
    world: int
    agents: list[int]


class WallPhases(TypedDict):
    """Written by the launcher."""

    startup_s: float
    mission_s: float
    shutdown_s: float


class InjectedFault(TypedDict, total=False):
    """One schedule entry as `world.faults.Fault.describe` gives it (keys by kind)."""

    index: int
    kind: str
    agent: int
    at_s: float
    for_s: float
    start_s: float
    end_s: float | None
    p: float
    p_enter: float
    p_exit: float
    p_bad: float
    groups: list[list[int]]
    agents: list[int]


class ProcessFault(TypedDict, total=False):
    """What the launcher did for one process fault (keys by kind and outcome)."""

    index: int
    kind: str
    agent: int
    at_s: float
    applied_at_s: float
    was_alive: bool
    resumed_at_s: float
    dropped_at_s: float | None
    detection_latency_s: float | None
    readmitted_at_s: float | None
    readmission_latency_s: float | None


@dataclass
class WorldTransition:
    agent: int
    alive: bool
    at_s: float


@dataclass
class Restart:
    agent: int
    first_telemetry_s: float


@dataclass
class Realignment:
    agent: int
    with_: int = field(metadata={KEY: "with"})
    at_s: float
    after_restart_s: float
    trans_err_m: float
    rot_err_deg: float


@dataclass
class UnreachedWindow:
    """A window fault whose start the run did not reach."""

    index: int
    kind: str
    reached: bool = False


@dataclass
class FaultWindow:
    """What the monitor observed over a window fault the run reached."""

    index: int
    kind: str
    reached: bool
    delivered: int | None
    lost: int | None
    coverage_gain: float | None
    distance_m: list[float]
    wall_contacts: int
    resync_after_s: list[float | None] | None = field(default=None, metadata={OMIT_NONE: True})


@dataclass
class FaultsObserved:
    world_transitions: list[WorldTransition]
    restarts: list[Restart]
    realignments: list[Realignment]
    windows: list[FaultWindow | UnreachedWindow]


@dataclass
class FaultsSummary:
    injected: list[InjectedFault]
    observed: FaultsObserved
    process: list[ProcessFault] | None = field(default=None, metadata={OMIT_NONE: True})


@dataclass(kw_only=True)
class Summary:
    summary_version: int = SUMMARY_VERSION
    world: str
    agents: int
    seed: int
    sim_seconds: float
    wall_seconds: float
    realtime_factor: float
    wall_phases: WallPhases | None = None
    coverage: CoverageSummary
    per_agent: list[AgentSummary]
    icp: IcpSummary
    radio: RadioSummary
    safety: SafetySummary
    rejected_messages: int
    rejected_by: RejectedBy
    faults: FaultsSummary | None
    link: str
    onboard: str = "paper"
    explorer: str | None = None


def to_json(value: Any) -> Any:
    """``value`` as JSON-ready dicts, lists and scalars (dataclasses by field, in order)."""
    if is_dataclass(value) and not isinstance(value, type):
        out: dict[str, Any] = {}
        for f in fields(value):
            v = getattr(value, f.name)
            if v is None and f.metadata.get(OMIT_NONE):
                continue
            out[f.metadata.get(KEY, f.name)] = to_json(v)
        return out
    if isinstance(value, dict):
        return {k: to_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_json(v) for v in value]
    return value


def write_summary(path: Path, summary: Summary) -> None:
    """Write atomically: a reader never sees half a file."""
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(to_json(summary), indent=2) + "\n")
    tmp.replace(path)
