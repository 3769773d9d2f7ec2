"""Typed messages between the processes of a run, msgpack-encoded with a version field.

Wire format: a msgpack array ``[kind, version, field_1, ..., field_n]`` in the order of the
dataclass fields. :func:`decode` returns the message or raises :class:`MessageError` for any
malformed input (wrong type, wrong size, unknown kind or version, non-finite number, too
long); nothing else escapes it.

Units: metres, seconds, radians; ranges in millimetres as the Crazyflie reports them
(``NO_RETURN_MM`` = 32767 when a beam sees nothing). Frames: ``SensorFrame.est`` is the
flow-deck estimator's pose in the UAV's start frame; ``Telemetry.pose`` is the agent's own
estimate in its map frame (its start pose, shifted by under half a cell: ``map_offset``);
``Truth`` poses are in the world frame.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar, NamedTuple, TypeVar

import msgpack

VERSION = 6
#: one tick of the whole system [s]: the Multi-ranger's 10 Hz; every process counts in ticks
TICK_S = 0.1
_INF = math.inf
NO_RETURN_MM = 32767
#: the largest message any topic accepts (telemetry carries two maps, up to 512 × 512 each)
MAX_MAP_SIDE = 1024  # cells: a 100 m floor plan at 10 cm
MAX_MAP_BYTES = MAX_MAP_SIDE * MAX_MAP_SIDE
MAX_MESSAGE_BYTES = 2 * MAX_MAP_BYTES + (1 << 20)  # telemetry with both maps, and the rest
MAX_RADIO_ITEMS = 64
MAX_RADIO_ITEM_BYTES = 1024
MAX_UAVS = 1024
MAX_ERROR_CHARS = 512


class MessageError(ValueError):
    """Bytes that are not a valid message of this protocol version."""


Validator = Callable[[Any], Any]


def _int(lo: int = -(2**62), hi: int = 2**62) -> Validator:
    def check(v: Any) -> int:
        if type(v) is not int or not lo <= v <= hi:  # (bool is a subclass: excluded)
            raise MessageError(f"expected an integer in [{lo}, {hi}], got {v!r:.40}")
        return v

    return check


def _float(v: Any) -> float:
    if type(v) is float and -_INF < v < _INF:  # the common case, first (NaN fails it too)
        return v
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise MessageError(f"expected a finite number, got {v!r:.40}")
    return float(v)


def _bool(v: Any) -> bool:
    if not isinstance(v, bool):
        raise MessageError(f"expected a boolean, got {v!r:.40}")
    return v


def _bytes(max_len: int) -> Validator:
    def check(v: Any) -> bytes:
        if not isinstance(v, bytes) or len(v) > max_len:
            raise MessageError(f"expected at most {max_len} bytes")
        return v

    return check


def _str(max_len: int) -> Validator:
    def check(v: Any) -> str:
        if not isinstance(v, str) or len(v) > max_len:
            raise MessageError(f"expected a string of at most {max_len} characters")
        return v

    return check


def _list(item: Validator, max_len: int, exact: int | None = None) -> Validator:
    def check(v: Any) -> tuple[Any, ...]:
        if not isinstance(v, list | tuple) or len(v) > max_len:
            raise MessageError(f"expected a list of at most {max_len} items")
        if exact is not None and len(v) != exact:
            raise MessageError(f"expected exactly {exact} items, got {len(v)}")
        return tuple(map(item, v))

    return check


def _fast(
    slow: Validator, max_len: int, exact: int | None, plain: Callable[[tuple[Any, ...]], bool]
) -> Validator:
    """``slow``, with a fast path for the common case: a tuple (as `decode` has msgpack give
    arrays) of at most ``max_len`` items (exactly ``exact`` when given) that ``plain``
    accepts in a few C-level passes is already its own answer. Anything else goes through
    ``slow``, the item-by-item validator, which names the problem."""

    def check(v: Any) -> Any:
        n = len(v) if type(v) is tuple else -1
        if 0 <= n <= max_len and (exact is None or n == exact) and (not v or plain(v)):
            return v
        return slow(v)

    return check


def _ints(lo: int, hi: int, max_len: int, exact: int | None = None) -> Validator:
    """A list of at most ``max_len`` integers in ``[lo, hi]`` (exactly ``exact`` of them
    when given), as a tuple."""
    return _fast(
        _list(_int(lo, hi), max_len, exact), max_len, exact,
        lambda v: set(map(type, v)) == {int} and lo <= min(v) and max(v) <= hi,
    )  # fmt: skip


def _bytes_items(max_item: int, max_len: int) -> Validator:
    """A list of at most ``max_len`` byte strings of at most ``max_item`` bytes each, as a
    tuple."""
    return _fast(
        _list(_bytes(max_item), max_len), max_len, None,
        lambda v: set(map(type, v)) == {bytes} and max(map(len, v)) <= max_item,
    )  # fmt: skip


def _rows(width: int, max_len: int) -> Validator:
    """A list of at most ``max_len`` rows of ``width`` finite numbers, as tuples of floats."""

    def plain(v: tuple[Any, ...]) -> bool:
        if not set(map(type, v)) <= {tuple} or not set(map(len, v)) <= {width}:
            return False
        flat = [x for row in v for x in row]
        # a NaN or an infinity makes the sum non-finite (so does an overflow of finite
        # values: those take the slow path and pass)
        return set(map(type, flat)) <= {float} and math.isfinite(sum(flat))

    return _fast(_list(_list(_float, width, exact=width), max_len), max_len, None, plain)


def _counters(cls: type[RadioCounters]) -> Validator:
    """Exactly one non-negative integer per field of ``cls``, as a ``cls``."""
    items = _list(_int(0, 2**62), len(cls._fields), exact=len(cls._fields))

    def check(v: Any) -> RadioCounters:
        return cls(*items(v))

    return check


def _optional(inner: Validator) -> Validator:
    def check(v: Any) -> Any:
        return None if v is None else inner(v)

    return check


_pose = _list(_float, 3, exact=3)
_tick = _int(0, 2**40)
_uav = _int(0, MAX_UAVS - 1)
_radio = _bytes_items(MAX_RADIO_ITEM_BYTES, MAX_RADIO_ITEMS)

M = TypeVar("M", bound="Message")
_FIELD_NAMES: dict[type, tuple[str, ...]] = {}  # per message class, in wire order


@dataclass(frozen=True)
class Message:
    """Base of every message: a kind tag and a schema of field validators."""

    KIND: ClassVar[int] = 0
    SCHEMA: ClassVar[tuple[Validator, ...]] = ()

    def encode(self) -> bytes:
        names = _FIELD_NAMES.get(type(self))
        if names is None:  # dataclasses.fields costs more than the packing of a small message
            names = _FIELD_NAMES[type(self)] = tuple(f.name for f in fields(self))
        data: bytes = msgpack.packb(
            [self.KIND, VERSION, *[getattr(self, n) for n in names]], use_bin_type=True
        )
        if len(data) > MAX_MESSAGE_BYTES:
            raise MessageError(f"{type(self).__name__} of {len(data)} bytes exceeds the limit")
        return data


@dataclass(frozen=True)
class SensorFrame(Message):
    """World → agent, once per tick: what the UAV's own sensors report.

    ``ranges_mm``: Multi-ranger front, back, left, right, up, down [mm], ``NO_RETURN_MM`` when
    nothing is within 4 m. ``est``: flow-deck estimator pose (x [m], y [m], yaw [rad]) in the
    start frame. ``radio``: P2P packets received since the last frame. ``radio_rssi``: each
    of them's received signal strength as the Crazyflie's P2P packet carries it, the
    magnitude of its dBm (60: −60 dBm); empty when the radio does not say.
    """

    KIND: ClassVar[int] = 1
    tick: int
    t_s: float
    uav: int
    ranges_mm: tuple[int, ...]
    est: tuple[float, float, float]
    radio: tuple[bytes, ...] = ()
    radio_rssi: tuple[int, ...] = ()
    SCHEMA: ClassVar[tuple[Validator, ...]] = (
        _tick,
        _float,
        _uav,
        _ints(0, NO_RETURN_MM, 6, exact=6),
        _pose,
        _radio,
        _ints(0, 255, MAX_RADIO_ITEMS),
    )


@dataclass(frozen=True)
class Setpoint(Message):
    """Agent → world, answering the sensor frame of ``tick``.

    A hover setpoint in the body frame as cflib's ``send_hover_setpoint`` takes it:
    ``vx``, ``vy`` [m/s], ``yaw_rate`` [rad/s, CCW]. ``radio``: P2P packets to broadcast.
    """

    KIND: ClassVar[int] = 2
    tick: int
    uav: int
    vx: float
    vy: float
    yaw_rate: float
    radio: tuple[bytes, ...] = ()
    SCHEMA: ClassVar[tuple[Validator, ...]] = (_tick, _uav, _float, _float, _float, _radio)


@dataclass(frozen=True)
class Telemetry(Message):
    """Agent → monitor: the agent's beliefs, for scoring and display (not radio traffic).

    ``pose``: own estimate in its map frame. ``others``: ``(id, x, y, yaw)`` where it believes
    other agents are, in its map frame. ``slam_map`` / ``coverage_map``: ``map_size``² uint8
    bytes, row-major (sent about once a second, else None). ``transforms``: ``(j, x, y, yaw)``
    of each transform it holds that maps agent j's map frame into its own. ``map_offset``:
    where its start frame's origin lies in its map frame (x, y) [m]; the map frame is the
    start frame shifted by it, yaw unchanged (:func:`agent.slam.grid_phase`). ``error``: the
    one line that stopped the agent's onboard (`agent.host.OnboardError`), in its last
    telemetry, whose pose is then no estimate; None otherwise. ``rssi_holds``: the times the
    agent began to hold for a neighbour near by its RSSI that it had not placed;
    ``rssi_hold_ticks``: the ticks it held so. ``map_window``: None when the maps are whole;
    else (first row, first column, rows, columns) of the part of them the map bytes hold,
    every cell outside it unknown (SLAM) and never seen (coverage) (`protocol.map_window`,
    which agents use to send their maps). ``rssi_slow_ticks``: the ticks it flew slowed for
    a neighbour its RSSI said was near and not placed, or close and nearer than placed.
    """

    KIND: ClassVar[int] = 3
    tick: int
    uav: int
    pose: tuple[float, float, float]
    others: tuple[tuple[float, ...], ...] = ()
    slam_map: bytes | None = None
    coverage_map: bytes | None = None
    map_size: int = 0
    cell_m: float = 0.1
    state_bytes: int = 0
    transforms: tuple[tuple[float, ...], ...] = ()
    radio_packets_sent: int = 0
    radio_bytes_sent: int = 0
    radio_packets_received: int = 0
    target: tuple[float, ...] | None = None
    rejected_messages: int = 0
    map_offset: tuple[float, ...] = (0.0, 0.0)
    error: str | None = None
    rssi_holds: int = 0
    rssi_hold_ticks: int = 0
    map_window: tuple[int, ...] | None = None
    rssi_slow_ticks: int = 0
    SCHEMA: ClassVar[tuple[Validator, ...]] = (
        _tick,
        _uav,
        _pose,
        _rows(4, MAX_UAVS),
        _optional(_bytes(MAX_MAP_BYTES)),
        _optional(_bytes(MAX_MAP_BYTES)),
        _int(0, MAX_MAP_SIDE),
        _float,
        _int(0, 2**31),
        _rows(4, MAX_UAVS),
        _int(0, 2**40),
        _int(0, 2**40),
        _int(0, 2**40),
        _optional(_list(_float, 2, exact=2)),
        _int(0, 2**40),
        _list(_float, 2, exact=2),
        _optional(_str(MAX_ERROR_CHARS)),
        _int(0, 2**40),
        _int(0, 2**40),
        _optional(_ints(0, MAX_MAP_SIDE, 4, exact=4)),
        _int(0, 2**40),
    )


class RadioCounters(NamedTuple):
    """The radio medium's cumulative packet counts (on the wire: a list, in this order).

    ``delivered`` and ``lost`` count (packet, receiver) pairs; the others count packets.
    """

    sent: int = 0  # handed to the radio by the agents
    delivered: int = 0  # reached a receiver
    dropped: int = 0  # oversize + budget + collided + lost
    oversize: int = 0  # longer than the radio's MTU
    budget: int = 0  # over the sender's rate budget
    collided: int = 0  # over the channel's capacity in their tick
    lost: int = 0  # missed a receiver (link loss, injected faults)


NO_RADIO_COUNTS = RadioCounters()


@dataclass(frozen=True)
class Truth(Message):
    """World → observers, once per tick. Never sent to agents.

    ``poses``: true (x, y, yaw) of each UAV, world frame. ``est``: the flow-deck estimate of
    each UAV in its start frame. ``alive``: whether each agent answers. ``radio``: the
    medium's counters. ``final``: last tick. ``missed_setpoints``: per UAV, the ticks so far
    at which it was alive but the world stepped without its answer (lockstep: a run no
    longer the seed's). ``rejected_messages``: malformed messages the world dropped so far.
    ``late_setpoints``: per UAV, the setpoints so far that came for a tick the world had
    already stepped; ``discarded_setpoints``: those and the other answers it did not steer
    with (a second answer to a tick). ``airborne``: whether each UAV flies (False: its
    motors stopped without setpoints and it lies on the floor).
    """

    KIND: ClassVar[int] = 4
    tick: int
    t_s: float
    poses: tuple[tuple[float, ...], ...]
    est: tuple[tuple[float, ...], ...]
    alive: tuple[bool, ...]
    wall_contacts: int
    uav_contacts: int
    radio: RadioCounters = NO_RADIO_COUNTS
    final: bool = False
    radio_bytes_by_uav: tuple[int, ...] = field(default=())
    missed_setpoints: tuple[int, ...] = field(default=())
    rejected_messages: int = 0
    late_setpoints: tuple[int, ...] = field(default=())
    discarded_setpoints: tuple[int, ...] = field(default=())
    airborne: tuple[bool, ...] = field(default=())
    SCHEMA: ClassVar[tuple[Validator, ...]] = (
        _tick,
        _float,
        _rows(3, MAX_UAVS),
        _rows(3, MAX_UAVS),
        _list(_bool, MAX_UAVS),
        _int(0, 2**40),
        _int(0, 2**40),
        _counters(RadioCounters),
        _bool,
        _ints(0, 2**62, MAX_UAVS),
        _ints(0, 2**40, MAX_UAVS),
        _int(0, 2**40),
        _ints(0, 2**40, MAX_UAVS),
        _ints(0, 2**40, MAX_UAVS),
        _list(_bool, MAX_UAVS),
    )


MESSAGE_TYPES: dict[int, type[Message]] = {
    cls.KIND: cls for cls in (SensorFrame, Setpoint, Telemetry, Truth)
}


def decode(data: bytes | bytearray | memoryview, expect: type[M] | None = None) -> Message:
    """Decode one message; raise :class:`MessageError` for anything malformed.

    Args:
        data: the bytes received.
        expect: the message type this topic carries; another type is an error.
    """
    if len(data) > MAX_MESSAGE_BYTES:
        raise MessageError(f"message of {len(data)} bytes exceeds {MAX_MESSAGE_BYTES}")
    try:
        # arrays as tuples: the fields' own type, so the checks need not copy them
        obj = msgpack.unpackb(bytes(data), raw=False, strict_map_key=True, use_list=False)
    except Exception as exc:  # msgpack raises several unrelated types
        raise MessageError(f"not msgpack: {type(exc).__name__}") from None
    if not isinstance(obj, tuple) or len(obj) < 2:
        raise MessageError("not a message array")
    kind, version = obj[0], obj[1]
    if version != VERSION or isinstance(version, bool):
        raise MessageError(f"unsupported version {version!r:.20}")
    cls = MESSAGE_TYPES.get(kind) if isinstance(kind, int) and not isinstance(kind, bool) else None
    if cls is None:
        raise MessageError(f"unknown message kind {kind!r:.20}")
    if expect is not None and cls is not expect:
        raise MessageError(f"expected {expect.__name__}, got {cls.__name__}")
    fields = obj[2:]
    if len(fields) != len(cls.SCHEMA):
        raise MessageError(f"{cls.__name__} needs {len(cls.SCHEMA)} fields, got {len(fields)}")
    values = [check(v) for check, v in zip(cls.SCHEMA, fields, strict=True)]
    return cls(*values)


def decode_as(data: bytes | bytearray | memoryview, cls: type[M]) -> M:
    """:func:`decode` with the type narrowed to ``cls``."""
    msg = decode(data, cls)
    if not isinstance(msg, cls):  # pragma: no cover - decode already checked the kind
        raise MessageError(f"expected {cls.__name__}")
    return msg
