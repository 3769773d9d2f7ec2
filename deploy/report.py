"""report.png and report.svg: the paper's figures 3 and 4 for one run, drawn with matplotlib
(Agg), as a picture and as a vector drawing (its labels as SVG text, in DejaVu Sans, or the
viewer's sans-serif font where that is missing).

Layout (``ncols = 1 + min(N, 4)`` columns, the first `LEFT_SHARE` panels wide; two rows per
group of four agents; a strip at the bottom explains the markers):

- left column, top: the world (true walls, every UAV's true path, start ● and end ■);
- left column, bottom: the ground-truth coverage against time, t50 and t90 marked (figure 4);
- per agent, top: its SLAM map n_i as a grey heatmap (0 occupied = black, 127 unknown = grey,
  255 free = white) in its map frame [m], with its estimated path, black circle at the start
  and black square at the end (figure 3), and the true walls expressed in its map frame
  drawn faintly for comparison;
- per agent, bottom: its coverage map m_i, each cell coloured by when it was last seen
  [s] (k·Δt for time step k; blank: never seen).

Map panels are cropped to the building (its walls and the path, in the map frame). Grids are
``uint8[row, col]``; cell (r, c) has its centre at x = (c − size/2 + 0.5)·cell_m,
y = (r − size/2 + 0.5)·cell_m in the agent's map frame, so the image is drawn with
``origin="lower"`` (row index grows with y). matplotlib is imported inside `write_report`
so importing this module (e.g. for `agent_colour`) stays cheap.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from protocol.geometry import in_frame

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
#: the left column (the world, the coverage curve) is this many panels wide
LEFT_SHARE = 1.5
#: the strip at the bottom for the legend of the markers [in]
LEGEND_IN = 0.45
#: a cropped map panel shows this much beyond the building and the path [m]
CROP_MARGIN_M = 0.4
MAX_AGENTS_PER_ROW = 4
#: agents with map panels of their own; a larger swarm's other maps are in the recording
#: (128 panels would take seconds to draw and be too small to read)
MAX_AGENT_PANELS = 8


def agent_colour(i: int) -> tuple[int, int, int]:
    """The RGB colour (0…255) of agent ``i``."""
    return AGENT_COLOURS[i % len(AGENT_COLOURS)]


def walls_in_map_frame(walls: FloatArray, origin: FloatArray) -> FloatArray:
    """True walls ``(M, 4)`` [m] expressed in a map frame whose origin is the world pose
    ``origin`` (x, y [m], yaw [rad])."""
    w = np.asarray(walls, dtype=np.float64).reshape(-1, 2, 2)
    out: FloatArray = in_frame(origin, w).reshape(-1, 4)
    return out


def grid_shape(n_agents: int) -> tuple[int, int]:
    """(columns, rows) of panels of the report for ``n_agents`` agents."""
    n_agents = min(n_agents, MAX_AGENT_PANELS)
    per_row = max(1, min(n_agents, MAX_AGENTS_PER_ROW))
    groups = max(1, math.ceil(n_agents / per_row))
    return 1 + per_row, 2 * groups


def figure_size_in(n_agents: int) -> tuple[float, float]:
    """(width, height) of the report [in]: the left column is `LEFT_SHARE` panels wide."""
    ncols, nrows = grid_shape(n_agents)
    return (LEFT_SHARE + ncols - 1) * PANEL_IN, nrows * PANEL_IN + LEGEND_IN


def _title(data: ReportData) -> str:
    """Two lines: what was flown, then the key figures (``metrics``: label → value)."""
    n = len(data.agents)
    parts = [data.world_name, f"{n} UAVs"]
    if data.coverage_truth:
        parts.append(f"{float(data.coverage_truth[-1][0]):g} s")
    head = " · ".join([*parts, f"seed {data.seed}"])
    if n > MAX_AGENT_PANELS:
        head += f" (maps of the first {MAX_AGENT_PANELS}; all in the recording)"
    return head + "\n" + " · ".join(f"{k} {_fmt(v)}" for k, v in data.metrics.items())


def _fmt(v: object) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.3g}" if math.isfinite(v) else str(v)
    return str(v)


def _polyline(segments: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``(M, 4)`` segments as one line's x and y, NaN between segments: one artist for all
    walls in a panel (an artist costs drawing time)."""
    seg = np.asarray(segments, dtype=np.float64).reshape(-1, 4)
    xs = np.full((len(seg), 3), np.nan)
    ys = np.full((len(seg), 3), np.nan)
    xs[:, 0], xs[:, 1] = seg[:, 0], seg[:, 2]
    ys[:, 0], ys[:, 1] = seg[:, 1], seg[:, 3]
    return xs.reshape(-1), ys.reshape(-1)


