"""A swarm across machines: the world and the agents on two hosts joined by a network.

Two network namespaces made by the test stand for two hosts, joined by a veth pair
(10.77.0.1 ↔ 10.77.0.2); no traffic leaves them. Host A runs the router, the world and the
monitor; host B runs the agents, which connect to the router on host A. The mission must
behave exactly as on one host (same seed, same summary). Needs root; skipped otherwise.
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.conftest import child_env, nanoswarm_cmd

NS_A, NS_B = f"nsw_a{os.getpid()}", f"nsw_b{os.getpid()}"
VETH_A, VETH_B = f"vwa{os.getpid() % 10000}", f"vwb{os.getpid() % 10000}"
IP_A, IP_B = "10.77.0.1", "10.77.0.2"

pytestmark = pytest.mark.skipif(
    os.geteuid() != 0 or shutil.which("ip") is None, reason="needs root and iproute2"
)


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, timeout=10)


@pytest.fixture
def two_hosts() -> Iterator[None]:
    try:
        _ip("netns", "add", NS_A)
        _ip("netns", "add", NS_B)
        _ip("link", "add", VETH_A, "type", "veth", "peer", "name", VETH_B)
        _ip("link", "set", VETH_A, "netns", NS_A)
        _ip("link", "set", VETH_B, "netns", NS_B)
        for ns, dev, ip in ((NS_A, VETH_A, IP_A), (NS_B, VETH_B, IP_B)):
            _ip("-n", ns, "addr", "add", f"{ip}/24", "dev", dev)
            _ip("-n", ns, "link", "set", dev, "up")
            _ip("-n", ns, "link", "set", "lo", "up")
    except subprocess.CalledProcessError as exc:
        pytest.skip(f"cannot create network namespaces: {exc.stderr!r}")
    try:
        yield
    finally:
        for ns in (NS_A, NS_B):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=10)


def _start(ns: str, *args: str, stdout: int = subprocess.DEVNULL) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        ["ip", "netns", "exec", ns, sys.executable, "-m", *args],
        stdout=stdout,
        stderr=subprocess.DEVNULL,
        env=child_env(),
        start_new_session=True,
    )


def _wait_ready(proc: subprocess.Popen[bytes], timeout: float = 20.0) -> None:
    assert proc.stdout is not None
    deadline, seen = time.monotonic() + timeout, b""
    while b"READY" not in seen and time.monotonic() < deadline:
        r, _, _ = select.select([proc.stdout], [], [], 0.5)
        if r:
            seen += os.read(proc.stdout.fileno(), 1024)
    assert b"READY" in seen, "router did not come up"


def _strip(summary: dict[str, object]) -> dict[str, object]:
    timing = ("wall_seconds", "realtime_factor", "wall_phases")
    return {k: v for k, v in summary.items() if k not in timing}


def test_that_a_mission_split_over_two_hosts_behaves_as_on_one(
    two_hosts: None, tmp_path: Path
) -> None:
    seed, duration, agents = "3", "12", 2
    procs: list[subprocess.Popen[bytes]] = []
    loc = f"tcp/{IP_A}:17447"
    run = "multihost"
    try:
        router = _start(NS_A, "deploy.router", "--listen", loc, stdout=subprocess.PIPE)
        procs.append(router)
        _wait_ready(router)
        common = ["--connect", loc, "--run", run]
        procs.append(
            _start(
                NS_A,
                "deploy.monitor",
                *common,
                "--agents",
                str(agents),
                "--seed",
                seed,
                "--out",
                str(tmp_path / "split"),
            )
        )
        procs += [
            _start(NS_B, "agent.process", *common, "--id", str(i), "--seed", seed)
            for i in range(agents)
        ]
        world = _start(
            NS_A,
            "world.process",
            *common,
            "--agents",
            str(agents),
            "--seed",
            seed,
            "--duration",
            duration,
        )
        procs.append(world)
        assert world.wait(timeout=120) == 0
        assert procs[1].wait(timeout=60) == 0  # the monitor writes the summary and exits
    finally:
        for p in procs:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=10)
            if p.stdout is not None:
                p.stdout.close()
    split = json.loads((tmp_path / "split" / "summary.json").read_text())
    single = subprocess.run(
        [
            *nanoswarm_cmd(),
            "run",
            "--quiet",
            "--agents",
            str(agents),
            "--seed",
            seed,
            "--duration",
            duration,
            "--out",
            str(tmp_path / "single"),
        ],
        capture_output=True,
        text=True,
        timeout=180,
        env=child_env(),
    )
    assert single.returncode == 0, single.stderr
    one = json.loads((tmp_path / "single" / "summary.json").read_text())
    assert split["sim_seconds"] == pytest.approx(float(duration))
    assert all(a["alive_at_end"] for a in split["per_agent"])
    assert _strip(split) == _strip(one)
