"""Attacks on a swarm from outside it, and from a process holding one agent's certificate.

Outsiders (plain TCP, TLS without a certificate, a certificate of another authority) are
turned away by the transport; agent 0's certificate cannot read ``nanoswarm/**``, forge the
truth, the monitor's word, another agent's setpoints, sensor frames, telemetry or liveliness
token (Zenoh's access control drops them); what it may send on its own keys with agent 1's id
in it is counted by the receiver. A mission attacked so ends as the same seed's unattacked
one, but for those counts. Everything stays on loopback.
"""

from __future__ import annotations

import contextlib
import json
import re
import stat
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

import pytest
import zenoh
from cryptography import x509

from deploy.certs import make_certs
from protocol import keys
from protocol.access import agent_name, role_names
from protocol.messages import SensorFrame, Setpoint
from protocol.zconfig import Tls, endpoint, free_port, open_client, open_router
from tests import attacker
from tests.conftest import child_env, nanoswarm_cmd, processes_with, run_cli
from world.inbox import Inbox


@pytest.fixture(scope="module")
def certs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A swarm's certificates for two agents, and another authority's."""
    base = tmp_path_factory.mktemp("certs")
    make_certs(base / "swarm", role_names(2))
    make_certs(base / "foreign", role_names(2))
    return base / "swarm", base / "foreign"


class _Sample:
    """What a subscriber callback reads of a Zenoh sample."""

    def __init__(self, key: str, data: bytes) -> None:
        self.key_expr = key
        self.payload = zenoh.ZBytes(data)


def _cli(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str]:
    """``nanoswarm ARGS`` in this process: its exit status and what it wrote to stderr."""
    from deploy.cli import main

    try:
        code = main(list(args))
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 2
    return code, capsys.readouterr().err


def test_that_nanoswarm_certs_writes_one_private_key_per_role_and_no_authority_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "c"
    args = ("certs", "--out", str(out), "--agents", "2", "--hosts", "10.0.0.7", "host-b")
    code, err = _cli(capsys, *args)
    assert code == 0, err
    assert stat.S_IMODE(out.stat().st_mode) == 0o700
    names = role_names(2)
    assert sorted(p.name for p in out.iterdir()) == sorted(
        ["ca.pem", *(f"{n}.pem" for n in names), *(f"{n}.key" for n in names)]
    )
    for n in names:
        assert stat.S_IMODE((out / f"{n}.key").stat().st_mode) == 0o600
    cert = x509.load_pem_x509_certificate((out / "agent-1.pem").read_bytes())
    cn = cert.subject.get_attributes_for_oid(x509.NameOID.COMMON_NAME)[0].value
    assert cn == "agent-1"
    alt = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert {str(a) for a in alt.get_values_for_type(x509.IPAddress)} >= {"127.0.0.1", "10.0.0.7"}
    assert "host-b" in alt.get_values_for_type(x509.DNSName)
    for bad in (args, ("certs", "--out", str(tmp_path / "d"), "--agents", "1", "--hosts", "a/b")):
        code, err = _cli(capsys, *bad)
        assert code == 2 and err.count("\n") == 1, err


def test_that_a_router_off_loopback_needs_tls_or_insecure(
    certs: tuple[Path, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    # each is refused before it listens
    for args in (
        ["--listen", "tcp/10.77.0.1:7447"],
        ["--listen", "tcp/0.0.0.0:7447"],
        ["--listen", "tls/127.0.0.1:7447", "--tls", str(certs[0])],  # no --agents
        ["--listen", "tcp/127.0.0.1:7447", "--tls", str(certs[0]), "--agents", "2"],
        ["--listen", "tls/127.0.0.1:7447", "--tls", str(certs[0] / "none"), "--agents", "2"],
        ["--listen", "tls/127.0.0.1:7447"],  # TLS without certificates
    ):
        code, err = _cli(capsys, "router", *args)
        assert code == 2, (args, err)
        assert err.count("\n") == 1 and "Traceback" not in err, err
    agent = ["agent", "--connect", "tls/127.0.0.1:7447", "--run", "r", "--id", "3"]
    for args in (agent, [*agent, "--tls", str(certs[0])]):  # a swarm of two has no agent 3
        code, err = _cli(capsys, *args)
        assert code == 2 and err.count("\n") == 1, err


def test_that_only_the_swarm_authority_certificates_can_link(certs: tuple[Path, Path]) -> None:
    swarm, foreign = certs
    loc = endpoint(free_port(), tls=True)
    with open_router(loc, Tls.of(swarm, "router", range(2))):
        assert attacker.outsiders(loc, swarm, foreign) == {
            "no_tls": True,
            "no_certificate": True,
            "other_ca": True,
        }
        with open_client(loc, tls=Tls.of(swarm, agent_name(1), [1])) as s:  # the control
            assert s.info.routers_zid()


def test_that_an_agent_certificate_says_only_what_its_agent_may(
    certs: tuple[Path, Path],
) -> None:
    swarm, _ = certs
    run, loc = "acl", endpoint(free_port(), tls=True)
    got: dict[str, list[str]] = {"world": [], "monitor": [], "agent1": [], "tokens": []}
    inbox = Inbox()

    def into(name: str) -> Any:
        return lambda s: got[name].append(str(s.key_expr))

    def on_setpoint(sample: zenoh.Sample) -> None:
        got["world"].append(str(sample.key_expr))
        inbox.on_setpoint(sample)

    with (
        open_router(loc, Tls.of(swarm, "router", range(2))),
        open_client(loc, tls=Tls.of(swarm, "world", range(2))) as world,
        open_client(loc, tls=Tls.of(swarm, "monitor", range(2))) as monitor,
        open_client(loc, tls=Tls.of(swarm, agent_name(1), [1])) as agent1,
        open_client(loc, tls=Tls.of(swarm, agent_name(0), [0])) as mallory,
    ):
        subs = [
            world.declare_subscriber(keys.setpoints_all(run), on_setpoint),
            world.declare_subscriber(keys.monitor_done(run), into("world")),
            world.liveliness().declare_subscriber(keys.alive_all(run), into("tokens")),
            monitor.declare_subscriber(keys.truth(run), into("monitor")),
            monitor.declare_subscriber(keys.telemetry_all(run), into("monitor")),
            agent1.declare_subscriber(keys.sensor(run, 1), into("agent1")),
        ]
        stop = threading.Event()

        def frames() -> None:  # the world's frames to agent 0, which mallory may read
            pub = world.declare_publisher(keys.sensor(run, 0))
            tick = 0
            while not stop.wait(0.05):
                pub.put(SensorFrame(tick, 0.1 * tick, 0, (1,) * 6, (0.0, 0.0, 0.0)).encode())
                tick += 1

        feeder = threading.Thread(target=frames)
        feeder.start()
        try:
            truth_pub = mallory.declare_publisher(keys.truth(run))
            deadline = time.monotonic() + 5.0
            while not truth_pub.matching_status.matching and time.monotonic() < deadline:
                time.sleep(0.05)  # it knows the monitor subscribes: what it puts goes out
            assert truth_pub.matching_status.matching
            seen_run, sniffed = attacker.learn_run(mallory, 0, timeout_s=5.0)
            counted = attacker.forge(mallory, seen_run, 0, 1)
            sp = Setpoint(0, 0, 0.1, 0.0, 0.0).encode()
            mallory.put(keys.setpoint(run, 0), sp)  # agent 0's own setpoint: allowed
            time.sleep(1.0)
        finally:
            stop.set()
            feeder.join()
            for s in subs:
                s.undeclare()
    assert seen_run == run and not sniffed, sniffed
    own_sp = keys.setpoint(run, 0)
    assert got["world"] == [own_sp] * (counted["setpoint"] + 1)  # not one on agent 1's key
    assert inbox.rejected == counted["setpoint"]  # agent 1's id on agent 0's key
    assert got["monitor"] == [keys.telemetry(run, 0)] * counted["telemetry"]  # no truth
    assert got["agent1"] == [] and got["tokens"] == []


def test_that_a_peer_linking_to_an_agent_is_sent_nothing_it_may_not_subscribe_to(
    certs: tuple[Path, Path],
) -> None:
    # agent 0 (a peer) puts its setpoints without pause; a peer holding agent 0's
    # certificate links to it again and again and listens on ``nanoswarm/**``. Agent 0 sends
    # a peer that has just linked samples before it knows the peer's declarations, so
    # without egress rules a few of them reach it (7 of 30 links when that was measured)
    swarm, _ = certs
    run, loc = "egress", endpoint(free_port(), tls=True)
    sniffed: list[str] = []
    with (
        open_router(loc, Tls.of(swarm, "router", range(2))),
        open_client(loc, "tls/127.0.0.1:0", Tls.of(swarm, "world", range(2))) as world,
        open_client(loc, "tls/127.0.0.1:0", Tls.of(swarm, agent_name(0), [0])) as agent0,
    ):
        sub = world.declare_subscriber(keys.setpoint(run, 0), lambda s: None)
        stop = threading.Event()

        def pump() -> None:
            pub = agent0.declare_publisher(keys.setpoint(run, 0))
            while not stop.wait(0.002):
                pub.put(Setpoint(0, 0, 0.0, 0.0, 0.0).encode())

        pumping = threading.Thread(target=pump)
        pumping.start()
        try:
            for _ in range(20):
                tls = Tls.of(swarm, agent_name(0), [0])
                with open_client(loc, "tls/127.0.0.1:0", tls) as mallory:
                    sniff = mallory.declare_subscriber(
                        f"{keys.ROOT}/**", lambda s: sniffed.append(str(s.key_expr))
                    )
                    time.sleep(0.3)  # listening: how long it listens is the test
                    sniff.undeclare()
        finally:
            stop.set()
            pumping.join()
            sub.undeclare()
    assert sniffed == [], sorted(set(sniffed))


def test_that_a_setpoint_or_telemetry_under_another_uavs_key_is_counted() -> None:
    from deploy.bridge_commander import Limits, on_setpoint
    from deploy.bridge_link import Link
    from deploy.monitor import Monitor
    from protocol.messages import MessageError, Telemetry

    inbox = Inbox()
    inbox.on_setpoint(_Sample(keys.setpoint("r", 2), Setpoint(1, 0, 1.0, 0.0, 0.0).encode()))
    inbox.on_setpoint(_Sample(keys.setpoint("r", 0), Setpoint(1, 0, 0.1, 0.0, 0.0).encode()))
    assert inbox.rejected == 1
    item = inbox.get(0.1)
    assert isinstance(item, Setpoint) and item.uav == 0 and inbox.get(0.0) is None

    tel = Telemetry(3, 1, (0.0, 0.0, 0.0)).encode()
    with pytest.raises(MessageError):
        Monitor._message(None, "tel", (2, tel), 0.0)  # type: ignore[arg-type]

    link = Link(uav=2, index=0, uri="udp://127.0.0.1:1", height_m=0.4)
    forged = _Sample(keys.setpoint("r", 2), Setpoint(1, 0, 1.0, 0.0, 0.0).encode())
    on_setpoint(link, Limits(0.5, 90.0), forged)  # type: ignore[arg-type]
    assert link.counters["setpoints_rejected"] == 1 and link.setpoint is None


def test_that_a_mission_under_attack_ends_as_the_unattacked_one(
    certs: tuple[Path, Path], tmp_path: Path
) -> None:
    swarm, foreign = certs
    # long enough in lockstep (about 2 s of wall time) for the attacker to forge while it flies
    mission = ["--agents", "2", "--seed", "4", "--duration", "120"]
    out = tmp_path / "attacked"
    cmd = [*nanoswarm_cmd(), "run", "--quiet", *mission, "--certs", str(swarm), "--out", str(out)]
    with subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=child_env()
    ) as proc:
        try:
            assert proc.stderr is not None
            result = attacker.attack(_router_of(proc.pid), swarm, foreign, peer=True)
            rest = proc.stderr.read()
            code = proc.wait(timeout=180)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert code == 0, rest
    assert all(result["refused"].values()), result
    assert result["sniffed"] == 0, result
    ref = run_cli([*mission, "--out", str(tmp_path / "ref")])
    assert ref.returncode == 0, ref.stderr
    attacker.assert_same_but_counted(out, tmp_path / "ref", result["counted"])


def _router_of(launcher: int, timeout_s: float = 30.0) -> str:
    """The locator the router of the run that ``launcher`` started listens on."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for pid, cmd in processes_with("deploy.router").items():
            m = re.search(r"--listen (tls/127\.0\.0\.1:\d+)", cmd)
            with contextlib.suppress(OSError):
                parent = int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
                if m and parent == launcher:
                    return m.group(1)
        time.sleep(0.05)
    raise AssertionError("the run's router did not start")