def _rgb(i: int) -> tuple[float, float, float]:
    r, g, b = agent_colour(i)
    return r / 255.0, g / 255.0, b / 255.0


@dataclass(frozen=True)
class AgentPanel:
    """One agent's maps and paths, as its two panels draw them."""

    id: int
    slam_map: NDArray[np.uint8] | None  # uint8 grid, or None before its first map
    coverage_map: NDArray[np.uint8] | None
    path_map: FloatArray  # (T, 3) estimated poses in its map frame, may be empty
    path_true: FloatArray  # (T, 3) true poses, world frame, may be empty


@dataclass(frozen=True)
class ReportData:
    """Everything `write_report` draws."""

    world_name: str  # in the title, with the seed
    seed: int
    walls: FloatArray  # (M, 4) true wall segments [m], world frame
    map_origins: FloatArray  # (N, 3) each map frame's origin (x, y [m], yaw [rad]), world
    agents: Sequence[AgentPanel]
    map_size: int = 100  # cells of a map's side
    cell_m: float = 0.1  # side of a map cell [m]
    coverage_truth: Sequence[Sequence[float]] = ()  # ground-truth [[t_s, fraction], ...]
    metrics: Mapping[str, Any] = field(default_factory=dict)  # title figures: label → value
    t50_s: float | None = None  # when the coverage reached one half [s], marked on its curve
    t90_s: float | None = None  # and nine tenths
    stamp_s: float = 1.0  # a coverage map's time step Δt [s]: cell value k is k·Δt seconds


