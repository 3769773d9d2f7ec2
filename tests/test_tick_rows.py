"""`TickRows` reads like the dict of arrays it stands for, at a fraction of the memory."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from deploy.tick_rows import TickRows


def test_that_it_reads_like_a_dict_in_the_order_the_ticks_were_set() -> None:
    rng = np.random.default_rng(3)
    rows, ref = TickRows(), {}
    ticks = [*range(0, 5000, 2), 7, 3001, 4]  # growing, then a few out of order
    for t in ticks:
        v = rng.normal(size=(3, 3))
        rows[t] = v
        ref[t] = v
    rows[10] = ref[10] = np.zeros((3, 3))  # set again
    assert list(rows) == list(ref) and len(rows) == len(ref)
    assert all(np.array_equal(rows[t], ref[t]) for t in ref)
    assert 7 in rows and 5 not in rows and "7" not in rows
    assert rows.get(5) is None
    with pytest.raises(KeyError):
        rows[9999]
    with pytest.raises(ValueError, match="shape"):
        rows[1] = np.zeros(2)


def test_that_its_table_holds_every_row_in_tick_order() -> None:
    rng = np.random.default_rng(4)
    rows, ref = TickRows(), {}
    for t in [*range(0, 9000, 3), 5, 4001, 1]:  # more than two blocks, a few out of order
        rows[t] = ref[t] = rng.normal(size=(2, 3))
    table = rows.table()
    assert table.ticks.tolist() == sorted(ref)
    assert np.array_equal(table.rows, np.stack([ref[t] for t in sorted(ref)]))
    asked = np.array([5, 7, 4001, 8997, 9000, -3])
    assert table.holds(asked).tolist() == [True, False, True, True, False, False]
    assert table.index(asked[[0, 2, 3]]).tolist() == [sorted(ref).index(t) for t in (5, 4001, 8997)]
    empty = TickRows().table()
    assert len(empty.ticks) == 0 and not empty.holds(np.array([1, 2])).any()


def test_that_an_hour_of_ticks_takes_under_half_of_a_dict_of_arrays() -> None:
    def grown(store: object) -> int:
        tracemalloc.start()
        before = tracemalloc.get_traced_memory()[0]
        for t in range(36_000):
            store[t] = np.full((3, 3), t, dtype=np.float64)  # type: ignore[index]
        used = tracemalloc.get_traced_memory()[0] - before
        tracemalloc.stop()
        return used

    packed, loose = grown(TickRows()), grown({})
    assert packed < loose / 2, (packed, loose)
    assert packed < 36_000 * 80 * 1.25  # its numbers and its tick, and a quarter's slack


def test_that_a_long_stream_grows_by_its_rows_without_copies() -> None:
    """Three hours of ticks: the blocks hold the rows and at most one block of slack, and growing
    never holds two copies of the store at once (the traced peak stays at its size)."""
    from deploy.tick_rows import BLOCK_ROWS

    n, row_bytes = 108_000, 3 * 3 * 8 + 8
    block_bytes = BLOCK_ROWS * row_bytes
    rows = TickRows()
    value = np.ones((3, 3))
    tracemalloc.start()
    for t in range(n):
        rows[t] = value
    size, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert n * row_bytes <= rows.nbytes <= n * row_bytes + block_bytes
    assert peak - size <= block_bytes, (size, peak)
    assert size <= rows.nbytes * 1.02  # the blocks, and little besides
    assert rows[n - 1][0, 0] == 1.0 and len(rows) == n
