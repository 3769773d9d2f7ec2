"""`TickRows`: a mapping from tick to a float64 array of one shape, held in fixed-size blocks.

The monitor keeps every tick's true poses (and each agent's estimates) for the summary's
errors and the report's paths. As a dict of arrays each tick costs an array object and a
dict entry besides its numbers (about 300 bytes for three UAVs' poses); here it costs its
numbers and its tick (80 bytes). The rows go into blocks of `BLOCK_ROWS` that are never
copied: the slack is at most one block, and a growing store never holds two copies of
itself.
"""

from __future__ import annotations

import bisect
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

#: rows per block (a block of three UAVs' poses is 288 kB)
BLOCK_ROWS = 4096


@dataclass(frozen=True)
class TickTable:
    """Every row of a `TickRows` at once, in increasing tick order: ``rows[k]`` is the row
    of ``ticks[k]``."""

    ticks: NDArray[np.int64]
    rows: NDArray[np.float64]

    def holds(self, ticks: NDArray[np.int64]) -> NDArray[np.bool_]:
        """Which of ``ticks`` have a row."""
        k = np.searchsorted(self.ticks, ticks)
        inside = k < len(self.ticks)
        out: NDArray[np.bool_] = np.zeros(len(ticks), dtype=bool)
        out[inside] = self.ticks[k[inside]] == ticks[inside]
        return out

    def index(self, ticks: NDArray[np.int64]) -> NDArray[np.intp]:
        """The positions of ``ticks``, every one of which has a row."""
        out: NDArray[np.intp] = np.searchsorted(self.ticks, ticks)
        return out


class TickRows(Mapping[int, NDArray[np.float64]]):
    """``rows[tick] = array`` and the reads of a dict, in the order the ticks were set; every
    array must have the shape of the first one."""

    def __init__(self) -> None:
        self._ticks: list[NDArray[np.int64]] = []
        self._rows: list[NDArray[np.float64]] = []
        self._firsts: list[int] = []  # each block's first tick (a search over the blocks)
        self._shape: tuple[int, ...] | None = None
        self._n = 0
        self._ascending = True  # the ticks were set in increasing order: a binary search

    def _find(self, tick: int) -> tuple[int, int] | None:
        """(block, row) of ``tick``, None when it is not set."""
        if not self._n:
            return None
        if self._ascending:
            b = bisect.bisect_right(self._firsts, tick) - 1
            if b < 0:
                return None
            ticks = self._ticks[b][: self._used(b)]
            j = int(np.searchsorted(ticks, tick))
            return (b, j) if j < len(ticks) and ticks[j] == tick else None
        for b, block in enumerate(self._ticks):
            hits = np.flatnonzero(block[: self._used(b)] == tick)
            if hits.size:
                return b, int(hits[0])
        return None

    def _used(self, b: int) -> int:
        """How many rows of block ``b`` are set."""
        return BLOCK_ROWS if b < len(self._ticks) - 1 else self._n - b * BLOCK_ROWS

    def __setitem__(self, tick: int, row: Any) -> None:
        value = np.asarray(row, dtype=np.float64)
        if self._shape is None:
            self._shape = value.shape
        if value.shape != self._shape:
            raise ValueError(f"tick {tick}: shape {value.shape}, not {self._shape}")
        at = self._find(tick)
        if at is not None:
            self._rows[at[0]][at[1]] = value
            return
        if self._n and tick < self.last_tick():
            self._ascending = False
        j = self._n % BLOCK_ROWS
        if j == 0:
            self._ticks.append(np.empty(BLOCK_ROWS, dtype=np.int64))
            self._rows.append(np.empty((BLOCK_ROWS, *self._shape), dtype=np.float64))
            self._firsts.append(int(tick))
        self._ticks[-1][j] = tick
        self._rows[-1][j] = value
        self._n += 1

    def table(self) -> TickTable:
        """Every row at once, in increasing tick order (a copy)."""
        used = [self._used(b) for b in range(len(self._ticks))]
        parts = [t[:u] for t, u in zip(self._ticks, used, strict=True)]
        ticks = np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)
        rows = [r[:u] for r, u in zip(self._rows, used, strict=True)]
        shape = self._shape or (0,)
        table = np.concatenate(rows) if rows else np.zeros((0, *shape))
        order = np.argsort(ticks, kind="stable")
        return TickTable(ticks[order], table[order])

    def last_tick(self) -> int:
        """The tick set last (raises `KeyError` when none is)."""
        if not self._n:
            raise KeyError("no tick set")
        return int(self._ticks[-1][(self._n - 1) % BLOCK_ROWS])

    def __getitem__(self, tick: int) -> NDArray[np.float64]:
        at = self._find(tick)
        if at is None:
            raise KeyError(tick)
        return self._rows[at[0]][at[1]]

    def __contains__(self, tick: object) -> bool:
        return isinstance(tick, (int, np.integer)) and self._find(int(tick)) is not None

    def __iter__(self) -> Iterator[int]:
        for b, block in enumerate(self._ticks):
            yield from block[: self._used(b)].tolist()

    def __len__(self) -> int:
        return self._n

    @property
    def nbytes(self) -> int:
        """The bytes its blocks hold."""
        return sum(t.nbytes + r.nbytes for t, r in zip(self._ticks, self._rows, strict=True))
