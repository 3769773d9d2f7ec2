"""Messages round-trip; every kind of malformed bytes raises MessageError and nothing else."""

from __future__ import annotations

import contextlib
from dataclasses import fields
from pathlib import Path

import msgpack
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from protocol import keys
from protocol.messages import (
    MAX_MESSAGE_BYTES,
    VERSION,
    MessageError,
    RadioCounters,
    SensorFrame,
    Setpoint,
    Telemetry,
    Truth,
    decode,
    decode_as,
)
from protocol.zconfig import make_config

SAMPLES = [
    SensorFrame(5, 0.5, 2, (100, 200, 300, 400, 2000, 32767), (0.1, -0.2, 0.3), (b"abc",)),
    Setpoint(5, 2, 0.1, -0.05, 0.4, (b"\x01" * 60,)),
    Telemetry(
        5,
        2,
        (0.0, 1.0, 2.0),
        others=((1.0, 0.5, 0.5, 0.0),),
        slam_map=bytes(10000),
        coverage_map=bytes(range(256)) * 39 + bytes(16),
        map_size=100,
        state_bytes=20000,
        transforms=((0.0, 0.1, 0.2, 0.01),),
        target=(1.0, 2.0),
    ),
    Truth(
        5,
        0.5,
        ((1.0, 2.0, 0.0),),
        ((0.0, 0.0, 0.0),),
        (True,),
        0,
        0,
        RadioCounters(7, 12, 4, 1, 0, 1, 2),
        rejected_messages=3,
    ),
]


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda m: type(m).__name__)
def test_that_every_message_round_trips(msg: object) -> None:
    assert decode(msg.encode()) == msg  # type: ignore[attr-defined]


def test_that_a_message_of_the_wrong_type_for_the_topic_is_rejected() -> None:
    with pytest.raises(MessageError, match="expected Setpoint"):
        decode(SAMPLES[0].encode(), Setpoint)


@pytest.mark.parametrize(
    "raw",
    [
        b"",
        b"\xc1",  # never-used msgpack byte
        msgpack.packb({"a": 1}),
        msgpack.packb([1]),
        msgpack.packb([99, VERSION, 1]),  # unknown kind
        msgpack.packb([1, VERSION + 1, 5, 0.5, 2, [0] * 6, [0, 0, 0], []]),  # version
        msgpack.packb([1, VERSION, 5, 0.5, 2, [0] * 5, [0, 0, 0], []]),  # 5 ranges
        msgpack.packb([1, VERSION, 5, 0.5, 2, [0] * 6, [0, 0, float("nan")], []]),  # NaN
        msgpack.packb([1, VERSION, 5, 0.5, 2, [0] * 6, [0, 0, 0], [1]]),  # radio not bytes
        msgpack.packb([1, VERSION, 5, 0.5, 2, [-1] * 6, [0, 0, 0], []]),  # negative range
        msgpack.packb([1, VERSION, -5, 0.5, 2, [0] * 6, [0, 0, 0], []]),  # negative tick
        msgpack.packb([1, VERSION, 5, "0.5", 2, [0] * 6, [0, 0, 0], []]),  # str time
        msgpack.packb([2, VERSION, 5, 2, True, 0.0, 0.0, []]),  # bool as float
        msgpack.packb([2, VERSION, 5, 5000, 0.0, 0.0, 0.0, []]),  # uav id too large
        msgpack.packb([2, VERSION, 5, 2, 0.0, 0.0, 0.0, [b"x"] * 65]),  # too many packets
        msgpack.packb([2, VERSION, 5, 2, 0.0, 0.0]),  # truncated fields
        SAMPLES[0].encode()[:-3],  # truncated bytes
        b"\x00" * (MAX_MESSAGE_BYTES + 1),  # oversize
    ],
)
def test_that_malformed_bytes_raise_message_error(raw: bytes) -> None:
    with pytest.raises(MessageError):
        decode(raw)


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=512))
def test_that_random_bytes_never_raise_anything_but_message_error(raw: bytes) -> None:
    with contextlib.suppress(MessageError):
        decode(raw)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, len(SAMPLES) - 1), st.data())
def test_that_corrupted_messages_never_raise_anything_but_message_error(
    i: int, data: st.DataObject
) -> None:
    raw = bytearray(SAMPLES[i].encode())
    for _ in range(data.draw(st.integers(1, 5))):
        pos = data.draw(st.integers(0, len(raw) - 1))
        raw[pos] = data.draw(st.integers(0, 255))
    with contextlib.suppress(MessageError):
        decode(bytes(raw))


