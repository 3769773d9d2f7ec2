"""The radio medium: the Crazyflie's P2P link between UAVs.

Broadcast and unacknowledged: a packet sent at tick k reaches the other live UAVs in their
sensor frame of tick k + 1 (one tick of latency), or is lost. In order, a packet is:

1. dropped as *oversize* when longer than ``mtu`` bytes (60);
2. dropped by the sender's *budget* (a token bucket refilled at ``send_budget_pps``, holding
   at most one tick's worth plus one) when the UAV sends faster than its radio can;
3. lost in a *collision* when the whole channel carries more than ``capacity_pps`` in a tick:
   a random subset of the tick's packets of the capacity's size survives;
4. *lost* per receiver with probability 1 − (1 − ``base_loss``)(1 − ``loss``), independently.

Counters (cumulative): ``sent`` (packets the agents handed over), ``delivered`` and ``lost``
(per receiver), ``oversize``, ``budget``, ``collided`` (per packet); ``dropped`` is the sum of
``oversize``, ``budget``, ``collided`` and ``lost``. ``bytes_by_uav`` counts the bytes each UAV
put on the air. Faults (loss windows, bursts, partitions, blackouts) plug in via ``extra_loss``.

With an :class:`~world.rssi.RssiModel` (``rssi``) and the UAVs' positions, every delivered
packet is stamped with its received signal strength, as the Crazyflie's P2P packet carries
it (``rssi_bytes``, beside the inbox: the magnitude of its dBm, 60 for −60 dBm).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from world.rssi import RssiModel

MTU = 60


@dataclass(frozen=True)
class MediumParams:
    mtu: int = MTU
    send_budget_pps: float = 100.0
    capacity_pps: float = 500.0
    base_loss: float = 0.015
    loss: float = 0.0


LinkFilter = Callable[[int, int, int], float]
"""``(sender, receiver, tick) -> extra loss probability`` in [0, 1]."""


class Medium:
    """The shared channel of N UAVs."""

    def __init__(self, n: int, dt: float, rng: np.random.Generator, params: MediumParams) -> None:
        self.n = n
        self.dt = dt
        self.p = params
        self._rng = rng
        self._per_tick = params.send_budget_pps * dt
        self._tokens = np.full(n, self._per_tick + 1.0)
        self._in_flight: list[tuple[int, bytes]] = []
        self.extra_loss: LinkFilter | None = None
        self.rssi: RssiModel | None = None
        #: the last inboxes' RSSI bytes, packet by packet (empty lists without ``rssi``)
        self.rssi_bytes: list[list[int]] = [[] for _ in range(n)]
        self.sent = 0
        self.delivered = 0
        self.lost = 0
        self.oversize = 0
        self.budget = 0
        self.collided = 0
        self.bytes_by_uav = np.zeros(n, dtype=np.int64)

    @property
    def dropped(self) -> int:
        return self.oversize + self.budget + self.collided + self.lost

    def counters(self) -> tuple[int, ...]:
        """``(sent, delivered, dropped, oversize, budget, collided, lost)``."""
        return (
            self.sent,
            self.delivered,
            self.dropped,
            self.oversize,
            self.budget,
            self.collided,
            self.lost,
        )

    def send(
        self, sender: int, packets: tuple[bytes, ...] | list[bytes], refill: bool = True
    ) -> None:
        """Hand this tick's packets of ``sender`` to the radio (``refill``: its first hand-over
        this tick, which refills its budget; a late answer's packets come in addition)."""
        if refill:
            self._tokens[sender] = min(self._tokens[sender] + self._per_tick, self._per_tick + 1.0)
        for data in packets:
            self.sent += 1
            if len(data) > self.p.mtu:
                self.oversize += 1
                continue
            if self._tokens[sender] < 1.0:
                self.budget += 1
                continue
            self._tokens[sender] -= 1.0
            self.bytes_by_uav[sender] += len(data)
            self._in_flight.append((sender, bytes(data)))

    def deliver(
        self, alive: np.ndarray, tick: int, xy: NDArray[np.float64] | None = None
    ) -> list[list[bytes]]:
        """Move the packets sent last tick to the receivers' inboxes (index = receiver); with
        the UAVs' positions ``xy`` ``(N, 2)`` [m] and an RSSI model, stamp them
        (``rssi_bytes``)."""
        inbox: list[list[bytes]] = [[] for _ in range(self.n)]
        self.rssi_bytes = [[] for _ in range(self.n)]
        flight, self._in_flight = self._in_flight, []
        # the agents' answers arrive in any order: draw in sender order, so that the same
        # seed loses the same packets whatever the arrival order (sort is stable)
        flight.sort(key=lambda item: item[0])
        capacity = int(self.p.capacity_pps * self.dt)
        if len(flight) > capacity:
            keep = np.sort(self._rng.choice(len(flight), size=capacity, replace=False))
            self.collided += len(flight) - capacity
            flight = [flight[k] for k in keep]
        p_ok = (1.0 - self.p.base_loss) * (1.0 - self.p.loss)
        receivers = np.nonzero(alive)[0]
        if not flight or not len(receivers):
            return inbox
        senders = np.array([sender for sender, _ in flight])
        # one draw per (packet, receiver other than its sender), packet-major: the order of
        # a loop over packets and receivers, drawn at once
        pair = receivers[None, :] != senders[:, None]  # (F, R)
        ok = np.full(pair.shape, p_ok)
        if self.extra_loss is not None:
            for f, r in zip(*np.nonzero(pair), strict=True):
                ok[f, r] *= 1.0 - self.extra_loss(int(senders[f]), int(receivers[r]), tick)
        got = np.zeros(pair.shape, dtype=bool)
        got[pair] = self._rng.random(int(pair.sum())) < ok[pair]
        n_got = int(got.sum())
        self.delivered += n_got
        self.lost += int(pair.sum()) - n_got
        for c, r in enumerate(receivers):
            idx = np.flatnonzero(got[:, c])
            if len(idx):
                inbox[r] = [flight[k][1] for k in idx]
                if self.rssi is not None and xy is not None:
                    self.rssi_bytes[r] = self._stamp(xy, senders[idx], int(r))
        return inbox

    def _stamp(self, xy: NDArray[np.float64], senders: NDArray[np.int64], r: int) -> list[int]:
        """The RSSI bytes of packets from ``senders`` received by ``r``."""
        assert self.rssi is not None
        d = np.hypot(*(xy[senders] - xy[r]).T)
        # draw_dbm's values lie in −255 … 0: their magnitudes are the bytes (`rssi_byte`)
        out: list[int] = (-self.rssi.draw_dbm(d)).tolist()
        return out
