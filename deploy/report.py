"""report.png: the paper's figures 3 and 4 for one run, drawn with matplotlib (Agg).

Layout (``ncols = 1 + min(N, 4)`` columns, two rows per group of four agents):

- left column, top: the world (true walls, every UAV's true path, start ● and end ■);
- left column, bottom: coverage against time, one curve per agent in its colour, plus the
  ground-truth union when given (figure 4, bottom right);
- per agent, top: its SLAM map n_i as a grey heatmap (0 occupied = black, 127 unknown = grey,
  255 free = white) in its map frame [m], with its estimated path, black circle at the start
  and black square at the end (figure 3), and the true walls expressed in its map frame
  drawn faintly for comparison;
- per agent, bottom: its coverage map m_i (0 never seen = blank, time step 1…255 = viridis).

Grids are ``uint8[row, col]``; cell (r, c) has its centre at x = (c − size/2 + 0.5)·cell_m,
y = (r − size/2 + 0.5)·cell_m in the agent's map frame, so the image is drawn with
``origin="lower"`` (row index grows with y). matplotlib is imported inside `write_report`
so importing this module (e.g. for `AGENT_COLOURS`) stays cheap.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: One RGB colour per agent id (cycled): blue, red, grey as in the paper, then tab10.
AGENT_COLOURS: tuple[tuple[int, int, int], ...] = (
    (31, 119, 180),
    (214, 39, 40),
    (127, 127, 127),
    (44, 160, 44),
    (255, 127, 14),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (188, 189, 34),
    (23, 190, 207),
)

#: Figure geometry: inches per panel and dots per inch (report size follows from them).
PANEL_IN = 3.6
DPI = 100
MAX_AGENTS_PER_ROW = 4
#: agents with map panels of their own; a larger swarm's other maps are in the recording
#: (128 panels would take seconds to draw and be too small to read)
MAX_AGENT_PANELS = 8


def agent_colour(i: int) -> tuple[int, int, int]:
    """The RGB colour (0…255) of agent ``i``."""
    return AGENT_COLOURS[i % len(AGENT_COLOURS)]


def report_size_px(n_agents: int) -> tuple[int, int]:
    """(width, height) in pixels of the report for ``n_agents`` agents."""
    ncols, nrows = _grid_shape(n_agents)
    return round(ncols * PANEL_IN * DPI), round(nrows * PANEL_IN * DPI)


def world_to_map(points_xy: FloatArray, start: FloatArray) -> FloatArray:
    """Express world points ``(..., 2)`` [m] in the map frame of an agent started at ``start``.

    The map frame has its origin at the start pose (x, y, yaw [rad]) and its x axis along the
    start heading: p_map = R(−yaw) (p_world − (x, y)).
    """
    x0, y0, yaw = float(start[0]), float(start[1]), float(start[2])
    c, s = math.cos(yaw), math.sin(yaw)
    d = np.asarray(points_xy, dtype=np.float64) - np.array([x0, y0])
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)


def walls_in_map_frame(walls: FloatArray, start: FloatArray) -> FloatArray:
    """True walls ``(M, 4)`` [m] expressed in the map frame of an agent started at ``start``."""
    w = np.asarray(walls, dtype=np.float64).reshape(-1, 2, 2)
    return world_to_map(w, start).reshape(-1, 4)


def _grid_shape(n_agents: int) -> tuple[int, int]:
    n_agents = min(n_agents, MAX_AGENT_PANELS)
    per_row = max(1, min(n_agents, MAX_AGENTS_PER_ROW))
    groups = max(1, math.ceil(n_agents / per_row))
    return 1 + per_row, 2 * groups


def _fmt(v: object) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        if not math.isfinite(v):
            return str(v)
        return f"{v:.3g}"
    return str(v)


def _title(world_name: str, seed: int, metrics: Mapping[str, Any]) -> str:
    head = f"{world_name} · seed {seed}"
    parts = [f"{k} {_fmt(v)}" for k, v in metrics.items()]
    lines, line = [head], ""
    for p in parts:
        if line and len(line) + len(p) > 110:
            lines.append(line)
            line = ""
        line = f"{line} · {p}" if line else p
    if line:
        lines.append(line)
    return "\n".join(lines)


def _polyline(segments: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``(M, 4)`` segments as one line's x and y, NaN between segments: one artist for all
    walls in a panel (``warehouse``'s 59 walls in 17 panels were ~1,000 artists: 0.3 s of a
    64-UAV report's 1.5 s)."""
    seg = np.asarray(segments, dtype=np.float64).reshape(-1, 4)
    xs = np.full((len(seg), 3), np.nan)
    ys = np.full((len(seg), 3), np.nan)
    xs[:, 0], xs[:, 1] = seg[:, 0], seg[:, 2]
    ys[:, 0], ys[:, 1] = seg[:, 1], seg[:, 3]
    return xs.reshape(-1), ys.reshape(-1)


