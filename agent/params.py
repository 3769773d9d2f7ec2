"""Every gain and threshold of the exploration layer, in one place.

`ExplorationParams` is a frozen dataclass; each field carries its paper symbol, unit and
meaning as ``dataclasses.field`` metadata, and `params_table_markdown` renders the design
document's table of defaults from that metadata (so the table cannot drift from the code). The
exploration modules (`agent.coverage`, `agent.traversable`, `agent.target`, `agent.path`,
`agent.control`, `agent.avoidance`) take it whole and read the fields they need: each
default is stated here only.

Frames: lengths in metres in the agent's SLAM map frame, angles in radians (CCW), times in
seconds of mission time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any, Literal

YawMode = Literal["off", "sweep", "scan_turn"]


def _p(default: Any, symbol: str, unit: str, meaning: str) -> Any:
    return field(default=default, metadata={"symbol": symbol, "unit": unit, "meaning": meaning})


@dataclass(frozen=True)
class ExplorationParams:
    """Defaults of the coverage map, the next-camera-point search and the control law."""

    # --- camera model (paper, section "Model") ---
    r_c: float = _p(0.5, "r_c", "m", "camera footprint centre ahead of the UAV along its heading")
    w: float = _p(0.6, "w", "m", "footprint extent along the heading axis v1")
    l: float = _p(0.8, "l", "m", "footprint extent along the lateral axis v2")  # noqa: E741
    # --- coverage map (paper, "The camera coverage map") ---
    dt_stamp_s: float = _p(1.0, "Δt", "s", "length of one coverage time step k = ⌊t/Δt⌋ ∈ 1…255")
    occlude_footprint: bool = _p(
        True, "—", "—", "clip the stamped footprint to cells in line of sight in the SLAM map"
    )
    # --- next camera point (paper eq. argmin; Ganganath et al. 2016) ---
    lam: float = _p(
        0.3, "λ", "—", "0…1: weight of pure staleness vs staleness × proximity (1: all agree)"
    )
    sigma1: float = _p(0.4, "σ1", "1/m", "proximity decay with distance to own camera centre")
    sigma2: float = _p(0.3, "σ2", "1/m", "proximity decay with distance to the previous target")
    geodesic: bool = _p(
        True, "—", "—", "measure σ1's distance through known free space, not straight line"
    )
    free_threshold: int = _p(180, "—", "0…255", "SLAM cell value ≥ this: the map believes free")
    occupied_threshold: int = _p(
        115, "—", "0…255", "SLAM cell value ≤ this: the map believes a wall (127: unknown)"
    )
    unseen_first: bool = _p(
        True,
        "—",
        "—",
        "while never-seen candidates or a frontier remain, choose among those only",
    )
    share_by_distance: bool = _p(
        True,
        "—",
        "—",
        "exploring, prefer candidates nearer this UAV than any placed neighbour",
    )
    frontier_fallback: bool = _p(
        True,
        "—",
        "—",
        "candidates bordering unexplored map count as never seen (without unseen_first: "
        "once no never-seen candidate is left)",
    )
    frontier_wall_clear_m: float = _p(
        0.2, "—", "m", "an unexplored cell lies farther than this from cells the map holds walls"
    )
    frontier_min_unexplored: int = _p(
        8, "—", "cells", "unexplored cells in a frontier cell's 5 × 5 square, at least"
    )
    frontier_done_m: float = _p(
        0.5, "—", "m", "radius around a reached frontier point not chosen as frontier again"
    )
    inflate_m: float = _p(0.25, "—", "m", "obstacle inflation (UAV radius + margin) for planning")
    snap_m: float = _p(0.5, "—", "m", "max distance to snap a start/goal onto traversable space")
    squeeze_inflate_m: float = _p(
        0.2,
        "—",
        "m",
        "nothing left to explore: the inflation through which a frontier beyond a narrow "
        "door is sought and flown to (≥ inflate_m: off)",
    )
    squeeze_after_s: float = _p(
        20.0, "—", "s", "a UAV squeezes once it has found nothing to explore this long"
    )
    squeeze_retry_s: float = _p(
        5.0, "—", "s", "a look for a narrow door that found none is not made again this soon"
    )
    forget_retry_s: float = _p(
        60.0,
        "—",
        "s",
        "nothing left to explore: a UAV forgets the targets it gave up on and the frontiers it "
        "looked at, at most this often (0: never)",
    )
    grey_clear_m: float = _p(
        0.2, "—", "m", "paths and sight lines keep this far from thin grey cells where they can"
    )
    grey_cost: float = _p(2.0, "—", "—", "cost factor of a path step within grey_clear_m of them")
    retarget_timeout_s: float = _p(
        25.0, "—", "s", "give up a camera point not reached in this time (then excluded)"
    )
    exclude_radius_m: float = _p(0.3, "—", "m", "radius excluded around a given-up camera point")
    # --- position and heading laws (paper eqs. modified, utheta) ---
    k_c: float = _p(0.4, "k_c", "m/s", "position law gain (S_x bounds the speed it asks)")
    k_s: float = _p(1.5, "k_s", "1/rad", "sech² width: translation fades as |e_θ| grows")
    k_t: float = _p(6.0, "k_t", "1/m", "tanh slope: speed ramps down within ~1/k_t of target")
    k_theta: float = _p(0.9, "k_θ", "rad/s", "heading law gain (√2·k_θ at e_θ = π, S_θ bounds it)")
    s_x: float = _p(0.3, "S_x", "m/s", "saturation of the commanded planar speed ‖u‖")
    s_theta: float = _p(1.0, "S_θ", "rad/s", "saturation of the commanded yaw rate |u_θ|")
    near_guard: bool = _p(
        True, "—", "—", "target within r_c of the body: face it and back off (see control)"
    )
    # --- SLAM-friendly rotation ---
    yaw_mode: YawMode = field(
        default="scan_turn",
        metadata={"symbol": "—", "unit": "—", "meaning": "off | sweep (steady bias) | scan_turn"},
    )
    sweep_rate_rad_s: float = _p(0.3, "—", "rad/s", "steady yaw bias added in sweep mode")
    scan_turn_rad: float = _p(
        0.5 * math.pi, "—", "rad", "in-place turn at a new target (π/2: the 4 beams see all round)"
    )
    scan_turn_rate_rad_s: float = _p(0.8, "—", "rad/s", "yaw rate of the scan turn")
    scan_interval_s: float = _p(
        60.0, "—", "s", "a new target starts a scan turn if the last began this long ago"
    )
    # --- collision avoidance (paper, section "Collision avoidance") ---
    lrf_threshold_m: float = _p(0.35, "—", "m", "move away from an LRF return closer than this")
    lrf_gain: float = _p(1.5, "—", "1/s", "LRF push speed per metre of intrusion")
    wall_memory_threshold: int = _p(
        90, "—", "0…255", "a cell the SLAM map once held at or below this is remembered as a wall"
    )
    wall_release: int = _p(
        200,
        "—",
        "0…255",
        "a remembered wall is planned around while the map holds it below this (0: off)",
    )
    wall_guard_m: float = _p(
        0.15,
        "—",
        "m",
        "a remembered wall closer than this acts as a beam (0: off; see agent.avoidance)",
    )
    agent_radius_m: float = _p(0.8, "—", "m", "inter-agent potential field radius")
    agent_gain: float = _p(1.0, "—", "1/s", "inter-agent push speed per metre of intrusion")
    agent_swirl: float = _p(0.3, "—", "—", "tangential share of the push (breaks head-on deadlock)")


def params_table_markdown(params: ExplorationParams | None = None) -> str:
    """The README table of `ExplorationParams` (defaults, or the values of ``params``)."""
    p = params if params is not None else ExplorationParams()
    rows = [
        "| parameter | symbol | value | unit | meaning |",
        "|---|---|---|---|---|",
    ]
    for f in fields(p):
        md = f.metadata
        v = getattr(p, f.name)
        value = f"{v:.4g}" if isinstance(v, float) else str(v)
        cells = [f"`{f.name}`", md["symbol"], value, md["unit"], md["meaning"]]
        rows.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    return "\n".join(rows) + "\n"
