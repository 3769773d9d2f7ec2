"""The compiled kernels against the pure-numpy agent they replaced, side by side (``make bench``).

The tree under test and the last pure-numpy commit (``BASELINE``, checked out into a
temporary ``git worktree add --detach`` and removed after) are measured in turn, A B, B A,
... (as `bench.ab` does: this machine's speed drifts within minutes), each in a subprocess
with ``PYTHONPATH`` set to its tree:

- the agent tick: each onboard's ``tick`` timed on its own CPU (``time.process_time``, as
  `bench.parallel` times the agents in one process), in the lockstep loop of
  `deploy.local`, for the paper mission (two_rooms, 3 agents, 180 s) and for 64 UAVs as
  `bench.scale` flies them (warehouse, 30 s, 100 × 100 maps, known starts): median and
  95th percentile [ms], and of every tick's agents together, the mean and the 95th
  percentile over the ticks [ms] (at ``--speed 1`` the world waits for a tick's agents no
  longer than the tick: its peaks count, not only its mean);
- scan matching: candidate poses scored per CPU second of matching over the ``exp2.dat``
  log (`deploy.slam_log`);
- the CLI: real-time factors of the paper mission and of 64 UAVs on warehouse in lockstep
  (start-up and shut-down included, and of the flying phase alone), the largest
  missed-setpoint count of any agent of 64 at ``--speed 1`` (where the world paces the ticks,
  so the factor is at most 1), and the agents' largest resident memory sampled from /proc
  while they fly.

Run alone: ``python -m bench.kernels_ab [--pairs N]``. Without git or the commit, only this
tree is measured (the result says why).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
BASELINE = "d090f90"  # the last commit whose agent is pure numpy
PAIRS = 3  # A B pairs of each: one pair's ratios vary by up to 1.6x here; about 12 min
RUN_TIMEOUT_S = 1800.0
PAPER = ("two_rooms", 3, 180.0, None, False)
SCALE = ("warehouse", 64, 30.0, 100, True)


# --- the measurements, run in a subprocess with PYTHONPATH set to one tree -----------------


def tick_times(
    world_name: str, n: int, duration_s: float, map_size: int | None, known: bool
) -> dict[str, float]:
    """Every agent tick of one in-process lockstep mission, timed on its own CPU."""
    import inspect

    import numpy as np

    from agent.onboard import AgentParams, Onboard
    from deploy import local
    from world.worldfile import load_world

    world = load_world(world_name)
    layout = tuple((float(x), float(y), float(t)) for x, y, t in world.starts[:n])
    params = AgentParams(map_size=map_size or 100, layout=layout if known else None)
    agents = [Onboard(i, 0, params) for i in range(n)]
    spent: list[float] = []
    swarm: list[float] = []  # every tick's agents together

    def answer(frames: list[Any]) -> list[Any]:
        out = []
        first = len(spent)
        for agent, frame in zip(agents, frames, strict=True):
            t = time.process_time()
            out.append(agent.tick(frame))
            spent.append(time.process_time() - t)
        swarm.append(sum(spent[first:]))
        return out

    if "mission" in inspect.signature(local.fly_lockstep).parameters:
        from deploy.scoring import Mission

        mission = Mission(world, n, 0, options=local.local_options(duration_s, None, params))
        local.fly_lockstep(mission, duration_s, answer)
    else:  # the baseline's signature
        local.fly_lockstep(world, n, 0, duration_s, answer)  # type: ignore[call-arg]
    ms, per_tick = np.asarray(spent) * 1e3, np.asarray(swarm) * 1e3
    return {
        "median_ms": float(np.median(ms)),
        "p95_ms": float(np.percentile(ms, 95)),
        "swarm_mean_ms": float(np.mean(per_tick)),
        "swarm_p95_ms": float(np.percentile(per_tick, 95)),
    }


def match_rate() -> dict[str, float]:
    """Candidate poses scored per CPU second of scan matching over exp2.dat."""
    from unittest import mock

    import deploy.slam_log as sl

    exp2 = ROOT / "tests" / "data" / "exp2.dat"
    t, odo, r = sl.read_log(exp2)
    spent, calls = [0.0], [0]
    inner = sl.match_scan

    def timed(*args: Any, **kwargs: Any) -> Any:
        t0 = time.process_time()
        out = inner(*args, **kwargs)
        spent[0] += time.process_time() - t0
        calls[0] += 1
        return out

    cfg = getattr(sl, "MATCH", None)
    n_steps = cfg.n_steps if cfg is not None else sl.N_STEPS  # type: ignore[attr-defined]
    batch = cfg.batch if cfg is not None else sl.BATCH  # type: ignore[attr-defined]
    with mock.patch.object(sl, "match_scan", timed):
        sl.slam_log(t, odo, r)
    per_match = 1 + -(-(n_steps - 1) // batch) * batch
    return {"poses_per_s": calls[0] * per_match / spent[0]}


def _worker(argv: list[str]) -> None:
    kind = argv[0]
    if kind == "tick":
        world, n, dur, size, known = json.loads(argv[1])
        print(json.dumps(tick_times(world, n, dur, size, known)))
    else:
        print(json.dumps(match_rate()))


# --- the driver ----------------------------------------------------------------------------


def _in_tree(tree: Path, args: list[str]) -> dict[str, float]:
    env = dict(os.environ, PYTHONPATH=str(tree))
    proc = subprocess.run(
        [sys.executable, str(Path(__file__).resolve()), "--worker", *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=RUN_TIMEOUT_S,
        check=False,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"bench.kernels_ab: {tree}: {proc.stderr.strip()[-400:]}")
    out: dict[str, float] = json.loads(proc.stdout.strip().splitlines()[-1])
    return out


def _agent_rss(marker: str, stop: threading.Event, out: list[float]) -> None:
    from bench.procs import comm, pids_with, rss_mb
    from deploy.forkserver import SERVER_NAME

    while not stop.wait(1.0):
        for pid in pids_with(marker, "agent.process"):
            if comm(pid) == SERVER_NAME:  # the fork server shares the agents' command line
                continue
            mb = rss_mb(pid)
            if mb is not None:
                out.append(mb)


def cli_run(tree: Path, run_args: list[str]) -> dict[str, float]:
    """One ``nanoswarm run`` from ``tree``: its real-time factor (start-up included, from
    the summary), the largest missed-setpoint count and the agents' largest RSS [MB]."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    with tempfile.TemporaryDirectory(prefix="nanoswarm-kab-") as tmp:
        proc = subprocess.Popen(
            [sys.executable, "-m", "deploy.cli", "run", "--quiet", *run_args, "--out", tmp],
            env=env,
            # `-m` puts the working folder first on the path, before PYTHONPATH: run in the
            # tree, or a run started in another tree would import that one's code
            cwd=tree,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        rss: list[float] = []
        stop = threading.Event()
        sampler = threading.Thread(target=_agent_rss, args=(f"--run r{proc.pid}", stop, rss))
        sampler.start()
        try:
            code = proc.wait(timeout=RUN_TIMEOUT_S)
        finally:
            stop.set()
            sampler.join()
        if code != 0:
            raise RuntimeError(f"bench.kernels_ab: {tree}: nanoswarm run exited {code}")
        s = json.loads((Path(tmp) / "summary.json").read_text())
    missed = [int(a.get("missed_setpoints") or 0) for a in s.get("per_agent") or []]
    flying_s = float((s.get("wall_phases") or {}).get("mission_s") or "nan")
    return {
        "realtime_factor": float(s["realtime_factor"]),
        "flying_realtime_factor": float(s["sim_seconds"]) / flying_s,
        "missed_setpoints_max": float(max(missed, default=0)),
        "agent_rss_mb_max": max(rss) if rss else float("nan"),
    }


PAPER_CLI = ["--world", "two_rooms", "--agents", "3", "--duration", "180", "--seed", "0"]
SCALE_LOCKSTEP = ["--world", "warehouse", "--agents", "64", "--duration", "30"]
SCALE_LOCKSTEP += ["--map-size", "100", "--known-starts"]
#: at ``--speed 1`` the world paces the ticks: the factor is 1 at best, the missed setpoints
#: are the figure
SCALE_CLI = [*SCALE_LOCKSTEP, "--speed", "1"]

#: each measurement: a name and how it runs in a tree
MEASURES: list[tuple[str, Callable[[Path], dict[str, float]]]] = [
    ("tick_paper", lambda t: _in_tree(t, ["tick", json.dumps(PAPER)])),
    ("tick_64", lambda t: _in_tree(t, ["tick", json.dumps(SCALE)])),
    ("match_exp2", lambda t: _in_tree(t, ["match"])),
    ("cli_paper", lambda t: cli_run(t, PAPER_CLI)),
    ("cli_64_lockstep", lambda t: cli_run(t, SCALE_LOCKSTEP)),
    ("cli_64", lambda t: cli_run(t, SCALE_CLI)),
]


def _baseline_tree(tmp: Path) -> tuple[Path | None, str]:
    git = shutil.which("git")
    if git is None:
        return None, "no git"
    dest = tmp / "baseline"
    proc = subprocess.run(
        [git, "-C", str(ROOT), "worktree", "add", "--detach", str(dest), BASELINE],
        capture_output=True,
        text=True,
        check=False,
    )
    if proc.returncode != 0:
        return None, f"no baseline commit {BASELINE}: {proc.stderr.strip()[-200:]}"
    return dest, ""


def measure(trees: dict[str, Path], pairs: int) -> dict[str, list[float]]:
    """Every measurement, ``pairs`` times per tree, the trees' order alternating."""
    out: dict[str, list[float]] = {}
    for name, fn in MEASURES:
        for k in range(pairs):
            order = list(trees) if k % 2 == 0 else list(reversed(trees))
            for tree in order:
                got = fn(trees[tree])
                for key, v in got.items():
                    out.setdefault(f"{tree}.{name}.{key}", []).append(v)
                print(name, tree, k, json.dumps(got), file=sys.stderr, flush=True)
    return out


def summarise(raw: dict[str, list[float]]) -> dict[str, Any]:
    """Medians per tree and figure, and the ratios ``baseline / kernels`` (above 1: the
    kernels are faster; for poses per second and real-time factors, ``kernels / baseline``)."""
    med = {k: round(statistics.median(v), 4) for k, v in raw.items()}
    out: dict[str, Any] = dict(med)
    for key, v in med.items():
        if not key.startswith("kernels."):
            continue
        rest = key.removeprefix("kernels.")
        base = med.get(f"baseline.{rest}")
        if base is None or not v or not base:
            continue
        higher_better = rest.endswith(("poses_per_s", "realtime_factor"))
        out[f"speedup.{rest}"] = round(v / base if higher_better else base / v, 3)
    return out


def run(pairs: int = PAIRS) -> dict[str, Any]:
    tmp = Path(tempfile.mkdtemp(prefix="nanoswarm-kernels-ab-"))
    base, why = _baseline_tree(tmp)
    try:
        trees = {"kernels": ROOT} if base is None else {"baseline": base, "kernels": ROOT}
        out = summarise(measure(trees, pairs))
        out["baseline_commit"] = BASELINE
        if base is None:
            out["baseline_note"] = f"baseline not measured: {why}"
        return out
    finally:
        if base is not None:
            subprocess.run(
                ["git", "-C", str(ROOT), "worktree", "remove", "--force", str(base)],
                capture_output=True,
                check=False,
            )
        shutil.rmtree(tmp, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--worker"]:
        _worker(argv[1:])
        return 0
    p = argparse.ArgumentParser(
        prog="python -m bench.kernels_ab", description=__doc__.split("\n")[0]
    )
    p.add_argument("--pairs", type=int, default=PAIRS)
    args = p.parse_args(argv)
    if args.pairs < 1:
        p.error("--pairs must be at least 1")
    print(json.dumps(run(args.pairs), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