def test_that_a_tls_config_takes_tls_links_only_and_denies_by_default(
    certs: tuple[Path, Path],
) -> None:
    from protocol.zconfig import TlsError, is_loopback, make_config

    tls = Tls.of(certs[0], "world", range(2))
    cfg = make_config("peer", connect=["tls/127.0.0.1:7447"], listen=["tls/127.0.0.1:0"], tls=tls)
    assert cfg.get_json("scouting/multicast/enabled") == "false"
    assert json.loads(cfg.get_json("transport/link/protocols")) == ["tls"]
    section = json.loads(cfg.get_json("transport/link/tls"))
    assert section["enable_mtls"] is True and section["verify_name_on_connect"] is True
    acl = json.loads(cfg.get_json("access_control"))
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    with pytest.raises(TlsError):
        make_config("client", connect=["tcp/127.0.0.1:7447"], tls=tls)
    with pytest.raises(TlsError):
        Tls.of(certs[0], agent_name(2), [2])  # a swarm of two has no agent 2
    assert is_loopback("tls/127.0.0.1:7447") and is_loopback("tcp/[::1]:7447")
    assert is_loopback("tcp/localhost:7447")
    assert not is_loopback("tcp/10.0.0.1:7447") and not is_loopback("tcp/0.0.0.0:7447")
    assert not is_loopback("tcp/[::]:7447") and not is_loopback("tcp/host-b:7447")
