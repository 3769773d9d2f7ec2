"""Faults benchmark: the mission under each kind of fault, each a real mission through the CLI.

* 30 % random loss: coverage against the loss-free run's, ICP pair errors;
* kill one of three agents at 60 s with a 5 s freeze of another and burst loss: coverage at
  180 s;
* kill, restart and partition: is the restarted agent alive and aligned at the end;
* 10,000 garbage messages over every topic of a running swarm: process deaths, rejections.
"""

from __future__ import annotations

import json
import os
import re
import select
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from bench.procs import pids_with
from protocol import keys
from protocol.zconfig import open_client

SEED = 0
DURATION_S = 180.0


KEPT = Path(__file__).resolve().parent / "runs"  # each scenario's last run (gitignored)


def _mission(
    args: list[str], faults: dict[str, Any] | None = None, keep: str | None = None
) -> dict[str, Any]:
    """Fly one mission with the CLI; return its summary (``{"error": ...}`` on failure).
    ``keep``: also copy the run's folder (summary, logs) to ``bench/runs/<keep>``, so that
    a rare failure of a timing-sensitive scenario can be read afterwards."""
    with tempfile.TemporaryDirectory() as tmp:
        extra = []
        if faults is not None:
            path = Path(tmp) / "faults.json"
            path.write_text(json.dumps(faults))
            extra = ["--faults", str(path)]
        out = Path(tmp) / "out"
        proc = subprocess.run(
            [
                *(sys.executable, "-m", "deploy.cli", "run", "--quiet", "--out", str(out)),
                *("--seed", str(SEED), "--duration", str(DURATION_S), *args, *extra),
            ],
            capture_output=True,
            text=True,
            timeout=1800,
        )
        if keep is not None and out.exists():
            dest = KEPT / keep
            shutil.rmtree(dest, ignore_errors=True)
            shutil.copytree(out, dest, ignore=shutil.ignore_patterns("*.rrd"))
        if proc.returncode != 0:
            return {"error": proc.stderr.strip()[-300:]}
        summary: dict[str, Any] = json.loads((out / "summary.json").read_text())
        return summary


def _coverage(s: dict[str, Any]) -> float:
    return float(s.get("coverage", {}).get("final") or 0.0)


def _pair_errors(s: dict[str, Any], agent: int | None = None) -> list[float]:
    pairs = s.get("icp", {}).get("pairs", [])
    return [float(p["trans_err_m"]) for p in pairs if agent is None or agent in (p["i"], p["j"])]


def _loss(result: dict[str, float]) -> None:
    clean = _mission([])
    lossy = _mission(["--loss", "0.3"])
    c0, c1 = _coverage(clean), _coverage(lossy)
    errs = _pair_errors(lossy)
    result["loss0_coverage"] = c0
    result["loss30_coverage"] = c1
    result["loss30_coverage_ratio"] = round(c1 / c0, 4) if c0 > 0 else 0.0
    result["loss30_icp_pairs"] = float(len(errs))
    result["loss30_icp_max_m"] = max(errs) if errs else float("nan")
    result["loss30_icp_median_m"] = float(np.median(errs)) if errs else float("nan")


def _kill(result: dict[str, float]) -> None:
    s = _mission(
        [],
        {
            "faults": [
                {"kind": "kill", "agent": 1, "at_s": 60},
                {"kind": "freeze", "agent": 2, "at_s": 30, "for_s": 5},
                {"kind": "burst", "p_enter": 0.05, "p_exit": 0.2},
            ]
        },
        keep="kill",
    )
    result["kill_coverage_180s"] = _coverage(s)
    proc = {r["kind"]: r for r in s.get("faults", {}).get("process", [])}
    for kind in ("kill", "freeze"):
        lat = proc.get(kind, {}).get("detection_latency_s")
        result[f"{kind}_detection_latency_s"] = float(lat) if lat is not None else float("nan")
    lat = proc.get("freeze", {}).get("readmission_latency_s")
    result["freeze_readmission_latency_s"] = float(lat) if lat is not None else float("nan")


