"""The processes of a running mission, found by their command lines (for benchmarks)."""

from __future__ import annotations

import os
from pathlib import Path


def pids_with(*markers: str) -> list[int]:
    """Pids of the processes whose command line contains every one of ``markers``."""
    out = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if all(m in cmd for m in markers):
            out.append(int(pid))
    return out


def comm(pid: int) -> str:
    """The process name (``/proc/PID/comm``), '' when it is gone."""
    try:
        return Path(f"/proc/{pid}/comm").read_text().strip()
    except OSError:
        return ""


def pss_mb(pid: int) -> float | None:
    """Proportional set size of ``pid`` [MB]: its resident pages, each shared page divided
    among the processes sharing it (agents forked from one server share their libraries)."""
    try:
        for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines():
            if line.startswith("Pss:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def rss_mb(pid: int) -> float | None:
    """Resident memory of ``pid`` [MB], or None when it is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None
