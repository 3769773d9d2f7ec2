"""The layout of the monitor's Rerun recording: its entity paths, its static scene and its
blueprint (what `deploy.recording.Recorder` fills in over time).

Timelines: ``tick`` (sequence, one per simulation step) and ``sim_time`` (duration, s).

Entity paths (all positions in metres):

======================================  ======================================================
``world``                               static y-flip (see *Frames*); parent of the world truth
``world/walls``                         static LineStrips2D, the true walls
``world/starts``                        static Points2D, the start poses, labelled by id
``world/uav/{i}``                       Points2D, UAV i's true position (grey once dead)
``world/uav/{i}/footprint``             LineStrips2D, its camera footprint (closed rectangle)
``world/uav/{i}/trail``                 LineStrips2D, its true trajectory so far
``agent``                               static AnnotationContext: the coverage maps' colours
``agent/{i}``                           static y-flip; agent i's map frame (its start shifted)
``agent/{i}/map``                       Image (L), its SLAM map: 0 occupied … 255 free
``agent/{i}/coverage``                  SegmentationImage, its coverage map as class ids: 0
                                        clear, 1…255 viridis (`coverage_annotations`)
``agent/{i}/pose``                      Arrows2D, its own pose estimate (arrow = heading)
``agent/{i}/path``                      LineStrips2D, its estimated trajectory so far
``agent/{i}/others``                    Arrows2D, where it believes the others are (labelled)
``agent/{i}/start``                     static Points2D, its start (``map_offset`` in its map)
``agent/{i}/true_walls``                static LineStrips2D, the true walls in its map frame
``series/{key}``                        Scalars, one per key given to `Recorder.log_scalars`
                                        (names and colours of the known ones: `SERIES`)
``legend``                              static TextDocument: how to read the views
======================================  ======================================================

The blueprint (`build_blueprint`): on top, the world view beside the time series (coverage
0–100 %, radio packets, contacts, each on its own axes over the whole mission) and the
legend; below, each agent's SLAM and coverage maps side by side, cropped to the building in
its map frame, four agents a row and, past four, one tab per four agents. Up to four agents,
the coverage plot holds the swarm's line and each agent's; past four, it holds the swarm's
alone and each tab has its four agents' lines (and the swarm's) in a plot beside their maps,
so that no legend outgrows its plot.

Frames: the world frame and each map frame are x right, y up, in metres. Rerun's 2D views
draw y downwards, so ``world`` and ``agent/{i}`` carry a static ``Transform3D(scale=[1,-1,1])``
and the views are rooted at ``/``; data below them is logged in true coordinates. Images sit
in the map frame through a static scale (cell_m) and translation (−size·cell_m/2) on
``agent/{i}/map`` and ``agent/{i}/coverage``: pixel (col c, row r) covers the cell whose centre
is x = (c − size/2 + 0.5)·cell_m, y = (r − size/2 + 0.5)·cell_m.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from numpy.typing import NDArray

from deploy.report import CROP_MARGIN_M, agent_colour, walls_in_map_frame

FloatArray = NDArray[np.float64]
Bounds = tuple[float, float, float, float]  # (xmin, xmax, ymin, ymax) [m]

FLIP = rr.Transform3D(scale=[1.0, -1.0, 1.0])
_WALL_RGBA = (140, 140, 140, 255)  # mid grey: seen on the light and the dark theme
_TRUE_WALL_RGBA = (0, 190, 255, 110)
_BOUNDS_MARGIN_M = 0.5
#: agents whose maps share one row of the layout (a tab each beyond)
AGENTS_PER_TAB = 4
_PERCENT = (0.0, 100.0)  # the coverage plots' y range [%]
#: the known series: entity under ``series/`` -> (legend name, colour)
SERIES: dict[str, tuple[str, tuple[int, int, int, int]]] = {
    "coverage/truth": ("swarm (truth)", (204, 164, 0, 255)),
    "radio/sent": ("sent", (31, 119, 180, 255)),
    "radio/delivered": ("delivered (per receiver)", (44, 160, 44, 255)),
    "radio/dropped": ("dropped", (214, 39, 40, 255)),
    "safety/wall_contacts": ("wall contacts", (255, 127, 14, 255)),
    "safety/uav_contacts": ("UAV contacts", (227, 119, 194, 255)),
}
LEGEND = """\
**World (truth)**: grey lines are the true walls; a coloured dot is a UAV (grey once it is
dead), its rectangle the camera footprint, its line the true path.

