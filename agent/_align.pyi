"""Types of the alignment's and the swarm's kernels' binding (agent/csrc/align_module.c):
C-contiguous arrays of the dtypes the calling modules allocate."""

from collections.abc import Callable
from typing import Any

from numpy.typing import NDArray

def greedy_cover(
    grid: NDArray[Any],
    rows: int,
    cols: int,
    occupied_below: int,
    half: NDArray[Any],
    limit: int,
    covered: NDArray[Any],
    kept: NDArray[Any],
) -> int: ...
def refine_subcell(
    P: NDArray[Any], grid: NDArray[Any], size: int, cell_m: float, out: NDArray[Any]
) -> None: ...
def distance_within(
    features: NDArray[Any],
    rows: int,
    cols: int,
    radius: int,
    g: NDArray[Any],
    d: NDArray[Any],
) -> None: ...
def likelihood(d: NDArray[Any], res: float, sigma: float) -> None: ...
def score_volume(
    S: NDArray[Any],
    rows: int,
    cols: int,
    ci: NDArray[Any],
    ri: NDArray[Any],
    n_rot: int,
    k: int,
    shift: int,
    n_steps: int,
    work: NDArray[Any],
    vol: NDArray[Any],
) -> None: ...
def refine_sums(
    P: NDArray[Any],
    T: NDArray[Any],
    segments: NDArray[Any],
    normals: NDArray[Any],
    gate_m: float,
    cauchy2: float,
    H: NDArray[Any],
    g: NDArray[Any],
    count: NDArray[Any],
) -> None: ...
def compose(a: NDArray[Any], b: NDArray[Any], out: NDArray[Any]) -> float: ...
def fit_score(
    P: NDArray[Any],
    T: NDArray[Any],
    segments: NDArray[Any],
    normals: NDArray[Any],
    inlier_m: float,
    dist: NDArray[Any],
    w_sum: NDArray[Any],
) -> int: ...
def count_near(P: NDArray[Any], T: NDArray[Any], Q: NDArray[Any], reach: NDArray[Any]) -> int: ...
def wall_model(
    Q: NDArray[Any],
    max_link: float,
    near: NDArray[Any],
    dist: NDArray[Any],
    keys: NDArray[Any],
    segments: NDArray[Any],
    normals: NDArray[Any],
) -> int: ...
def take_poses(
    packets: tuple[bytes, ...],
    neighbours: dict[int, Any],
    me: int,
    tick: int,
    fresh_ticks: int,
    jump_m: float,
    max_step_m: float,
    take_packet: Callable[[bytes, int], None],
    take_pose: Callable[[int, tuple[float, float, float], int], None],
) -> None: ...
def place_others(
    neighbours: dict[int, Any],
    transforms: dict[int, bytes],
    tick: int,
    fresh_ticks: int,
) -> dict[int, tuple[float, float, float]]: ...
