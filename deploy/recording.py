"""The monitor's Rerun recording: truth, every agent's belief, coverage and radio counters.

Only the monitor imports this module (Rerun costs ~0.5–0.7 s to import). `Recorder` writes
``recording.rrd`` and, given ``viewer_url``, streams the same data to a live viewer over gRPC.

Timelines: ``tick`` (sequence, one per 0.1 s simulation step) and ``sim_time`` (duration, s).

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

Cost: `log_truth` and `log_agent_pose` only append to Python buffers, and so does
`log_agent_maps`; every ``flush_every`` ticks (or, with a live viewer to keep fresh,
``flush_s`` of wall time, whichever comes first) the buffers go out as one `rr.send_columns`
call per entity (maps as image columns), and each trail/path is re-logged once (decimated
to every ``trail_every``-th tick). A flush costs about a millisecond per UAV: flushing a
file-only recording twice a second made the monitor of 64 UAVs, which run slower than real
time, spend half its CPU there; logging each map as it came (~1 Hz per UAV), a third.
"""

from __future__ import annotations

import re
import time
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from numpy.typing import NDArray

from deploy.report import agent_colour, walls_in_map_frame

FloatArray = NDArray[np.float64]

_FLIP = rr.Transform3D(scale=[1.0, -1.0, 1.0])
_DEAD_RGBA = (90, 90, 90, 255)
_WALL_RGBA = (230, 230, 230, 255)
_TRUE_WALL_RGBA = (0, 190, 255, 110)
_ARROW_M = 0.25
_KEY_RE = re.compile(r"[^A-Za-z0-9_/]")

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


def _rgba(i: int) -> tuple[int, int, int, int]:
    r, g, b = agent_colour(i)
    return r, g, b, 255


def _headings(poses: FloatArray) -> FloatArray:
    return _ARROW_M * np.stack([np.cos(poses[:, 2]), np.sin(poses[:, 2])], axis=1)


def _times(ticks: list[int], t_s: list[float]) -> list[rr.TimeColumn]:
    return [
        rr.TimeColumn("tick", sequence=np.asarray(ticks, dtype=np.int64)),
        rr.TimeColumn("sim_time", duration=np.asarray(t_s, dtype=np.float64)),
    ]


def build_blueprint(
    n_agents: int, world_bounds: tuple[float, float, float, float], map_half_m: float
) -> rrb.Blueprint:
    """The layout: world view and time series on top, then one row of SLAM-map views and one
    row of coverage views (one 2D view per agent each), like the paper's figures 3 and 4.

    Args:
        n_agents: number of agents.
        world_bounds: (xmin, xmax, ymin, ymax) of the walls [m], world frame.
        map_half_m: half the side of a map [m].
    """
    xmin, xmax, ymin, ymax = world_bounds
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
    bounds = rrb.VisualBounds2D(
        x_range=[-map_half_m, map_half_m], y_range=[-map_half_m, map_half_m]
    )
    belief = ["pose", "path", "others", "start", "true_walls"]
    map_views = [
        rrb.Spatial2DView(
            name=f"agent {i}: SLAM map",
            origin="/",
            contents=[f"+ agent/{i}/map", *[f"+ agent/{i}/{e}" for e in belief]],
            visual_bounds=bounds,
        )
        for i in range(n_agents)
    ]
    coverage_views = [
        rrb.Spatial2DView(
            name=f"agent {i}: coverage",
            origin="/",
            contents=[f"+ agent/{i}/coverage", *[f"+ agent/{i}/{e}" for e in belief]],
            visual_bounds=bounds,
        )
        for i in range(n_agents)
    ]
    cols = max(1, min(n_agents, 4))
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(world_view, series, column_shares=[2, 1]),
            rrb.Grid(*map_views, grid_columns=cols, name="SLAM maps"),
            rrb.Grid(*coverage_views, grid_columns=cols, name="coverage maps"),
            row_shares=[2, 1.5, 1.5],
        ),
        rrb.TimePanel(timeline="sim_time"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.BlueprintPanel(state="collapsed"),
    )


