"""Types of the SLAM kernels' binding (agent/csrc/slam_module.c): C-contiguous arrays of the
dtypes `agent.slam_map`, `agent.slam_match` and `agent.slam_gating` allocate."""

from typing import Any

from numpy.typing import NDArray

def update_map(
    grid: NDArray[Any],
    rows: int,
    cols: int,
    cell_m: float,
    pose: tuple[float, float, float],
    hit_origins: NDArray[Any],
    hit_ends: NDArray[Any],
    n_hits: int,
    free_origins: NDArray[Any],
    free_ends: NDArray[Any],
    n_free: int,
    alpha: int,
    hole_width_m: float,
    free_floor: int,
    has_contra: bool,
    contra_alpha: int,
    contra_occupied: int,
    ymin: NDArray[Any],
) -> None: ...
def score(
    grid: NDArray[Any],
    rows: int,
    cols: int,
    cell_m: float,
    interp: int,
    points: NDArray[Any],
    n_points: int,
    poses: NDArray[Any],
    n_poses: int,
    scores: NDArray[Any],
) -> None: ...
def random_walk(
    grid: NDArray[Any],
    rows: int,
    cols: int,
    cell_m: float,
    interp: int,
    points: NDArray[Any],
    n_points: int,
    start: tuple[float, float, float],
    normals: NDArray[Any],
    rounds: int,
    batch: int,
    sigma_xy_m: float,
    sigma_theta_rad: float,
    patience: int,
) -> tuple[tuple[float, float, float], float]: ...
def structure(
    grid: NDArray[Any],
    size: int,
    cell_m: float,
    points: NDArray[Any],
    n: int,
    work: NDArray[Any],
) -> tuple[int, tuple[float, float, float]]: ...
def scan(
    ranges: NDArray[Any],
    poses: NDArray[Any],
    beam_angles: NDArray[Any],
    k: int,
    n_beams: int,
    count: int,
    origins: NDArray[Any],
    hits: NDArray[Any],
) -> int: ...
def eigh2(
    a: float, b: float, c: float
) -> tuple[tuple[float, float], tuple[float, float, float, float]] | None: ...