def _restart(result: dict[str, float]) -> None:
    s = _mission(
        [],
        {
            "faults": [
                {"kind": "kill", "agent": 1, "at_s": 40},
                {"kind": "restart", "agent": 1, "at_s": 60},
                {"kind": "partition", "groups": [[0, 1], [2]], "start_s": 90, "end_s": 110},
            ]
        },
        keep="restart",
    )
    per = s.get("per_agent", [{}, {}, {}])
    result["restart_alive_at_end"] = float(bool(per[1].get("alive_at_end")))
    errs = _pair_errors(s, agent=1)
    result["restart_icp_pairs"] = float(len(errs))
    result["restart_icp_max_m"] = max(errs) if errs else float("nan")
    re_al = s.get("faults", {}).get("observed", {}).get("realignments", [])
    result["restart_realignments"] = float(len(re_al))
    first = min((r["after_restart_s"] for r in re_al), default=None)
    result["restart_realign_after_s"] = float(first) if first is not None else float("nan")
    result["restart_coverage"] = _coverage(s)


def _garbage(rng: np.random.Generator, k: int) -> bytes:
    if k % 4 == 0:
        return b"\xff" * ((1 << 17) + 100)  # oversize
    return b"\xff" + rng.bytes(int(rng.integers(0, 300)))


def _flood(result: dict[str, float], total: int = 10_000) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out"
        # plain TCP: the garbage stands for a member of the swarm's (TLS keeps strangers out)
        cmd = [sys.executable, "-m", "deploy.cli", "run", "--duration", "60", "--speed", "2"]
        cmd.append("--insecure")
        with subprocess.Popen(
            [*cmd, "--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
        ) as proc:
            try:
                loc, run = _wait_started(proc)
                marker = f"--run {run}"
                before = pids_with(marker)
                topics = [keys.truth(run), keys.progress(run), keys.monitor_done(run)]
                for i in range(3):
                    topics += [keys.sensor(run, i), keys.setpoint(run, i), keys.telemetry(run, i)]
                rng = np.random.default_rng(1)
                counted = 0
                t0 = time.monotonic()
                # the session stays open until the mission ends: one closed at once may drop
                # what it has not sent yet, and every message is counted
                with open_client(loc) as session:
                    block = zenoh.CongestionControl.BLOCK
                    pubs = [session.declare_publisher(t, congestion_control=block) for t in topics]
                    for k in range(total):
                        j = k % len(pubs)
                        pubs[j].put(_garbage(rng, k // len(pubs)))
                        counted += 0 if topics[j].endswith("/progress") else 1
                    result["flood_messages"] = float(total)
                    result["flood_seconds"] = round(time.monotonic() - t0, 3)
                    deaths = len(set(before) - set(pids_with(marker)))
                    code = proc.wait(timeout=300)
            finally:
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()
        s = (
            json.loads((out / "summary.json").read_text())
            if (out / "summary.json").exists()
            else {}
        )
    dead_agents = sum(1 for a in s.get("per_agent", []) if not a.get("alive_at_end"))
    result["flood_process_deaths"] = float(deaths + dead_agents + (code != 0))
    result["flood_rejected"] = float(s.get("rejected_messages", 0))
    result["flood_rejected_expected"] = float(counted)


def _wait_started(proc: subprocess.Popen[bytes]) -> tuple[str, str]:
    assert proc.stderr is not None
    seen = b""
    deadline = time.monotonic() + 60
    while b"mission started" not in seen and time.monotonic() < deadline:
        r, _, _ = select.select([proc.stderr], [], [], 1.0)
        if r:
            seen += os.read(proc.stderr.fileno(), 4096)
    m = re.search(rb"router (tcp/127\.0\.0\.1:\d+)", seen)
    if m is None:
        raise RuntimeError(f"the mission did not start: {seen[-300:]!r}")
    prefix = f"--run r{proc.pid}"
    for pid in pids_with(prefix):
        args = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        return m.group(1).decode(), args[args.index(b"--run") + 1].decode()
    raise RuntimeError("no child with a run id")


def run() -> dict[str, float]:
    result: dict[str, float] = {}
    _loss(result)
    _kill(result)
    _restart(result)
    _flood(result)
    return result


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