_ColorModel = Literal["L", "RGBA"]
#: maps buffered beyond this many bytes are sent before the next flush (64 UAVs with
#: 400-cell maps report 50 MB of images a second)
IMAGE_BUFFER_BYTES = 16 * 2**20


class _PoseBuffer:
    """Columns of one agent's pose reports awaiting `send_columns`."""

    def __init__(self) -> None:
        self.ticks: list[int] = []
        self.t_s: list[float] = []
        self.poses: list[FloatArray] = []
        self.others: list[Mapping[int, Any]] = []
        self.path: list[FloatArray] = []  # decimated estimated trajectory
        self.last: FloatArray | None = None
        self.n = 0  # reports so far


class Recorder:
    """Logs a mission to ``path`` (always) and to a live viewer (when ``viewer_url`` is set).

    Use as a context manager or call `close` once. Not thread-safe: one caller.
    """

    def __init__(
        self,
        path: Path,
        *,
        world_name: str,
        walls: FloatArray,
        starts: FloatArray,
        n_agents: int,
        map_size: int = 100,
        cell_m: float = 0.1,
        camera: tuple[float, float, float] = (0.5, 0.6, 0.8),
        viewer_url: str | None = None,
        application_id: str = "nanoswarm",
        flush_every: int = 50,
        flush_s: float = 0.5,
        trail_every: int = 5,
    ) -> None:
        """Open the recording and log the static scene and the blueprint.

        Args:
            path: the ``.rrd`` file to write (its folder is created).
            world_name: recording name.
            walls: ``(M, 4)`` true wall segments [m], world frame.
            starts: ``(N, 3)`` start poses (x, y [m], yaw [rad]), world frame.
            n_agents: N.
            map_size, cell_m: map grid side (cells) and cell side [m].
            camera: (r_c, w, l) [m]: footprint centre distance ahead, extent along, across.
            viewer_url: gRPC proxy URL of a live viewer (``rerun+http://127.0.0.1:P/proxy``).
            application_id: Rerun application id.
            flush_every: ticks buffered before a batch is sent.
            flush_s: wall-time bound on buffering [s] with a live viewer (keeps it fresh);
                a file-only recording flushes every ``flush_every`` ticks only.
            trail_every: trajectories keep every this-many-th pose.
        """
        self.path = Path(path)
        self.n_agents = int(n_agents)
        self.map_size = int(map_size)
        self.cell_m = float(cell_m)
        self.camera = (float(camera[0]), float(camera[1]), float(camera[2]))
        self.flush_every = max(1, int(flush_every))
        self.flush_s = float(flush_s) if viewer_url is not None else float("inf")
        self.trail_every = max(1, int(trail_every))
        self._walls = np.asarray(walls, dtype=np.float64).reshape(-1, 4)
        self._starts = np.asarray(starts, dtype=np.float64).reshape(-1, 3)
        self._lut = coverage_lut()
        self._closed = False
        self.close_timeout_s = 10.0
        #: Set by `close` when a sink (the live viewer) failed to flush, else None.
        self.sink_error: str | None = None

        self._truth_ticks: list[int] = []
        self._truth_t: list[float] = []
        self._truth_poses: list[FloatArray] = []
        self._truth_alive: list[NDArray[np.bool_]] = []
        self._trails: list[list[FloatArray]] = [[] for _ in range(self.n_agents)]
        self._n_truth = 0
        self._agents: dict[int, _PoseBuffer] = {}
        self._scalars: dict[str, tuple[list[int], list[float], list[float]]] = {}
        self._images: dict[
            str, tuple[list[int], list[float], list[NDArray[np.uint8]], _ColorModel]
        ] = {}
        self._image_bytes = 0
        self._last_flush = time.monotonic()
        self.counts: dict[str, int] = {"truth": 0, "pose": 0, "maps": 0, "scalars": 0}

        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.rec = rr.RecordingStream(application_id)
        self.rec.set_log_tick_enabled(False)  # only the timelines `tick` and `sim_time`
        self.rec.set_log_time_enabled(False)
        self.rec.send_recording_name(world_name)
        sinks: list[Any] = [rr.FileSink(str(self.path))]
        if viewer_url is not None:
            sinks.append(rr.GrpcSink(viewer_url))
        if len(self._walls):
            xy = self._walls.reshape(-1, 2)
            lo, hi = xy.min(axis=0), xy.max(axis=0)
        else:
            lo, hi = np.array([-5.0, -5.0]), np.array([5.0, 5.0])
        margin = 0.5
        bounds = (lo[0] - margin, hi[0] + margin, lo[1] - margin, hi[1] + margin)
        half = self.map_size * self.cell_m / 2.0
        self.rec.set_sinks(*sinks, default_blueprint=build_blueprint(self.n_agents, bounds, half))
        self._log_static(half)

    # -- static scene -------------------------------------------------------------------------

    def _log_static(self, half: float) -> None:
        rec, n = self.rec, self.n_agents
        rec.log("world", _FLIP, static=True)
        strips = self._walls.reshape(-1, 2, 2)
        rec.log(
            "world/walls",
            rr.LineStrips2D(
                strips.astype(np.float32), colors=_WALL_RGBA, radii=0.03, draw_order=10.0
            ),
            static=True,
        )
        ids = [i for i in range(n) if i < len(self._starts)]
        rec.log(
            "world/starts",
            rr.Points2D(
                self._starts[ids, :2],
                colors=[_rgba(i) for i in ids],
                radii=0.06,
                labels=[f"start {i}" for i in ids],
                show_labels=False,
            ),
            static=True,
        )
        image_tf = rr.Transform3D(
            translation=[-half, -half, 0.0], scale=[self.cell_m, self.cell_m, 1.0]
        )
        for i in range(n):
            rec.log(
                f"world/uav/{i}", rr.Points2D.from_fields(radii=0.07, labels=[f"{i}"]), static=True
            )
            rec.log(f"agent/{i}", _FLIP, static=True)
            rec.log(f"agent/{i}/map", image_tf, static=True)
            rec.log(f"agent/{i}/coverage", image_tf, static=True)
            self.log_map_offset(i, (0.0, 0.0))
        for key in ("coverage",):
            rec.log(f"series/{key}", rr.SeriesLines(names=key), static=True)

    # -- per-tick logging ---------------------------------------------------------------------

    def log_map_offset(self, i: int, offset: tuple[float, ...]) -> None:
        """Agent ``i``'s start and the true walls in its map frame, the start frame shifted by
        ``offset`` (x, y) [m] (telemetry's ``map_offset``)."""
        rec = self.rec
        rec.log(
            f"agent/{i}/start",
            rr.Points2D([offset[:2]], colors=(0, 0, 0, 255), radii=0.08, draw_order=25.0),
            static=True,
        )
        if i < len(self._starts):
            tw = walls_in_map_frame(self._walls, self._starts[i]).reshape(-1, 2, 2)
            tw = tw + np.asarray(offset[:2], dtype=np.float64)
            rec.log(
                f"agent/{i}/true_walls",
                # an (M, 2, 2) array: rerun's numpy path (a list of strips: 30x slower)
                rr.LineStrips2D(
                    tw.astype(np.float32), colors=_TRUE_WALL_RGBA, radii=0.015, draw_order=5.0
                ),
                static=True,
            )

    def log_truth(self, tick: int, t_s: float, poses: FloatArray, alive: NDArray[np.bool_]) -> None:
        """Buffer the true poses ``(N, 3)`` (world frame, yaw [rad]) and liveness at ``tick``."""
        self._truth_ticks.append(int(tick))
        self._truth_t.append(float(t_s))
        p = np.array(poses, dtype=np.float64).reshape(-1, 3)
        self._truth_poses.append(p)
        self._truth_alive.append(np.array(alive, dtype=np.bool_).reshape(-1))
        if self._n_truth % self.trail_every == 0:
            for i in range(min(len(p), self.n_agents)):
                self._trails[i].append(p[i, :2])
        self._n_truth += 1
        self.counts["truth"] += 1
        self._maybe_flush()

    def log_agent_pose(
        self,
        tick: int,
        t_s: float,
        agent_id: int,
        pose_map: FloatArray,
        believed_others: Mapping[int, Any],
    ) -> None:
        """Buffer agent ``agent_id``'s pose estimate (x, y [m], yaw [rad]) in its map frame and
        its belief ``{j: (x, y, yaw)}`` about the others, also in its own map frame."""
        b = self._agents.get(agent_id)
        if b is None:
            b = self._agents[agent_id] = _PoseBuffer()
        p = np.array(pose_map, dtype=np.float64).reshape(3)
        if b.n % self.trail_every == 0:
            b.path.append(p[:2])
        b.n += 1
        b.ticks.append(int(tick))
        b.t_s.append(float(t_s))
        b.poses.append(p)
        b.others.append(dict(believed_others))
        b.last = p
        self.counts["pose"] += 1

    def log_agent_maps(
        self,
        tick: int,
        t_s: float,
        agent_id: int,
        slam_map: NDArray[np.uint8] | None,
        coverage_map: NDArray[np.uint8] | None,
    ) -> None:
        """Buffer agent ``agent_id``'s SLAM map and coverage map (uint8 grids, either may be
        None); they go out with the next flush, as image columns."""
        if slam_map is not None:
            self._buffer_image(f"agent/{agent_id}/map", tick, t_s, slam_map, "L")
        if coverage_map is not None:
            rgba = self._lut[np.asarray(coverage_map, dtype=np.uint8)]
            self._buffer_image(f"agent/{agent_id}/coverage", tick, t_s, rgba, "RGBA")
        self.counts["maps"] += 1

    def _buffer_image(
        self, entity: str, tick: int, t_s: float, image: NDArray[np.uint8], model: _ColorModel
    ) -> None:
        buf = self._images.setdefault(entity, ([], [], [], model))
        if buf[2] and buf[2][0].shape != image.shape:
            self._flush_images(entity)  # one column holds one image size
            buf = self._images.setdefault(entity, ([], [], [], model))
        buf[0].append(int(tick))
        buf[1].append(float(t_s))
        buf[2].append(np.array(image, dtype=np.uint8))
        self._image_bytes += image.nbytes
        if self._image_bytes > IMAGE_BUFFER_BYTES:
            for e in list(self._images):
                self._flush_images(e)

    def log_scalars(self, tick: int, t_s: float, values: Mapping[str, float | None]) -> None:
        """Buffer time-series values; key ``k`` goes to entity ``series/k`` (None skipped).

        Keys may contain ``/`` (e.g. ``radio/packets_sent``); other characters outside
        ``[A-Za-z0-9_]`` become ``_``. Put coverage figures under ``coverage`` or
        ``coverage/...`` to have them in the coverage plot.
        """
        for key, v in values.items():
            if v is None:
                continue
            col = self._scalars.get(key)
            if col is None:
                col = self._scalars[key] = ([], [], [])
            col[0].append(int(tick))
            col[1].append(float(t_s))
            col[2].append(float(v))
        self.counts["scalars"] += 1

    # -- batching -----------------------------------------------------------------------------

    def _maybe_flush(self) -> None:
        if len(self._truth_ticks) >= self.flush_every or (
            time.monotonic() - self._last_flush >= self.flush_s
        ):
            self.flush()

    def flush(self) -> None:
        """Send every buffered column now."""
        self._flush_truth()
        for i, b in self._agents.items():
            self._flush_agent(i, b)
        self._flush_scalars()
        for entity in list(self._images):
            self._flush_images(entity)
        self._last_flush = time.monotonic()

    def _flush_images(self, entity: str) -> None:
        ticks, t_s, images, model = self._images.pop(entity)
        self._image_bytes -= sum(m.nbytes for m in images)
        if not images:
            return
        h, w = images[0].shape[:2]
        fmt = rr.components.ImageFormat(width=w, height=h, color_model=model, channel_datatype="U8")
        self.rec.send_columns(
            entity,
            indexes=_times(ticks, t_s),
            columns=rr.Image.columns(
                buffer=np.stack(images).reshape(len(images), -1), format=[fmt] * len(images)
            ),
        )

    def _flush_truth(self) -> None:
        if not self._truth_ticks:
            return
        rec = self.rec
        poses = np.stack(self._truth_poses)  # (K, N, 3)
        alive = np.stack(self._truth_alive)  # (K, N)
        idx = _times(self._truth_ticks, self._truth_t)
        last_tick, last_t = self._truth_ticks[-1], self._truth_t[-1]
        r_c, w, l_across = self.camera
        for i in range(min(poses.shape[1], self.n_agents)):
            p = poses[:, i, :]
            colours = np.where(alive[:, i : i + 1], np.array(_rgba(i)), np.array(_DEAD_RGBA))
            rec.send_columns(
                f"world/uav/{i}",
                indexes=idx,
                columns=rr.Points2D.columns(positions=p[:, :2], colors=colours.astype(np.uint8)),
            )
            # A (K, 5, 2) array is K one-strip rows (3× faster than a list of K arrays).
            fp: Any = camera_footprints(p, r_c, w, l_across)
            rec.send_columns(
                f"world/uav/{i}/footprint",
                indexes=idx,
                columns=rr.LineStrips2D.columns(strips=fp, colors=colours.astype(np.uint8)),
            )
            trail = np.vstack([*self._trails[i], p[-1:, :2]])
            rec.set_time("tick", sequence=last_tick)
            rec.set_time("sim_time", duration=last_t)
            rec.log(
                f"world/uav/{i}/trail",
                rr.LineStrips2D([trail], colors=_rgba(i), radii=0.02, draw_order=20.0),
            )
        self._truth_ticks, self._truth_t = [], []
        self._truth_poses, self._truth_alive = [], []

    def _flush_agent(self, i: int, b: _PoseBuffer) -> None:
        if not b.ticks:
            return
        rec = self.rec
        idx = _times(b.ticks, b.t_s)
        poses = np.stack(b.poses)
        rec.send_columns(
            f"agent/{i}/pose",
            indexes=idx,
            columns=rr.Arrows2D.columns(
                origins=poses[:, :2], vectors=_headings(poses), colors=[_rgba(i)] * len(poses)
            ),
        )
        lengths = [len(o) for o in b.others]
        if sum(lengths):
            ids = [j for o in b.others for j in o]
            op = np.array([o[j] for o in b.others for j in o], dtype=np.float64).reshape(-1, 3)
            cols = rr.Arrows2D.columns(
                origins=op[:, :2],
                vectors=_headings(op),
                colors=[_rgba(j) for j in ids],
                labels=[str(j) for j in ids],
            )
            rec.send_columns(f"agent/{i}/others", indexes=idx, columns=cols.partition(lengths))
        rec.set_time("tick", sequence=b.ticks[-1])
        rec.set_time("sim_time", duration=b.t_s[-1])
        assert b.last is not None
        path = np.vstack([*b.path, b.last[None, :2]])
        rec.log(f"agent/{i}/path", rr.LineStrips2D([path], colors=_rgba(i), radii=0.02))
        b.ticks, b.t_s, b.poses, b.others = [], [], [], []

    def _flush_scalars(self) -> None:
        for key, (ticks, t_s, v) in self._scalars.items():
            if not ticks:
                continue
            self.rec.send_columns(
                f"series/{_KEY_RE.sub('_', key)}",
                indexes=_times(ticks, t_s),
                columns=rr.Scalars.columns(scalars=np.asarray(v, dtype=np.float64)),
            )
            ticks.clear()
            t_s.clear()
            v.clear()

    # -- lifetime -----------------------------------------------------------------------------

    def close(self) -> None:
        """Flush everything, finish the file and disconnect from the viewer (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            self.flush()
            try:
                self.rec.flush(timeout_sec=self.close_timeout_s)
            except RuntimeError as e:  # a live viewer went away; the file sink is unaffected
                self.sink_error = str(e)
        finally:
            self.rec.disconnect()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
