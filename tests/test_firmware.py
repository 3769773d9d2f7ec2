"""The on-board kernels build for the Crazyflie's Cortex-M4 as firmware code: with no static
RAM of their own (every buffer is the caller's)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from bench import firmware


def test_that_every_kernel_family_compiles_for_the_m4_without_static_ram(tmp_path: Path) -> None:
    if shutil.which(firmware.CC) is None:
        pytest.skip(f"{firmware.CC} is not installed")
    sources = firmware.kernel_sources()
    assert sources, "no kernel sources found"
    sizes = firmware.sizes(sources, tmp_path)
    assert set(sizes) == {s.stem for s in sources}
    for name, v in sizes.items():
        assert v["text"] > 0, name
        assert v["data"] == 0 and v["bss"] == 0, (name, v)


def test_that_the_benchmark_page_shows_the_kernels_sizes_or_why_not() -> None:
    from bench.render import firmware_table

    shown = "\n".join(
        firmware_table(
            {
                "firmware": {
                    "kernels": {"grid": {"text": 924, "data": 0, "bss": 0}},
                    "agent_state_bytes": 27318,
                    "free_ram_b": 29696,
                    "ram_total_b": 0,
                }
            }
        )
    )
    assert "`grid`" in shown and "924 B" in shown and "27,318 B" in shown
    assert "Not measured: no compiler" in "\n".join(
        firmware_table({"firmware": {"skipped": "no compiler"}})
    )
