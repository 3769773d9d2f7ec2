"""Types of the sight kernels' binding (agent/csrc/sight_module.c): C-contiguous arrays of the
dtypes agent.coverage, agent.path, agent.traversable and agent.avoidance allocate."""

from typing import Any

from numpy.typing import NDArray

def footprint_cells(
    centres: NDArray[Any],
    k: int,
    size: int,
    cell_m: float,
    half_w: float,
    half_l: float,
    half_diag: float,
    rows: NDArray[Any],
    cols: NDArray[Any],
    owner: NDArray[Any],
    keep: NDArray[Any],
) -> int: ...
def visible_each(
    grid: NDArray[Any],
    size: int,
    cell_m: float,
    occupied_threshold: int,
    origins: NDArray[Any],
    k: int,
    rows: NDArray[Any],
    cols: NDArray[Any],
    owner: NDArray[Any],
    keep: NDArray[Any],
    n: int,
    far: NDArray[Any],
) -> None: ...
def stamp(
    m: NDArray[Any],
    value: int,
    size: int,
    cell_m: float,
    half_w: float,
    half_l: float,
    half_diag: float,
    centres: NDArray[Any],
    origins: NDArray[Any],
    k: int,
    grid: NDArray[Any] | None,
    occupied_threshold: int,
    rows: NDArray[Any],
    cols: NDArray[Any],
    owner: NDArray[Any],
    keep: NDArray[Any],
    far: NDArray[Any],
) -> int: ...
def visible_from(
    mask: NDArray[Any],
    size: int,
    cell_m: float,
    x0: float,
    y0: float,
    points: NDArray[Any],
    n: int,
    clear: NDArray[Any],
) -> None: ...
def within(
    mask: NDArray[Any],
    rows: int,
    cols: int,
    half: NDArray[Any],
    reach: int,
    wide: NDArray[Any],
    out: NDArray[Any],
) -> None: ...
def box_count(
    mask: NDArray[Any],
    rows: int,
    cols: int,
    radius: int,
    table: NDArray[Any],
    out: NDArray[Any],
) -> None: ...
def plan_snapshot(
    grid: NDArray[Any],
    bumps: NDArray[Any],
    n: int,
    walls: NDArray[Any] | None,
    memory_threshold: int,
    release: int,
    occupied: int,
    plan: NDArray[Any],
) -> None: ...
def wall_ends(
    occ: NDArray[Any],
    rows: int,
    cols: int,
    radius: int,
    end_rows: NDArray[Any],
    end_cols: NDArray[Any],
    ahead: NDArray[Any],
) -> int: ...
def extend_wall_ends(
    grid: NDArray[Any],
    rows: int,
    cols: int,
    end_rows: NDArray[Any],
    end_cols: NDArray[Any],
    ahead: NDArray[Any],
    n: int,
    free_threshold: int,
    max_cells: int,
    out: NDArray[Any],
) -> None: ...
def nearest_occupied(
    grid: NDArray[Any],
    size: int,
    cell_m: float,
    x: float,
    y: float,
    window: tuple[int, int, int, int],
    occupied_threshold: int,
) -> tuple[float, float, float] | None: ...
