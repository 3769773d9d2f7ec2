"""Hardening: every decoder under property-based fuzzing, and a running swarm flooded with
garbage and oversize messages on every topic (no process dies, every rejection counted)."""

from __future__ import annotations

import contextlib
import json
import re
import subprocess
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import pytest
import zenoh
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import keys
from protocol.messages import (
    MAX_MESSAGE_BYTES,
    MessageError,
    RadioCounters,
    SensorFrame,
    Setpoint,
    Telemetry,
    Truth,
    decode,
    decode_as,
)
from protocol.radio import (
    PosePacket,
    RadioDecodeError,
    TransformPacket,
    decode_radio,
    encode_points,
    encode_pose,
    encode_transform,
)
from protocol.zconfig import open_client
from tests.conftest import child_env, nanoswarm_cmd, processes_with, read_until
from world.faults import FaultError, parse_faults

# msgpack-able values of any shape: what a confused or hostile sender could put on a topic
values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**63), 2**64 - 1)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.binary(max_size=80)
    | st.text(max_size=20),
    lambda inner: (
        st.lists(inner, max_size=8) | st.dictionaries(st.text(max_size=5), inner, max_size=4)
    ),
    max_leaves=30,
)
VALID = [
    SensorFrame(3, 0.3, 1, (100, 200, 32767, 400, 500, 300), (0.1, 0.2, 0.3), (b"x" * 10,)),
    Setpoint(3, 1, 0.2, -0.1, 0.5, (b"abc",)),
    Telemetry(3, 1, (0.0, 1.0, 2.0), ((2.0, 0.5, 0.5, 0.0),), b"\x00" * 100, None, 10),
    Truth(3, 0.3, ((0.0, 0.0, 0.0),), ((0.0, 0.0, 0.0),), (True,), 0, 0, RadioCounters(1, 2, 3)),
]


def pack(obj: Any) -> bytes:
    data: bytes = msgpack.packb(obj, use_bin_type=True)
    return data


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 6), st.integers(0, 3), st.lists(values, max_size=17))
def test_that_decode_of_any_msgpack_array_raises_only_message_error(
    kind: int, version: int, fields: list[Any]
) -> None:
    with contextlib.suppress(MessageError):
        decode(pack([kind, version, *fields]))


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(VALID), st.data())
def test_that_a_valid_message_with_one_field_replaced_decodes_or_raises_message_error(
    msg: Any, data: st.DataObject
) -> None:
    raw = msgpack.unpackb(msg.encode(), raw=False)
    k = data.draw(st.integers(2, len(raw) - 1))
    raw[k] = data.draw(values)
    for cls in (None, type(msg), SensorFrame):
        try:
            decoded = decode(pack(raw), cls)
        except MessageError:
            continue
        assert isinstance(decoded, type(msg))


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(VALID), st.integers(0, 400), st.binary(min_size=1, max_size=8))
def test_that_truncated_or_spliced_messages_raise_only_message_error(
    msg: Any, cut: int, junk: bytes
) -> None:
    data = msg.encode()
    for bad in (data[:cut], data[:cut] + junk, junk + data[cut:]):
        with contextlib.suppress(MessageError):
            decode_as(bad, type(msg))


def test_that_oversize_messages_are_rejected_before_unpacking() -> None:
    big = pack([1, 1, b"\x00" * MAX_MESSAGE_BYTES])
    with pytest.raises(MessageError, match="exceeds"):
        decode(big)


@settings(max_examples=500, deadline=None)
@given(st.binary(max_size=80))
def test_that_decode_radio_of_any_bytes_raises_only_radio_decode_error(raw: bytes) -> None:
    with contextlib.suppress(RadioDecodeError):
        decode_radio(raw)


@settings(max_examples=300, deadline=None)
@given(
    st.sampled_from(["pose", "transform", "points"]),
    st.integers(0, 59),
    st.integers(1, 255),
)
def test_that_a_flipped_byte_in_a_radio_packet_is_never_decoded_as_the_original(
    which: str, pos: int, flip: int
) -> None:
    if which == "pose":
        data = encode_pose(PosePacket(1, 77, 1234, -5678, 9000))
    elif which == "transform":
        data = encode_transform(TransformPacket(1, 77, 1, 2, 10, 20, 300, 4, 50))
    else:
        data = encode_points(1, 3, list(range(0, 400, 17)))[0]
    pos %= len(data)
    bad = bytearray(data)
    bad[pos] ^= flip
    try:
        got = decode_radio(bytes(bad))
    except RadioDecodeError:
        return
    assert got != decode_radio(data)  # pragma: no cover - CRC-8 catches every 1-byte error


@settings(max_examples=300, deadline=None)
@given(st.dictionaries(st.sampled_from(["faults", "comment", "x"]), values, max_size=2))
def test_that_parse_faults_of_anything_raises_only_fault_error(obj: dict[str, Any]) -> None:
    try:
        parse_faults(obj)
    except FaultError as exc:
        assert "\n" not in str(exc)