**Maps** (each in its UAV's own map frame): grey is the SLAM map (black occupied, white
free, mid-grey unknown); colours are the coverage map (dark: seen early, yellow: seen late;
clear: never seen). Cyan lines are the true walls in that map frame, the arrow is the UAV's
own pose estimate, labelled arrows are where it believes the others are, the black dot its
start.

**Coverage**: the share of the world's free area seen by the swarm (truth) and known to
each UAV (its coverage map, its own and what the others told it); with more than four UAVs,
each UAV's line is in the plot beside its maps.

**Radio**: packets sent, deliveries (one per receiver of a broadcast) and drops, since the
start. **Contacts**: wall and UAV contacts since the start.
"""

#: Anchors of the viridis colour map, interpolated into the coverage look-up table.
_VIRIDIS = np.array(
    [
        [68, 1, 84],
        [72, 40, 120],
        [62, 74, 137],
        [49, 104, 142],
        [38, 130, 142],
        [31, 158, 137],
        [53, 183, 121],
        [109, 205, 89],
        [180, 222, 44],
        [253, 231, 37],
    ],
    dtype=np.float64,
)


@dataclass(frozen=True, eq=False)
class Scene:
    """What the recording shows that does not change over the run."""

    world_name: str  # the recording's name
    walls: FloatArray  # (M, 4) true wall segments [m], world frame
    starts: FloatArray  # (N, 3) start poses (x, y [m], yaw [rad]), world frame
    n_agents: int
    duration_s: float | None = None  # the mission's length: the series' time axis

    def __post_init__(self) -> None:
        object.__setattr__(self, "walls", np.asarray(self.walls, dtype=np.float64).reshape(-1, 4))
        object.__setattr__(self, "starts", np.asarray(self.starts, dtype=np.float64).reshape(-1, 3))
        object.__setattr__(self, "n_agents", int(self.n_agents))


def rgba(i: int) -> tuple[int, int, int, int]:
    """Agent ``i``'s colour, opaque."""
    r, g, b = agent_colour(i)
    return r, g, b, 255


def coverage_lut() -> NDArray[np.uint8]:
    """(256, 4) RGBA look-up table: 0 (never seen) transparent, 1…255 along viridis."""
    x = np.linspace(0.0, 1.0, len(_VIRIDIS))
    q = np.linspace(0.0, 1.0, 255)
    rgb = np.stack([np.interp(q, x, _VIRIDIS[:, k]) for k in range(3)], axis=1)
    lut = np.zeros((256, 4), dtype=np.uint8)
    lut[1:, :3] = np.round(rgb).astype(np.uint8)
    lut[1:, 3] = 255
    return lut


def coverage_annotations() -> rr.AnnotationContext:
    """The coverage map's values as classes: `coverage_lut`'s colour each, and a label that
    says when the cell was last seen (the coverage time step k)."""
    lut = coverage_lut()
    labels = ["never seen", *(f"last seen at step {k}" for k in range(1, 256))]
    return rr.AnnotationContext(
        [rr.AnnotationInfo(id=k, label=labels[k], color=tuple(lut[k])) for k in range(256)]
    )


def camera_footprints(poses: FloatArray, r_c: float, w: float, l_across: float) -> FloatArray:
    """Closed camera-footprint rectangles of ``poses`` (K, 3) → (K, 5, 2) [m], same frame.

    The rectangle is centred r_c ahead of the UAV, w long along the heading and l wide
    across it (the paper's "Model"); the fifth corner repeats the first.
    """
    p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    c, s = np.cos(p[:, 2]), np.sin(p[:, 2])
    u = np.array([0.5, 0.5, -0.5, -0.5, 0.5]) * w  # along the heading
    v = np.array([0.5, -0.5, -0.5, 0.5, 0.5]) * l_across  # across it
    ax = r_c + u  # (5,)
    x = p[:, 0:1] + c[:, None] * ax[None, :] - s[:, None] * v[None, :]
    y = p[:, 1:2] + s[:, None] * ax[None, :] + c[:, None] * v[None, :]
    return np.stack([x, y], axis=-1)


def world_bounds(walls: FloatArray) -> Bounds:
    """The walls' bounding box with a margin (a 10 m square about the origin without walls)."""
    if len(walls):
        xy = np.asarray(walls, dtype=np.float64).reshape(-1, 2)
        lo, hi = xy.min(axis=0), xy.max(axis=0)
    else:
        lo, hi = np.array([-5.0, -5.0]), np.array([5.0, 5.0])
    m = _BOUNDS_MARGIN_M
    return (lo[0] - m, hi[0] + m, lo[1] - m, hi[1] + m)


