"""Types of the RSSI tracker's binding (agent/csrc/rssi_module.c): the tracker's state and its
queue are uint8 arrays of ``STATE_BYTES`` and of ``PACKET_BYTES`` a packet."""

from typing import Any

from numpy.typing import NDArray

STATE_BYTES: int
PACKET_BYTES: int
SENDERS: int

def init(state: NDArray[Any], cap: int) -> None: ...
def take(
    state: NDArray[Any],
    queue: NDArray[Any],
    packets: tuple[Any, ...],
    rssi: tuple[int, ...],
    uav: int,
    tick: int,
    window: int,
) -> None: ...
def near(
    state: NDArray[Any],
    queue: NDArray[Any],
    tick: int,
    window: int,
    min_packets: int,
    near_dbm: float,
) -> dict[int, float]: ...