entries = st.dictionaries(
    st.sampled_from(
        [
            "kind",
            "p",
            "p_enter",
            "p_exit",
            "agents",
            "groups",
            "agent",
            "at_s",
            "for_s",
            "start_s",
            "end_s",
        ]
    ),
    values
    | st.sampled_from(["loss", "burst", "partition", "blackout", "kill", "freeze", "restart"]),
    max_size=6,
)


@settings(max_examples=300, deadline=None)
@given(st.lists(entries, max_size=4))
def test_that_a_schedule_of_random_entries_parses_or_names_the_bad_entry(
    items: list[dict[str, Any]],
) -> None:
    try:
        s = parse_faults({"faults": items}, "f.json")
    except FaultError as exc:
        assert re.match(r"f\.json: faults\[\d+\]", str(exc))
        return
    assert len(s.faults) == len(items)


# --- a running swarm under a garbage flood ------------------------------------------------


def garbage(rng: np.random.Generator, k: int) -> bytes:
    """Deterministic junk of several shapes: random bytes, wrong msgpack, truncated, oversize."""
    shape = k % 5
    if shape == 0:
        return b"\xff" + rng.bytes(int(rng.integers(0, 200)))
    if shape == 1:
        return pack([int(rng.integers(0, 9)), 1, "junk", None, [1, 2]])
    if shape == 2:
        return b"\xff" + VALID[k % 4].encode()[: int(rng.integers(1, 20))]
    if shape == 3:
        return pack([2, 1, 1, 0, float("nan"), 0.0, 0.0, []])  # a setpoint with a NaN
    return b"\xff" * (MAX_MESSAGE_BYTES + 1000)  # oversize


def flood(session: zenoh.Session, run: str, n_agents: int, per_topic: int) -> dict[str, int]:
    """Put ``per_topic`` garbage messages on every topic of the run; return counts per topic.

    The caller keeps ``session`` open until the run ends: a session that closes at once may
    drop what it has not sent yet, and the test counts every message.
    """
    topics = [keys.truth(run), keys.progress(run), keys.monitor_done(run)]
    for i in range(n_agents):
        topics += [keys.sensor(run, i), keys.setpoint(run, i), keys.telemetry(run, i)]
    rng = np.random.default_rng(7)
    sent: dict[str, int] = {}
    pubs = {
        t: session.declare_publisher(t, congestion_control=zenoh.CongestionControl.BLOCK)
        for t in topics
    }
    for k in range(per_topic):
        for t, pub in pubs.items():
            pub.put(garbage(rng, k))
            sent[t] = sent.get(t, 0) + 1
    return sent


def run_processes(marker: str) -> list[int]:
    return sorted(processes_with(marker))


def test_that_a_flooded_swarm_keeps_flying_and_counts_every_rejection(tmp_path: Path) -> None:
    out = tmp_path / "flood"
    # 30 s of wall time: the flood (a few hundred MB of oversize junk) must end while it flies
    cmd = [*nanoswarm_cmd(), "run", "--duration", "60", "--speed", "2", "--out", str(out)]
    cmd.append("--insecure")  # plain TCP: the garbage stands for a member of the swarm's
    with subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=child_env()
    ) as proc:
        try:
            assert proc.stderr is not None
            seen = read_until(proc.stderr, b"mission started")
            m = re.search(rb"router (tcp/127\.0\.0\.1:\d+)", seen)
            assert m, seen
            loc = m.group(1).decode()
            marker = f"--run r{proc.pid}"
            before = run_processes(marker)
            # monitor, world, the fork server and its three agents (the router has no run id)
            assert len(before) == 6
            with open_client(loc) as session:
                sent = flood(session, f"r{proc.pid}" + _run_suffix(before, proc.pid), 3, 150)
                assert run_processes(marker) == before  # nobody died under the flood
                rest = proc.stderr.read()
                code = proc.wait(timeout=120)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert code == 0, rest
    s = json.loads((out / "summary.json").read_text())
    assert all(a["alive_at_end"] for a in s["per_agent"])
    counted = sum(n for t, n in sent.items() if not t.endswith("/progress"))
    assert s["rejected_messages"] == counted, s["rejected_by"]
    assert s["rejected_by"]["world"] == sum(
        n for t, n in sent.items() if t.endswith("/setpoint") or t.endswith("/done")
    )


def _run_suffix(pids: list[int], launcher: int) -> str:
    """The run id's random suffix, read from a child's ``--run r<pid><hex>`` argument."""
    cmd = Path(f"/proc/{pids[0]}/cmdline").read_bytes().split(b"\0")
    run = cmd[cmd.index(b"--run") + 1].decode()
    return run[len(f"r{launcher}") :]