def build_blueprint(scene: Scene, map_half_m: float) -> rrb.Blueprint:
    """The layout (see the module docstring); ``map_half_m``: half a map's side [m]."""
    xmin, xmax, ymin, ymax = world_bounds(scene.walls)
    world_view = rrb.Spatial2DView(
        name="world (truth)",
        origin="/",
        contents=["+ world/**"],
        visual_bounds=rrb.VisualBounds2D(x_range=[xmin, xmax], y_range=[-ymax, -ymin]),
    )
    d = scene.duration_s
    swarm = ["+ series/coverage/truth"] if scene.n_agents > AGENTS_PER_TAB else []
    side = rrb.Vertical(
        # the legends where rising curves leave room: below them, at the right
        _series("coverage [% of free area]", swarm or ["+ series/coverage/**"], _PERCENT, d),
        _series("radio [packets]", ["+ series/radio/**"], None, d),
        _series("contacts", ["+ series/safety/**"], None, d, "LeftTop"),
        rrb.TextDocumentView(name="how to read", origin="legend"),
        row_shares=[2.0, 1.3, 1.0, 1.2],
    )
    groups = [
        _agent_tab(scene, range(k, min(k + AGENTS_PER_TAB, scene.n_agents)), map_half_m)
        for k in range(0, max(scene.n_agents, 1), AGENTS_PER_TAB)
    ]
    maps = groups[0] if len(groups) == 1 else rrb.Tabs(*groups, active_tab=0)
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(world_view, side, column_shares=[3, 2]),
            maps,
            row_shares=[3, 2],
        ),
        rrb.TimePanel(timeline="sim_time"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.BlueprintPanel(state="collapsed"),
    )


def _series(
    name: str,
    contents: list[str],
    y_range: tuple[float, float] | None,
    duration_s: float | None,
    legend: Literal["LeftTop", "RightBottom"] = "RightBottom",
) -> rrb.TimeSeriesView:
    """A plot of the series ``contents`` (entity path filters) over the whole mission, its
    legend on."""
    end = (
        rrb.TimeRangeBoundary.absolute(seconds=duration_s)
        if duration_s
        else rrb.TimeRangeBoundary.infinite()
    )
    whole = rrb.TimeRange(start=rrb.TimeRangeBoundary.absolute(seconds=0.0), end=end)
    return rrb.TimeSeriesView(
        name=name,
        origin="/",
        contents=contents,
        axis_x=rrb.TimeAxis(view_range=whole, link="Independent"),
        axis_y=rrb.ScalarAxis(range=y_range, zoom_lock=True) if y_range else None,
        plot_legend=rrb.PlotLegend(corner=legend, visible=True),
    )


def _agent_tab(scene: Scene, agents: range, half: float) -> rrb.Container:
    """The maps of ``agents`` (`_agent_row`) and, past `AGENTS_PER_TAB` agents in all, the
    plot of their coverage beside them."""
    which = f"UAVs {agents.start}–{agents.stop - 1}"
    if scene.n_agents <= AGENTS_PER_TAB:
        return _agent_row(scene, agents, half, f"maps: {which}")
    lines = ["+ series/coverage/truth", *[f"+ series/coverage/agent{i}" for i in agents]]
    plot = _series(f"coverage: {which} [%]", lines, _PERCENT, scene.duration_s)
    name = f"maps: {which}"
    return rrb.Horizontal(_agent_row(scene, agents, half), plot, column_shares=[4, 1], name=name)


def _agent_row(scene: Scene, agents: range, half: float, name: str | None = None) -> rrb.Grid:
    """One row: each agent's SLAM map beside its coverage map, cropped to the building."""
    views = []
    for i in agents:
        x0, x1, y0, y1 = map_crop(scene, i, half)
        # views are rooted at "/", where the map frame's y is flipped
        box = rrb.VisualBounds2D(x_range=[x0, x1], y_range=[-y1, -y0])
        # the narrower views of a tab with a coverage plot: no room for "UAV" in the title
        uav = f"UAV {i}" if scene.n_agents <= AGENTS_PER_TAB else f"{i}"
        for image, title in (("map", "SLAM map"), ("coverage", "coverage")):
            views.append(_agent_view(i, image, f"{uav}: {title}", box))
    return rrb.Grid(
        *views,
        grid_columns=max(2, len(views)),
        name=name,
    )