def test_that_every_config_disables_multicast_and_stays_on_loopback() -> None:
    import json

    for cfg in (
        make_config("router", listen=["tcp/127.0.0.1:7447"]),
        make_config("client", connect=["tcp/127.0.0.1:7447"]),
        make_config("peer", connect=["tcp/127.0.0.1:7447"], listen=["tcp/127.0.0.1:0"]),
    ):
        assert cfg.get_json("scouting/multicast/enabled") == "false"
        endpoints = json.loads(cfg.get_json("listen/endpoints")) + json.loads(
            cfg.get_json("connect/endpoints")
        )
        assert endpoints
        for endpoint in endpoints:
            assert endpoint.startswith("tcp/127.0.0.1:"), endpoint
        assert cfg.get_json("transport/link/tx/lease") == "1000"


def test_that_key_segments_cannot_escape_the_run() -> None:
    assert keys.sensor("abc", 3) == "nanoswarm/abc/uav/3/sensor"
    assert keys.parse_alive(keys.alive("abc", "agent", 4)) == ("agent", "4")
    with pytest.raises(ValueError):
        keys.sensor("a/b", 1)
    with pytest.raises(ValueError):
        keys.alive("abc", "*", 1)


def test_that_telemetry_carries_the_maps_of_a_large_world() -> None:
    # the warehouse's agents map 400 x 400 cells
    side = 400
    msg = Telemetry(3, 1, (0.0, 0.0, 0.0), slam_map=bytes(side * side), map_size=side)
    back = decode_as(msg.encode(), Telemetry)
    assert back.map_size == side and back.slam_map == msg.slam_map


def test_that_batch_scheduling_marks_the_process_cpu_bound() -> None:
    import multiprocessing as mp
    import os

    from protocol.lifecycle import batch_scheduling

    def child(q: mp.Queue[tuple[bool, int]]) -> None:
        ok = batch_scheduling()
        q.put((ok, os.sched_getscheduler(0)))

    ctx = mp.get_context("fork")
    q: mp.Queue[tuple[bool, int]] = ctx.Queue()
    p = ctx.Process(target=child, args=(q,))
    p.start()
    ok, policy = q.get(timeout=10)
    p.join(timeout=10)
    assert ok and policy == os.SCHED_BATCH
    assert os.sched_getscheduler(0) == os.SCHED_OTHER  # the parent is untouched


def test_that_a_stop_signal_arriving_while_the_main_loop_waits_on_the_stop_event_stops_it() -> None:
    # the signal lands while the main thread holds the event's lock, as it does for an
    # instant inside every `stop.wait(dt)` of a role's loop
    import subprocess
    import sys

    code = (
        "import os, signal, sys\n"
        "from protocol.lifecycle import stop_on_signals\n"
        "stop = stop_on_signals()\n"
        "with stop._cond:\n"
        "    os.kill(os.getpid(), signal.SIGINT)\n"
        "    handled = sum(range(1000))\n"
        "print('stopped' if stop.wait(10.0) else 'running')\n"
    )
    root = Path(__file__).resolve().parents[1]
    try:
        out = subprocess.run(
            [sys.executable, "-c", code], cwd=root, capture_output=True, text=True, timeout=20
        )
    except subprocess.TimeoutExpired:
        pytest.fail("the process hung in its signal handler")
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "stopped"


def test_that_a_start_layout_survives_its_text_form_exactly_and_bad_text_is_named() -> None:
    from protocol.layout import format_layout, parse_layout

    starts = [(0.1, 2.0 / 3.0, -3.141592653589793), (12.5, -0.3, 1e-9)]
    assert parse_layout(format_layout(starts)) == tuple(starts)
    with pytest.raises(ValueError, match="start 1 '3,4': expected three numbers"):
        parse_layout("1,2,0;3,4")
    with pytest.raises(ValueError, match="start 0 'nan,1,0': not finite"):
        parse_layout("nan,1,0")


_CELL = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(2**70), 2**70),
    st.booleans(),
    st.text(max_size=2),
    st.none(),
)


def _as_decoded(value: object) -> object:
    """``value`` with its lists as tuples, as `decode` has msgpack give arrays."""
    if isinstance(value, list | tuple):
        return tuple(_as_decoded(v) for v in value)
    return value


@settings(max_examples=400, deadline=None)
@given(
    st.booleans(),
    st.one_of(
        st.lists(
            st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=4, max_size=4)
        ),
        st.lists(st.lists(_CELL, min_size=3, max_size=5), max_size=6),
        st.lists(st.one_of(st.lists(_CELL, max_size=4), _CELL), max_size=4),
        _CELL,
    ),
)
@example(True, [[1, 2.0, 3.0, 4.0]])
@example(True, [[True, 2.0, 3.0, 4.0]])
@example(True, [[1e308, 1e308, 1e308, 1e308]])
@example(True, [[0.0, 1.0, 2.0, float("nan")]])
def test_that_the_fast_row_check_accepts_and_rejects_exactly_what_the_item_check_does(
    decoded: bool, value: object
) -> None:
    # beliefs and poses of a large swarm are validated by a few C-level passes; the answer
    # (the rows, or a MessageError) must be the item-by-item validator's
    from protocol import messages as m

    fast, slow = m._rows(4, 5), m._list(m._list(m._float, 4, exact=4), 5)
    value = _as_decoded(value) if decoded else value

    def outcome(check: object) -> str:
        try:
            return repr(check(value))  # type: ignore[operator]  # (repr: 1 and 1.0 differ)
        except MessageError:
            return "rejected"

    assert outcome(fast) == outcome(slow)


