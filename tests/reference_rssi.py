"""The Python reference of the RSSI tracker's C kernels (`agent.neighbours.RssiTracker`):
the tests check the kernels against it.

Each sender's packets of the window in a deque of its own with their running integer sum;
the packets a window old leave when the senders near are asked for.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence

from agent.neighbours import RssiNear


class RssiTracker:
    """The RSSI of each sender's packets over the last ``config.window_ticks`` (the sender
    is a packet's second byte, `protocol.radio`)."""

    def __init__(self, uav: int, config: RssiNear | None = None) -> None:
        self.uav = uav
        self.config = config or RssiNear()
        self._heard: dict[int, deque[tuple[int, int]]] = {}
        self._sums: dict[int, int] = {}  # each sender's RSSI summed over its kept packets
        self._near: tuple[int, dict[int, float]] | None = None  # the last tick's answer

    def take(self, packets: Sequence[bytes], rssi: Sequence[int], tick: int) -> None:
        """This tick's packets and their RSSI bytes (−dBm); none without a stamp for each."""
        if len(rssi) != len(packets):
            return
        heard, sums = self._heard, self._sums
        for data, magnitude in zip(packets, rssi, strict=True):
            if len(data) < 3 or data[1] == self.uav:
                continue
            j, dbm = data[1], -int(magnitude)
            if j not in heard:
                heard[j], sums[j] = deque(), 0
            heard[j].append((tick, dbm))
            sums[j] += dbm
        self._near = None

    def near(self, tick: int) -> dict[int, float]:
        """``{sender: mean RSSI [dBm]}`` of the senders near by their last second's packets."""
        if self._near is not None and self._near[0] == tick:
            return self._near[1]
        c = self.config
        out = {}
        sums, old = self._sums, tick - c.window_ticks
        for j, heard in self._heard.items():
            while heard and heard[0][0] <= old:
                sums[j] -= heard.popleft()[1]
            if len(heard) >= c.min_packets:
                mean = sums[j] / len(heard)
                if mean >= c.near_dbm:
                    out[j] = mean
        self._near = (tick, out)
        return out