def map_crop(scene: Scene, i: int, half: float) -> Bounds:
    """Agent ``i``'s map view (xmin, xmax, ymin, ymax) [m]: the building in its map frame,
    with a margin, within the map's square."""
    if i < len(scene.starts) and len(scene.walls):
        xy = walls_in_map_frame(scene.walls, scene.starts[i]).reshape(-1, 2)
        lo = np.maximum(xy.min(axis=0) - CROP_MARGIN_M, -half)
        hi = np.minimum(xy.max(axis=0) + CROP_MARGIN_M, half)
        return (float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]))
    return (-half, half, -half, half)


def _agent_view(i: int, image: str, title: str, box: rrb.VisualBounds2D) -> rrb.Spatial2DView:
    """A 2D view of agent ``i``'s ``image`` entity with its beliefs drawn over it."""
    belief = ["pose", "path", "others", "start", "true_walls"]
    return rrb.Spatial2DView(
        name=title,
        origin="/",
        contents=[f"+ agent/{i}/{image}", *[f"+ agent/{i}/{e}" for e in belief]],
        visual_bounds=box,
    )


def log_static(rec: rr.RecordingStream, scene: Scene, map_size: int, cell_m: float) -> None:
    """The static entities: the flips, the walls, the starts, the image transforms."""
    rec.log("world", FLIP, static=True)
    strips = scene.walls.reshape(-1, 2, 2)
    rec.log(
        "world/walls",
        rr.LineStrips2D(strips.astype(np.float32), colors=_WALL_RGBA, radii=0.03, draw_order=10.0),
        static=True,
    )
    ids = [i for i in range(scene.n_agents) if i < len(scene.starts)]
    rec.log(
        "world/starts",
        rr.Points2D(
            scene.starts[ids, :2],
            colors=[rgba(i) for i in ids],
            radii=0.06,
            labels=[f"start {i}" for i in ids],
            show_labels=False,
        ),
        static=True,
    )
    rec.log("agent", coverage_annotations(), static=True)
    for i in range(scene.n_agents):
        rec.log(f"world/uav/{i}", rr.Points2D.from_fields(radii=0.07, labels=[f"{i}"]), static=True)
        rec.log(f"agent/{i}", FLIP, static=True)
        log_map_size(rec, i, map_size, cell_m)
        log_map_offset(rec, scene, i, (0.0, 0.0))
    for key, (name, colour) in SERIES.items():
        rec.log(f"series/{key}", rr.SeriesLines(names=name, colors=colour, widths=2.0), static=True)
    for i in range(scene.n_agents):
        rec.log(
            f"series/coverage/agent{i}",
            rr.SeriesLines(names=f"UAV {i}", colors=rgba(i)),
            static=True,
        )
    rec.log("legend", rr.TextDocument(LEGEND, media_type=rr.MediaType.MARKDOWN), static=True)


def log_map_size(rec: rr.RecordingStream, i: int, map_size: int, cell_m: float) -> None:
    """Agent ``i``'s map images are ``map_size`` cells of ``cell_m`` a side, centred on its
    map frame's origin: their static scale and translation."""
    half = map_size * cell_m / 2.0
    image_tf = rr.Transform3D(translation=[-half, -half, 0.0], scale=[cell_m, cell_m, 1.0])
    rec.log(f"agent/{i}/map", image_tf, static=True)
    rec.log(f"agent/{i}/coverage", image_tf, static=True)


def log_map_offset(
    rec: rr.RecordingStream, scene: Scene, i: int, offset: tuple[float, ...]
) -> None:
    """Agent ``i``'s start and the true walls in its map frame, the start frame shifted by
    ``offset`` (x, y) [m] (telemetry's ``map_offset``)."""
    rec.log(
        f"agent/{i}/start",
        rr.Points2D([offset[:2]], colors=(0, 0, 0, 255), radii=0.08, draw_order=25.0),
        static=True,
    )
    if i < len(scene.starts):
        tw = walls_in_map_frame(scene.walls, scene.starts[i]).reshape(-1, 2, 2)
        tw = tw + np.asarray(offset[:2], dtype=np.float64)
        rec.log(
            f"agent/{i}/true_walls",
            # an (M, 2, 2) array: rerun's numpy path (a list of strips is much slower)
            rr.LineStrips2D(
                tw.astype(np.float32), colors=_TRUE_WALL_RGBA, radii=0.015, draw_order=5.0
            ),
            static=True,
        )