_ITEM = st.one_of(
    st.integers(-3, 300),
    st.integers(-(2**70), 2**70),
    st.booleans(),
    st.binary(max_size=6),
    st.floats(allow_nan=True),
    st.none(),
)


@settings(max_examples=400, deadline=None)
@given(
    st.booleans(),
    st.one_of(
        st.lists(st.integers(-3, 300), max_size=7),
        st.lists(st.binary(max_size=6), max_size=7),
        st.lists(_ITEM, max_size=7),
        st.tuples(st.integers(0, 255), st.integers(0, 255)),
        _ITEM,
    ),
)
@example(True, [-1, 3])
@example(True, [0, 256])
@example(True, [255, True])
@example(True, [1.0])
@example(True, [0, 1, 2, 3, 4, 5])
@example(True, [b"abcd", b"abcde"])
@example(True, [b"ab", bytearray(b"c")])
@example(True, (1, 2))
def test_that_the_fast_list_checks_accept_and_reject_exactly_what_the_item_check_does(
    decoded: bool, value: object
) -> None:
    # the radio packets of a frame and their RSSI bytes are validated by C-level passes;
    # the answer (the tuple, or a MessageError) must be the item-by-item validator's
    from protocol import messages as m

    pairs = [
        (m._ints(0, 255, 5), m._list(m._int(0, 255), 5)),
        (m._ints(0, 255, 6, exact=2), m._list(m._int(0, 255), 6, exact=2)),
        (m._bytes_items(4, 5), m._list(m._bytes(4), 5)),
    ]

    value = _as_decoded(value) if decoded else value

    def outcome(check: object) -> str:
        try:
            return repr(check(value))  # type: ignore[operator]
        except MessageError:
            return "rejected"

    for fast, slow in pairs:
        assert outcome(fast) == outcome(slow)


def test_that_wait_matching_returns_once_a_subscriber_elsewhere_is_known_and_not_before() -> None:
    import threading
    import time

    from protocol.zconfig import endpoint, free_port, open_client, open_router, wait_matching

    router = endpoint(free_port())
    got = threading.Event()
    with open_router(router), open_client(router) as pub_s, open_client(router) as sub_s:
        pub = pub_s.declare_publisher("nanoswarm/test/matching")
        t0 = time.monotonic()
        assert not wait_matching([pub], 0.3)  # nobody listens: False, after the timeout
        assert time.monotonic() - t0 >= 0.3
        stop = threading.Event()
        stop.set()
        assert not wait_matching([pub], 30.0, stop)  # a stop ends the wait early
        sub = sub_s.declare_subscriber("nanoswarm/test/**", lambda s: got.set())
        assert wait_matching([pub], 10.0)
        pub.put(b"first")  # the first message after the wait arrives
        assert got.wait(5.0)
        sub.undeclare()
        pub.undeclare()


def test_that_a_role_writes_its_profile_where_nanoswarm_profile_says(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import pstats

    from protocol.lifecycle import PROFILE_ENV, profiled

    def busy() -> int:
        return sum(i * i for i in range(20000))

    with profiled("agent"):  # unset: nothing written
        busy()
    monkeypatch.setenv(PROFILE_ENV, str(tmp_path / "prof"))
    with profiled("agent"):
        busy()
    files = list((tmp_path / "prof").glob("agent-*.prof"))
    assert len(files) == 1
    names = {fn for (_file, _line, fn) in pstats.Stats(str(files[0])).stats}
    assert "busy" in names


def test_that_truth_carries_the_radio_counters_and_the_worlds_rejections_by_name() -> None:
    back = decode_as(SAMPLES[-1].encode(), Truth)
    assert isinstance(back.radio, RadioCounters)
    assert (back.radio.sent, back.radio.delivered, back.radio.lost) == (7, 12, 2)
    assert back.radio.dropped == back.radio.oversize + back.radio.collided + back.radio.lost
    assert back.rejected_messages == 3


@pytest.mark.parametrize(
    "radio", [[1] * 6, [1] * 8, [1, 2, 3, -4, 5, 6, 7], [1.0] * 7, [True] * 7, None]
)
def test_that_truth_with_other_than_seven_counts_is_rejected(radio: object) -> None:
    raw = msgpack.unpackb(SAMPLES[-1].encode())
    raw[2 + [f.name for f in fields(Truth)].index("radio")] = radio
    with pytest.raises(MessageError):
        decode(msgpack.packb(raw))