def write_report(path: Path, data: ReportData) -> None:
    """Draw the run's figures 3 and 4 into ``path`` (PNG) and beside it as SVG (vector, for
    a paper: the same name with ``.svg``)."""
    from matplotlib import rc_context
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    # 1. the grid: the wide left column (world, coverage), two rows per group of agents
    n = len(data.agents)
    ncols, nrows = grid_shape(n)
    width, height = figure_size_in(n)
    fig = Figure(figsize=(width, height), dpi=DPI)
    FigureCanvasAgg(fig)
    bottom = (LEGEND_IN + 0.35) / height
    gs = fig.add_gridspec(
        nrows, ncols, width_ratios=[LEFT_SHARE] + [1.0] * (ncols - 1), left=0.045,
        right=0.93, bottom=bottom, top=0.86, wspace=0.3, hspace=0.35,
    )  # fmt: skip
    fig.suptitle(_title(data), fontsize=11)
    # 2. the left column, then each agent's two panels
    _draw_world(fig.add_subplot(gs[0 : nrows // 2, 0]), data)
    _draw_coverage(fig.add_subplot(gs[nrows // 2 :, 0]), data)
    map_im: Any = None
    cov_im: Any = None
    per_row = ncols - 1
    for k, a in enumerate(data.agents[:MAX_AGENT_PANELS]):
        row, col = 2 * (k // per_row), 1 + k % per_row
        m, c = _draw_agent(
            fig.add_subplot(gs[row, col]), fig.add_subplot(gs[row + 1, col]), a, data
        )
        map_im = m if m is not None else map_im
        cov_im = c if c is not None else cov_im
    # 3. the colour bars and the markers' legend
    _draw_colour_bars(fig, gs, map_im, cov_im)
    _draw_legend(fig)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # zlib level 1: a fifth of the default's encoding time
    fig.savefig(path, dpi=DPI, pil_kwargs={"compress_level": 1})
    # the text as text, which an editor can change (and a third faster than glyph outlines)
    with rc_context({"svg.fonttype": "none"}):
        fig.savefig(path.with_suffix(".svg"), format="svg")


def _draw_world(ax: Any, data: ReportData) -> None:
    """The world: true walls and every UAV's true path, start ● and end ■."""
    n = len(data.agents)
    walls = np.asarray(data.walls, dtype=np.float64).reshape(-1, 4)
    origins = np.asarray(data.map_origins, dtype=np.float64).reshape(-1, 3)
    ax.plot(*_polyline(walls), color="black", lw=1.0)
    paths: list[FloatArray] = []
    colours: list[tuple[float, float, float]] = []
    for a in data.agents:
        p = np.asarray(a.path_true, dtype=np.float64).reshape(-1, 3)
        if len(p) == 0 and a.id < len(origins):
            p = origins[a.id : a.id + 1]
        if len(p):
            if n <= MAX_AGENT_PANELS:  # one line each, for the legend
                ax.plot(p[:, 0], p[:, 1], color=_rgb(a.id), lw=1.2, label=f"UAV {a.id}")
            paths.append(p[:, :2])
            colours.append(_rgb(a.id))
    if paths:
        if n > MAX_AGENT_PANELS:  # one artist for the whole swarm
            from matplotlib.collections import LineCollection

            ax.add_collection(LineCollection(paths, colors=colours, linewidths=1.2))
            ax.autoscale_view()
        ends = np.array([[q[0], q[-1]] for q in paths])  # (K, 2 ends, 2)
        ax.plot(ends[:, 0, 0], ends[:, 0, 1], "o", color="black", ms=5, ls="none")
        ax.plot(ends[:, 1, 0], ends[:, 1, 1], "s", color="black", ms=5, ls="none")
    ax.set_aspect("equal")
    ax.set_title("true paths (world frame)", fontsize=9)
    ax.set_xlabel("x [m]", fontsize=8)
    ax.set_ylabel("y [m]", fontsize=8)
    ax.tick_params(labelsize=7)
    if 0 < n <= MAX_AGENT_PANELS:  # below the plan, never over it
        ax.legend(
            fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=min(n, 4),
            frameon=False, handlelength=1.5,
        )  # fmt: skip


def _draw_coverage(ax: Any, data: ReportData) -> None:
    """The ground-truth coverage against time, its t50 and t90 marked."""
    if len(data.coverage_truth):
        s = np.asarray(data.coverage_truth, dtype=np.float64).reshape(-1, 2)
        ax.plot(s[:, 0], 100.0 * s[:, 1], color="black", lw=1.5, label="swarm (truth)")
        ax.set_xlim(0.0, max(float(s[-1, 0]), 1e-3))
    right = max(float(data.coverage_truth[-1][0]), 1e-3) if data.coverage_truth else 1.0
    for level, t in ((50.0, data.t50_s), (90.0, data.t90_s)):
        if t is None:
            continue
        ax.plot([t, t], [0.0, level], color="tab:red", lw=0.8, ls=":")
        ax.plot([t], [level], "o", color="tab:red", ms=4)
        # off the rising curve: above-left of a late point, below-right of an early one
        late = t > 0.7 * right
        ax.annotate(
            f"t{level:.0f} = {t:g} s", (t, level), xytext=(-5, 3) if late else (5, -10),
            textcoords="offset points", fontsize=7, color="tab:red",
            ha="right" if late else "left",
        )  # fmt: skip
    ax.set_xlabel("time [s]", fontsize=8)
    ax.set_ylabel("area covered [% of free area]", fontsize=8)
    ax.set_ylim(0.0, 100.0)
    ax.grid(alpha=0.3)
    ax.tick_params(labelsize=7)
    ax.set_title("coverage", fontsize=9)
    if len(data.coverage_truth):
        ax.legend(fontsize=7, loc="lower right")


def _draw_agent(ax_m: Any, ax_v: Any, a: AgentPanel, data: ReportData) -> tuple[Any, Any]:
    """Agent ``a``'s SLAM map with its path (figure 3) and its coverage map (figure 4), the
    true walls faint in its map frame, cropped to the building; returns the two images
    (None where no map)."""
    half = data.map_size * data.cell_m / 2.0
    extent = (-half, half, -half, half)
    map_im = cov_im = None
    if a.slam_map is not None:
        map_im = ax_m.imshow(
            np.asarray(a.slam_map), cmap="gray", vmin=0, vmax=255, origin="lower", extent=extent
        )
    else:
        ax_m.text(0.5, 0.5, "no SLAM map", ha="center", va="center", transform=ax_m.transAxes)
    if a.coverage_map is not None:
        c = np.ma.masked_equal(np.asarray(a.coverage_map), 0) * data.stamp_s
        top = max(_mission_s(data), 2.0 * data.stamp_s)
        cov_im = ax_v.imshow(
            c, cmap="viridis", vmin=data.stamp_s, vmax=top, origin="lower", extent=extent
        )
    else:
        ax_v.text(0.5, 0.5, "no coverage map", ha="center", va="center", transform=ax_v.transAxes)
    walls = np.asarray(data.walls, dtype=np.float64).reshape(-1, 4)
    origins = np.asarray(data.map_origins, dtype=np.float64).reshape(-1, 3)
    true_walls = walls_in_map_frame(walls, origins[a.id]) if a.id < len(origins) else walls[:0]
    p = np.asarray(a.path_map, dtype=np.float64).reshape(-1, 3)
    box = _crop(true_walls, p, half)
    for ax in (ax_m, ax_v):
        if len(true_walls):
            ax.plot(*_polyline(true_walls), color="tab:cyan", lw=0.6, alpha=0.6)
        if len(p):
            ax.plot(p[:, 0], p[:, 1], color=_rgb(a.id), lw=1.2)
            ax.plot(p[0, 0], p[0, 1], "o", color="black", ms=5)
            ax.plot(p[-1, 0], p[-1, 1], "s", color="black", ms=5)
        _map_axes(ax, box)
    ax_m.set_title(f"UAV {a.id}: SLAM map (its map frame)", fontsize=9, color=_rgb(a.id))
    ax_v.set_title(f"UAV {a.id}: coverage map", fontsize=9, color=_rgb(a.id))
    return map_im, cov_im


def _mission_s(data: ReportData) -> float:
    """The mission's length [s] (the last coverage sample), at most the last time step."""
    last = float(data.coverage_truth[-1][0]) if data.coverage_truth else 0.0
    return min(last, 255.0 * data.stamp_s)


def _crop(true_walls: FloatArray, path: FloatArray, half: float) -> tuple[float, ...]:
    """(x0, x1, y0, y1) [m] of a map panel: the building and the path, with a margin, within
    the map's square; the whole square without either."""
    pts = [true_walls.reshape(-1, 2), path[:, :2]]
    xy = np.vstack([q for q in pts if len(q)]) if any(len(q) for q in pts) else None
    if xy is None:
        return (-half, half, -half, half)
    lo = np.maximum(xy.min(axis=0) - CROP_MARGIN_M, -half)
    hi = np.minimum(xy.max(axis=0) + CROP_MARGIN_M, half)
    return (float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]))


def _map_axes(ax: Any, box: tuple[float, ...]) -> None:
    """A map panel's extent, units and ticks (few: each tick is four artists)."""
    from matplotlib.ticker import MaxNLocator

    ax.set_xlim(box[0], box[1])
    ax.set_ylim(box[2], box[3])
    ax.set_aspect("equal")
    ax.tick_params(labelsize=7)
    ax.set_xlabel("x [m]", fontsize=7, labelpad=1)
    ax.set_ylabel("y [m]", fontsize=7, labelpad=1)
    ax.xaxis.set_major_locator(MaxNLocator(4))
    ax.yaxis.set_major_locator(MaxNLocator(4))


def _draw_colour_bars(fig: Any, gs: Any, map_im: Any, cov_im: Any) -> None:
    """Colour scales at the right edge of the first map row and the first coverage row."""
    for im, row, label in (
        (map_im, 0, "SLAM cell: 0 occupied · 127 unknown · 255 free"),
        (cov_im, 1, "coverage map: last seen at [s] (blank: never seen)"),
    ):
        if im is not None:
            box = gs[row, -1].get_position(fig)
            cax = fig.add_axes((0.945, box.y0 + 0.1 * box.height, 0.008, 0.8 * box.height))
            bar = fig.colorbar(im, cax=cax)
            bar.set_label(label, fontsize=7)
            bar.ax.tick_params(labelsize=6)


def _draw_legend(fig: Any) -> None:
    """What the markers and lines mean, in a strip along the bottom."""
    from matplotlib.lines import Line2D

    handles = [
        Line2D([], [], marker="o", color="black", ls="none", ms=5, label="start"),
        Line2D([], [], marker="s", color="black", ls="none", ms=5, label="end"),
        Line2D([], [], color="0.35", lw=1.2, label="path: true (world) or estimated (maps)"),
        Line2D([], [], color="tab:cyan", lw=0.8, alpha=0.6, label="true walls in the map frame"),
        Line2D([], [], marker="o", color="tab:red", ls=":", ms=4, label="t50, t90: coverage times"),
    ]
    fig.legend(
        handles=handles, loc="lower center", ncol=len(handles), fontsize=8, frameon=False,
        bbox_to_anchor=(0.5, 0.0),
    )  # fmt: skip
