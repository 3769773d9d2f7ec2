"""A swarm across machines: the world and the agents on two hosts joined by a network.

Two network namespaces made by the test stand for two hosts, joined by a veth pair
(10.77.0.1 ↔ 10.77.0.2); no traffic leaves them. Host A runs the router, the world and the
monitor; host B runs the agents, which connect to the router on host A with certificates from
``nanoswarm certs``, and an attacker (`tests.attacker`). The router refuses host A's address
without TLS; the mission must behave exactly as on one host (same seed, same summary, but
for the attacker's forgeries that the receivers counted). Needs root; skipped otherwise.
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

from tests.attacker import assert_same_but_counted
from tests.conftest import child_env, nanoswarm_cmd, read_until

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
            seen += os.read(proc.stdout.fileno(), 1)  # never read past the line
    assert b"READY" in seen, f"{proc.args} did not come up"


def _refused_off_loopback() -> None:
    """Without TLS host A's router does not start; with --insecure it warns."""
    plain = ["ip", "netns", "exec", NS_A, sys.executable, "-m", "deploy.router"]
    plain += ["--listen", f"tcp/{IP_A}:17448", "--max-seconds", "0"]
    r = subprocess.run(plain, capture_output=True, text=True, timeout=60, env=child_env())
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "--tls" in r.stderr, r.stderr
    r = subprocess.run(
        [*plain, "--insecure"], capture_output=True, text=True, timeout=60, env=child_env()
    )
    assert r.returncode == 0 and "warning" in r.stderr and "READY router" in r.stdout, r.stderr


def test_that_a_mission_split_over_two_hosts_behaves_as_on_one_and_keeps_strangers_out(
    two_hosts: None, tmp_path: Path
) -> None:
    # long enough in lockstep (about 2 s of wall time) for the attacker to forge while it flies
    seed, duration, agents = "3", "120", 2
    procs: list[subprocess.Popen[bytes]] = []
    certs, foreign = tmp_path / "certs", tmp_path / "foreign"
    make = [*nanoswarm_cmd(), "certs", "--agents", str(agents), "--hosts", IP_A, IP_B]
    for folder in (certs, foreign):
        subprocess.run([*make, "--out", str(folder)], check=True, timeout=60, env=child_env())
    _refused_off_loopback()
    loc = f"tls/{IP_A}:17447"
    run = "multihost"
    try:
        tls = ["--tls", str(certs)]
        router = _start(
            NS_A,
            "deploy.router",
            "--listen",
            loc,
            *tls,
            "--agents",
            str(agents),
            stdout=subprocess.PIPE,
        )
        procs.append(router)
        _wait_ready(router)
        common = ["--connect", loc, "--run", run, *tls]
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
        mallory = _start(
            NS_B,
            "tests.attacker",
            *("--connect", loc, "--certs", str(certs), "--foreign", str(foreign)),
            stdout=subprocess.PIPE,
        )
        procs.append(mallory)
        _wait_ready(mallory, 30.0)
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
        assert mallory.stdout is not None
        said = read_until(mallory.stdout, b"}\n", 60.0).strip().split(b"\n")[-1]
        assert said.startswith(b"{"), f"the attacker ended without its result: {said!r}"
        attack = json.loads(said)
        assert "error" not in attack, attack["error"]
        assert mallory.wait(timeout=30) == 0
    finally:
        for p in procs:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=10)
            if p.stdout is not None:
                p.stdout.close()
    assert all(attack["refused"].values()) and attack["sniffed"] == 0, attack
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
    assert split["sim_seconds"] == pytest.approx(float(duration))
    assert all(a["alive_at_end"] for a in split["per_agent"])
    # a monitor started by hand knows the run's options only when given --options; across
    # the namespaces a forgery may reach the router before the receivers' subscriptions do,
    # and is then dropped unseen (tests/test_attacks.py checks the exact counts on one host)
    assert_same_but_counted(
        tmp_path / "split", tmp_path / "single", attack["counted"], ("options",), exact=False
    )