def _rgb(i: int) -> tuple[float, float, float]:
    r, g, b = agent_colour(i)
    return r / 255.0, g / 255.0, b / 255.0


def write_report(
    path: Path,
    *,
    world_name: str,
    seed: int,
    walls: FloatArray,
    starts: FloatArray,
    agents: Sequence[Mapping[str, Any]],
    map_size: int = 100,
    cell_m: float = 0.1,
    coverage_truth: Sequence[Sequence[float]] | None = None,
    metrics: Mapping[str, Any] | None = None,
) -> None:
    """Draw the run's figures 3 and 4 into ``path`` (PNG).

    Args:
        path: output file (``report.png``).
        world_name, seed: shown in the title.
        walls: ``(M, 4)`` true wall segments [m], world frame.
        starts: ``(N, 3)`` start poses (x [m], y [m], yaw [rad]), world frame.
        agents: one mapping per agent with keys ``id``, ``slam_map`` (uint8 grid or None),
            ``coverage_map`` (uint8 grid or None), ``path_map`` ((T, 3) estimated poses in its
            map frame, may be empty), ``path_true`` ((T, 3) true world poses),
            ``coverage_series`` ([[t_s, fraction], ...]) and optionally ``metrics``.
        map_size, cell_m: grid shape and cell side [m] (extent of the map images).
        coverage_truth: optional ground-truth union coverage series [[t_s, fraction], ...].
        metrics: key figures for the title (None values shown as "–").
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    walls = np.asarray(walls, dtype=np.float64).reshape(-1, 4)
    starts = np.asarray(starts, dtype=np.float64).reshape(-1, 3)
    n = len(agents)
    ncols, nrows = _grid_shape(n)
    per_row = ncols - 1
    fig = Figure(figsize=(ncols * PANEL_IN, nrows * PANEL_IN), dpi=DPI)
    FigureCanvasAgg(fig)
    gs = fig.add_gridspec(nrows, ncols, left=0.04, right=0.94, bottom=0.06, top=0.86)
    fig.suptitle(_title(world_name, seed, metrics or {}), fontsize=11)
    half = map_size * cell_m / 2.0
    extent = (-half, half, -half, half)

    # 1. The world: true walls and true paths.
    ax_w = fig.add_subplot(gs[0 : nrows // 2, 0])
    ax_w.plot(*_polyline(walls), color="black", lw=1.0)
    paths: list[FloatArray] = []
    colours: list[tuple[float, float, float]] = []
    for a in agents:
        i = int(a["id"])
        p = np.asarray(a.get("path_true", ()), dtype=np.float64).reshape(-1, 3)
        if len(p) == 0 and i < len(starts):
            p = starts[i : i + 1]
        if len(p):
            if n <= MAX_AGENT_PANELS:  # one line each, for the legend
                ax_w.plot(p[:, 0], p[:, 1], color=_rgb(i), lw=1.2, label=f"UAV {i}")
            paths.append(p[:, :2])
            colours.append(_rgb(i))
    if paths:
        if n > MAX_AGENT_PANELS:  # one artist for the whole swarm
            from matplotlib.collections import LineCollection

            ax_w.add_collection(LineCollection(paths, colors=colours, linewidths=1.2))
            ax_w.autoscale_view()
        ends = np.array([[q[0], q[-1]] for q in paths])  # (K, 2 ends, 2)
        ax_w.plot(ends[:, 0, 0], ends[:, 0, 1], "o", color="black", ms=5, ls="none")
        ax_w.plot(ends[:, 1, 0], ends[:, 1, 1], "s", color="black", ms=5, ls="none")
    ax_w.set_aspect("equal")
    ax_w.set_title("truth (world frame)", fontsize=9)
    ax_w.tick_params(labelsize=7)
    if 0 < n <= MAX_AGENT_PANELS:
        ax_w.legend(fontsize=7, loc="best")

    # 2. Coverage against time.
    ax_c = fig.add_subplot(gs[nrows // 2 :, 0])
    for a in agents:
        s = np.asarray(a.get("coverage_series", ()), dtype=np.float64).reshape(-1, 2)
        if len(s):
            ax_c.plot(s[:, 0], 100.0 * s[:, 1], color=_rgb(int(a["id"])), lw=1.2)
    if coverage_truth is not None and len(coverage_truth):
        s = np.asarray(coverage_truth, dtype=np.float64).reshape(-1, 2)
        ax_c.plot(s[:, 0], 100.0 * s[:, 1], color="black", lw=1.5, ls="--", label="truth")
        ax_c.legend(fontsize=7, loc="lower right")
    ax_c.set_xlabel("time [s]", fontsize=8)
    ax_c.set_ylabel("coverage [%]", fontsize=8)
    ax_c.set_ylim(0.0, 100.0)
    ax_c.grid(alpha=0.3)
    ax_c.tick_params(labelsize=7)
    ax_c.set_title("coverage", fontsize=9)

    # 3. Per agent: SLAM map with path (figure 3) and coverage map (figure 4).
    map_im: Any = None
    cov_im: Any = None
    if n > MAX_AGENT_PANELS:
        fig.text(
            0.5,
            0.895,
            f"maps of the first {MAX_AGENT_PANELS} of {n} UAVs; all of them are in the recording",
            ha="center",
            fontsize=8,
        )
    for k, a in enumerate(agents[:MAX_AGENT_PANELS]):
        i = int(a["id"])
        row, col = 2 * (k // per_row), 1 + k % per_row
        ax_m = fig.add_subplot(gs[row, col])
        ax_v = fig.add_subplot(gs[row + 1, col])
        true_walls = walls_in_map_frame(walls, starts[i]) if i < len(starts) else walls[:0]
        slam = a.get("slam_map")
        if slam is not None:
            map_im = ax_m.imshow(
                np.asarray(slam), cmap="gray", vmin=0, vmax=255, origin="lower", extent=extent
            )
        else:
            ax_m.text(0.5, 0.5, "no SLAM map", ha="center", va="center", transform=ax_m.transAxes)
        cov = a.get("coverage_map")
        if cov is not None:
            c = np.ma.masked_equal(np.asarray(cov), 0)
            cov_im = ax_v.imshow(c, cmap="viridis", vmin=1, vmax=255, origin="lower", extent=extent)
        else:
            ax_v.text(
                0.5, 0.5, "no coverage map", ha="center", va="center", transform=ax_v.transAxes
            )
        p = np.asarray(a.get("path_map", ()), dtype=np.float64).reshape(-1, 3)
        for ax in (ax_m, ax_v):
            if len(true_walls):
                ax.plot(*_polyline(true_walls), color="tab:cyan", lw=0.6, alpha=0.5)
            if len(p):
                ax.plot(p[:, 0], p[:, 1], color=_rgb(i), lw=1.2)
                ax.plot(p[0, 0], p[0, 1], "o", color="black", ms=5)
                ax.plot(p[-1, 0], p[-1, 1], "s", color="black", ms=5)
            ax.set_xlim(-half, half)
            ax.set_ylim(-half, half)
            ax.set_aspect("equal")
            ax.tick_params(labelsize=7)
            # three ticks an axis: matplotlib builds every tick as four artists, and the map
            # panels' ticks were a third of the drawing (0.43 -> 0.37 s for three UAVs)
            ax.xaxis.set_major_locator(MaxNLocator(3))
            ax.yaxis.set_major_locator(MaxNLocator(3))
        ax_m.set_title(f"UAV {i}: SLAM map (map frame)", fontsize=9, color=_rgb(i))
        ax_v.set_title(f"UAV {i}: coverage map", fontsize=9, color=_rgb(i))

    # 4. Colour scales, at the right edge of the first map row and coverage row.
    h = (0.86 - 0.06) / nrows
    for im, row, label in (
        (map_im, 0, "SLAM cell: 0 occupied · 127 unknown · 255 free"),
        (cov_im, 1, "coverage: time step k (blank = never seen)"),
    ):
        if im is not None:
            cax = fig.add_axes((0.955, 0.86 - (row + 1) * h + 0.1 * h, 0.008, 0.75 * h))
            bar = fig.colorbar(im, cax=cax)
            bar.set_label(label, fontsize=7)
            bar.ax.tick_params(labelsize=6)

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # zlib level 1: a fifth of the default's encoding time (~0.1 s of the run's shut-down)
    fig.savefig(path, dpi=DPI, pil_kwargs={"compress_level": 1})
