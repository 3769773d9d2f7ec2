"""``summary.json``: the run's figures as a typed tree, documented field by field in
docs/summary.md.

The monitor fills a :class:`Summary` and writes it with :func:`write_summary`; each
dataclass field is a JSON key of the same name (``Realignment.with_`` is ``with``), in field
order. The launcher then adds what only it knows: ``wall_seconds``, ``realtime_factor`` and
``wall_phases`` over the whole run, and ``faults.process`` (:class:`ProcessFault`).

Floats are rounded as they are serialised (:func:`to_json`), to a number of decimals set by
the unit their key ends in (`DECIMALS`).
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import math
import os
import subprocess
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any, TypedDict

#: the layout of the tree; a change of a key's meaning or a removed key raises it
SUMMARY_VERSION = 1
#: field metadata: the JSON key of a field whose name is a Python keyword
KEY = "key"
#: field metadata: the key is left out of the JSON while the field is None
OMIT_NONE = "omit_none"
#: decimals of a float by the unit its key ends in (the first suffix that matches): seconds
#: to the millisecond, metres to 10 µm, degrees to 1e-4; any other float (fractions,
#: ratios, rates, probabilities) keeps `OTHER_DECIMALS`
DECIMALS = (("_s", 3), ("_m", 5), ("_m_median", 5), ("_deg", 4), ("_deg_median", 4))
OTHER_DECIMALS = 5
#: the source tree's root (for its git commit, where it is a checkout)
SOURCE_ROOT = Path(__file__).resolve().parents[1]


@functools.cache
def software_version() -> str:
    """The installed nanoswarm package's version ("0+unknown" when it is not installed)."""
    from importlib import metadata

    try:
        return metadata.version("nanoswarm")
    except metadata.PackageNotFoundError:
        return "0+unknown"


@functools.cache
def software_commit() -> str | None:
    """The git commit of the source tree the run's code comes from; None outside a checkout."""
    if not (SOURCE_ROOT / ".git").exists():
        return None
    try:
        out = subprocess.run(
            ["git", "-C", str(SOURCE_ROOT), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    commit = out.stdout.strip()
    return commit if out.returncode == 0 and commit else None


def file_sha256(path: Path) -> str:
    """The SHA-256 of a file's bytes, in hex."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@dataclass
class OptionsSummary:
    """What shaped the run beside ``world``, ``agents`` and ``seed``; None: not told (a
    monitor started alone)."""

    duration_s: float | None = None
    speed: float | None = None
    loss: float | None = None
    flow_drift: float | None = None
    map_size: int | None = None
    known_starts: bool | None = None
    viewer: bool | None = None
    faults_file: str | None = None
    faults_sha256: str | None = None

    @classmethod
    def given(
        cls, told: Mapping[str, Any] | None, faults: Path | None, viewer: bool | None
    ) -> OptionsSummary:
        """The options ``told`` (keys of this class; ValueError for another), the fault
        schedule's file and whether a live viewer was connected."""
        told = dict(told or {})
        unknown = set(told) - {f.name for f in fields(cls)}
        if unknown:
            raise ValueError(f"unknown run options {sorted(unknown)}")
        if faults is not None:
            told.update(faults_file=str(faults), faults_sha256=file_sha256(faults))
        return cls(**told, viewer=viewer)


@dataclass
class CoverageSummary:
    final: float
    t50_s: float | None
    t90_s: float | None
    series: list[list[float]]
    unseen_regions: int = 0
    unseen_m2: float = 0.0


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
    late_setpoints: int = 0
    discarded_setpoints: int = 0
    down_at_s: float | None = None
    rssi_holds: int = 0
    rssi_hold_s: float = 0.0
    rssi_slow_s: float = 0.0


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
    deliveries_per_packet: float | None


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


@dataclass
class RecordingSummary:
    """The recording's size budget and how it was kept (`deploy.recording_budget`)."""

    budget_mb: float
    decimated_from_s: float | None
    kept_every: int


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
    software_version: str = field(default_factory=software_version)
    software_commit: str | None = field(default_factory=software_commit)
    world: str
    agents: int
    seed: int
    options: OptionsSummary = field(default_factory=OptionsSummary)
    interrupted: bool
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
    recording: RecordingSummary | None = None


def decimals(key: str) -> int:
    """The decimals a float under ``key`` keeps (see `DECIMALS`)."""
    return next((n for suffix, n in DECIMALS if key.endswith(suffix)), OTHER_DECIMALS)


def to_json(value: Any, key: str = "") -> Any:
    """``value`` as JSON-ready dicts, lists and scalars (dataclasses by field, in order),
    floats rounded by the key they sit under (a list's items by the list's key)."""
    if is_dataclass(value) and not isinstance(value, type):
        out: dict[str, Any] = {}
        for f in fields(value):
            v = getattr(value, f.name)
            if v is None and f.metadata.get(OMIT_NONE):
                continue
            name = f.metadata.get(KEY, f.name)
            out[name] = to_json(v, name)
        return out
    if isinstance(value, dict):
        return {k: to_json(v, k) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_json(v, key) for v in value]
    if isinstance(value, float) and math.isfinite(value):
        return round(float(value), decimals(key))
    return value


def write_summary(path: Path, summary: Summary) -> None:
    """Write atomically: a reader never sees half a file (see `write_json`)."""
    write_json(path, to_json(summary))


def write_json(path: Path, data: dict[str, Any]) -> None:
    """Write ``data`` to ``path`` atomically: a temporary file renamed over it, so that a
    reader never sees half a file and a full disk (an `OSError`, raised) leaves what was
    there before; the temporary file does not stay."""
    tmp = path.with_suffix(".json.tmp")
    try:
        with open(tmp, "w") as f:
            f.write(json.dumps(data, indent=2) + "\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
