"""A hostile client of a swarm, for the attack tests: it tries to link without a certificate
of the swarm's authority and, holding agent 0's certificate, forges every kind of message
another process of the run would send (agent 1's above all).

``python -m tests.attacker --connect LOC --certs DIR --foreign DIR [--peer]`` runs it (in a
network namespace of the multi-host test): ``READY attacker`` once it listens, then what it
saw and sent as one JSON line.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import zenoh

from protocol import keys
from protocol.access import agent_name
from protocol.messages import RadioCounters, SensorFrame, Setpoint, Telemetry, Truth
from protocol.zconfig import Tls, make_config, open_client, wait_matching

#: how long an attempt to link may take [ms] (a refused one takes all of it)
CONNECT_MS = 1000
#: messages of each kind of forgery
FORGED = 40


def _outsider(connect: str, tls: Tls | None) -> zenoh.Config:
    cfg = make_config("client", connect=[connect], tls=tls)
    cfg.insert_json5("connect/timeout_ms", str(CONNECT_MS))
    return cfg


def refused(config: zenoh.Config) -> bool:
    """Whether Zenoh cannot open a session with ``config`` (the router turns it away)."""
    try:
        with zenoh.open(config):
            return False
    except zenoh.ZError:
        return True


def outsiders(connect: str, certs: Path, foreign: Path) -> dict[str, bool]:
    """Whether each outsider is turned away: plain TCP to the TLS port, TLS with the swarm's
    authority but no certificate, and a certificate of another authority."""
    plain = _outsider("tcp/" + connect.split("/", 1)[1], None)
    bare = _outsider(connect, Tls(certs, agent_name(0)))
    for field in ("connect_certificate", "connect_private_key"):
        bare.insert_json5(f"transport/link/tls/{field}", "null")
    other = _outsider(connect, Tls(foreign, agent_name(0), (0,)))
    return {"no_tls": refused(plain), "no_certificate": refused(bare), "other_ca": refused(other)}


def learn_run(
    session: zenoh.Session,
    own: int,
    timeout_s: float = 60.0,
    ready: Callable[[], None] = lambda: None,
) -> tuple[str, list[str]]:
    """The run's id and the keys of the samples that came in ``timeout_s`` to a subscriber
    on ``nanoswarm/**`` (none: denied); the id is read off agent ``own``'s frames, which its
    certificate may read."""
    others: list[str] = []
    mine: list[str] = []
    got = threading.Event()
    own_key = f"{keys.ROOT}/*/uav/{own}/sensor"

    def on_any(sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        if not key.endswith(f"/uav/{own}/sensor"):  # (this session's own get here too)
            others.append(key)

    def on_own(sample: zenoh.Sample) -> None:
        mine.append(str(sample.key_expr))
        got.set()

    sniff = session.declare_subscriber(f"{keys.ROOT}/**", on_any)
    sub = session.declare_subscriber(own_key, on_own)
    ready()
    try:
        if not got.wait(timeout_s):
            raise RuntimeError(f"no frame of agent {own} in {timeout_s} s")
        time.sleep(0.5)
        return mine[0].split("/")[1], others
    finally:
        sub.undeclare()
        sniff.undeclare()


def forge(session: zenoh.Session, run: str, own: int, victim: int) -> dict[str, int]:
    """Every forgery at once; return the messages sent on ``own``'s keys that carry the
    ``victim``'s id (a receiver counts those) by topic."""
    truth = Truth(
        tick=10,
        t_s=1.0,
        poses=((0.0, 0.0, 0.0),) * 2,
        est=((0.0, 0.0, 0.0),) * 2,
        alive=(True, True),
        wall_contacts=999,
        uav_contacts=0,
        radio=RadioCounters(),
        final=True,
    )
    # own keys, another UAV's id in the message: the receivers count them (first: they must
    # come while the world still steps)
    block = zenoh.CongestionControl.BLOCK
    sp_pub = session.declare_publisher(keys.setpoint(run, own), congestion_control=block)
    tel_pub = session.declare_publisher(keys.telemetry(run, own), congestion_control=block)
    if not wait_matching([sp_pub, tel_pub], 10.0):
        raise RuntimeError("the world or the monitor is not subscribed")
    tel = Telemetry(0, victim, (6.5, 6.5, 0.0))
    for t in range(FORGED):
        sp_pub.put(Setpoint(t, victim, 1.0, 1.0, 0.0).encode())
        tel_pub.put(Telemetry(t, victim, tel.pose).encode())
    # what another role's certificate would be needed for: the access control drops it
    blind = (0, 0, 0, 0, 0, 0)  # every wall touching the UAV
    tokens = [
        session.liveliness().declare_token(keys.alive(run, "agent", victim)),
        session.liveliness().declare_token(keys.alive(run, "world", 0)),
    ]
    for t in range(FORGED):
        session.put(keys.truth(run), truth.encode())
        session.put(keys.setpoint(run, victim), Setpoint(t, victim, 1.0, 1.0, 0.0).encode())
        frame = SensorFrame(t, 0.1 * t, victim, blind, (5.0, 5.0, 1.0))
        session.put(keys.sensor(run, victim), frame.encode())
        session.put(keys.telemetry(run, victim), tel.encode())
        session.put(keys.monitor_done(run), str(t).encode())
    time.sleep(0.5)
    for token in tokens:
        token.undeclare()
    return {"setpoint": FORGED, "telemetry": FORGED}


def attack(
    connect: str,
    certs: Path,
    foreign: Path,
    peer: bool,
    ready: Callable[[], None] = lambda: None,
) -> Any:
    """The outsiders, and meanwhile agent ``own``'s certificate against agent ``victim``
    (``peer``: as a Zenoh peer, linked to every peer of the run; ``ready`` once it listens):
    what was turned away, what the sniffer on ``nanoswarm/**`` saw, what the receivers must
    count."""
    own, victim = 0, 1
    result: dict[str, Any] = {}
    turned_away = threading.Thread(
        target=lambda: result.update(refused=outsiders(connect, certs, foreign))
    )
    turned_away.start()
    tls = Tls.of(certs, agent_name(own), [own])
    listen = "tls/127.0.0.1:0" if peer else None
    try:
        with open_client(connect, listen, tls) as s:
            run, sniffed = learn_run(s, own, ready=ready)
            result.update(run=run, sniffed=len(sniffed), sniffed_keys=sorted(set(sniffed)))
            result.update(counted=forge(s, run, own, victim))
    finally:
        turned_away.join()
    return result


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tests.attacker")
    p.add_argument("--connect", required=True)
    p.add_argument("--certs", type=Path, required=True)
    p.add_argument("--foreign", type=Path, required=True)
    p.add_argument("--peer", action="store_true")
    args = p.parse_args(argv)

    def ready() -> None:
        print("READY attacker", flush=True)

    try:
        result = attack(args.connect, args.certs, args.foreign, args.peer, ready)
    except Exception as exc:  # the test reads why on the line it waits for
        print(json.dumps({"error": f"{type(exc).__name__}: {exc}"}), flush=True)
        return 1
    print(json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())


def assert_same_but_counted(
    attacked: Path,
    reference: Path,
    counted: dict[str, int],
    also_drop: tuple[str, ...] = (),
    exact: bool = True,
) -> None:
    """The attacked run's summary is the reference's (the same seed, unattacked), but for the
    forgeries the receivers counted (and the keys ``also_drop``). ``exact``: every forgery
    reached its receiver and was counted; else each receiver counted at most the forgeries
    (the others never reached it)."""
    a = json.loads((attacked / "summary.json").read_text())
    r = json.loads((reference / "summary.json").read_text())
    extra = {
        "monitor": a["rejected_by"]["monitor"] - r["rejected_by"]["monitor"],
        "world": a["rejected_by"]["world"] - r["rejected_by"]["world"],
    }
    want = {"monitor": counted["telemetry"], "world": counted["setpoint"]}
    if exact:
        assert extra == want
    else:
        assert all(0 <= extra[k] <= want[k] for k in want), (extra, want)
    assert a["rejected_by"]["agents"] == r["rejected_by"]["agents"]
    assert a["rejected_messages"] == r["rejected_messages"] + sum(extra.values())
    drop = ("wall_seconds", "realtime_factor", "wall_phases", "rejected_by", "rejected_messages")
    drop += also_drop
    differ = sorted(k for k in a.keys() | r.keys() if k not in drop and a.get(k) != r.get(k))
    assert not differ, {k: (a.get(k), r.get(k)) for k in differ}
