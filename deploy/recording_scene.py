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
``agent/{i}``                           static y-flip; agent i's map frame (its start shifted)
``agent/{i}/map``                       Image (L), its SLAM map: 0 occupied … 255 free
``agent/{i}/coverage``                  Image (RGBA), its coverage map: 0 blank, 1…255 viridis
``agent/{i}/pose``                      Arrows2D, its own pose estimate (arrow = heading)
``agent/{i}/path``                      LineStrips2D, its estimated trajectory so far
``agent/{i}/others``                    Arrows2D, where it believes the others are (labelled)
``agent/{i}/start``                     static Points2D, its start (``map_offset`` in its map)
``agent/{i}/true_walls``                static LineStrips2D, the true walls in its map frame
``series/{key}``                        Scalars, one per key given to `Recorder.log_scalars`
======================================  ======================================================

Frames: the world frame and each map frame are x right, y up, in metres. Rerun's 2D views
draw y downwards, so ``world`` and ``agent/{i}`` carry a static ``Transform3D(scale=[1,-1,1])``
and the views are rooted at ``/``; data below them is logged in true coordinates. Images sit
in the map frame through a static scale (cell_m) and translation (−size·cell_m/2) on
``agent/{i}/map`` and ``agent/{i}/coverage``: pixel (col c, row r) covers the cell whose centre
is x = (c − size/2 + 0.5)·cell_m, y = (r − size/2 + 0.5)·cell_m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from numpy.typing import NDArray

from deploy.report import agent_colour, walls_in_map_frame

FloatArray = NDArray[np.float64]
Bounds = tuple[float, float, float, float]  # (xmin, xmax, ymin, ymax) [m]

FLIP = rr.Transform3D(scale=[1.0, -1.0, 1.0])
_WALL_RGBA = (230, 230, 230, 255)
_TRUE_WALL_RGBA = (0, 190, 255, 110)
_BOUNDS_MARGIN_M = 0.5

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


def build_blueprint(n_agents: int, bounds: Bounds, map_half_m: float) -> rrb.Blueprint:
    """The layout: world view and time series on top, then one row of SLAM-map views and one
    row of coverage views (one 2D view per agent each), like the paper's figures 3 and 4.

    ``bounds``: the world view's extent, world frame; ``map_half_m``: half a map's side [m].
    """
    xmin, xmax, ymin, ymax = bounds
    world_view = rrb.Spatial2DView(
        name="world (truth)",
        origin="/",
        contents=["+ world/**"],
        visual_bounds=rrb.VisualBounds2D(x_range=[xmin, xmax], y_range=[-ymax, -ymin]),
    )
    series = rrb.Vertical(
        rrb.TimeSeriesView(name="coverage", origin="/", contents=["+ series/coverage/**"]),
        rrb.TimeSeriesView(
            name="radio and counters",
            origin="/",
            contents=["+ series/**", "- series/coverage/**"],
        ),
    )
    cols = max(1, min(n_agents, 4))
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(world_view, series, column_shares=[2, 1]),
            rrb.Grid(
                *_agent_views(n_agents, "map", "SLAM map", map_half_m),
                grid_columns=cols,
                name="SLAM maps",
            ),
            rrb.Grid(
                *_agent_views(n_agents, "coverage", "coverage", map_half_m),
                grid_columns=cols,
                name="coverage maps",
            ),
            row_shares=[2, 1.5, 1.5],
        ),
        rrb.TimePanel(timeline="sim_time"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.BlueprintPanel(state="collapsed"),
    )


def _agent_views(n_agents: int, image: str, title: str, half: float) -> list[rrb.Spatial2DView]:
    """One 2D view per agent of its ``image`` entity with its beliefs drawn over it."""
    bounds = rrb.VisualBounds2D(x_range=[-half, half], y_range=[-half, half])
    belief = ["pose", "path", "others", "start", "true_walls"]
    return [
        rrb.Spatial2DView(
            name=f"agent {i}: {title}",
            origin="/",
            contents=[f"+ agent/{i}/{image}", *[f"+ agent/{i}/{e}" for e in belief]],
            visual_bounds=bounds,
        )
        for i in range(n_agents)
    ]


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
    half = map_size * cell_m / 2.0
    image_tf = rr.Transform3D(translation=[-half, -half, 0.0], scale=[cell_m, cell_m, 1.0])
    for i in range(scene.n_agents):
        rec.log(f"world/uav/{i}", rr.Points2D.from_fields(radii=0.07, labels=[f"{i}"]), static=True)
        rec.log(f"agent/{i}", FLIP, static=True)
        rec.log(f"agent/{i}/map", image_tf, static=True)
        rec.log(f"agent/{i}/coverage", image_tf, static=True)
        log_map_offset(rec, scene, i, (0.0, 0.0))
    rec.log("series/coverage", rr.SeriesLines(names="coverage"), static=True)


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
