"""The Rerun recording: entity paths per agent, frame counts, timelines, blueprint."""

from __future__ import annotations

import math
import subprocess
import sys
from collections import defaultdict
from dataclasses import replace
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

from protocol.messages import TICK_S

N_AGENTS = 3
TICKS = 35
MAP_EVERY = 10
WALLS = np.array([[0, 0, 8, 0], [8, 0, 8, 5], [8, 5, 0, 5], [0, 5, 0, 0], [4, 0, 4, 3]], float)
STARTS = np.array([[1.0, 1.0, 0.0], [1.0, 2.0, math.pi / 2], [1.0, 3.0, math.pi]])
PER_AGENT = (
    "world/uav/{i}", "world/uav/{i}/footprint", "world/uav/{i}/trail",
    "agent/{i}", "agent/{i}/map", "agent/{i}/coverage", "agent/{i}/pose", "agent/{i}/path",
    "agent/{i}/others", "agent/{i}/start", "agent/{i}/true_walls",
)  # fmt: skip


def _truth(tick: int) -> np.ndarray:
    """UAV i flies straight along its start heading at 0.2 m/s."""
    d = 0.2 * tick * TICK_S
    return STARTS + d * np.stack([np.cos(STARTS[:, 2]), np.sin(STARTS[:, 2]), 0 * STARTS[:, 2]], 1)


@pytest.fixture
def rrd(tmp_path: Path) -> Path:
    from deploy.recording import Recorder, RecorderConfig
    from deploy.recording_scene import Scene

    rng = np.random.default_rng(7)
    path = tmp_path / "run" / "recording.rrd"
    config = replace(RecorderConfig(), flush_every=10)
    with Recorder(path, Scene("box", WALLS, STARTS, N_AGENTS), config) as rec:
        for k in range(TICKS):
            t = k * TICK_S
            poses = _truth(k)
            rec.log_truth(k, t, poses, np.array([True, True, k < 20]))
            for i in range(N_AGENTS):
                own = np.array([0.2 * t, 0.0, 0.0])
                others = {j: np.array([0.0, float(j - i), 0.0]) for j in range(N_AGENTS) if j != i}
                rec.log_agent_pose(k, t, i, own, others)
            if k % MAP_EVERY == 0:
                for i in range(N_AGENTS):
                    slam = rng.integers(0, 256, (100, 100), dtype=np.uint8)
                    cov = None if i == 2 else rng.integers(0, 256, (100, 100), dtype=np.uint8)
                    rec.log_agent_maps(k, t, i, (slam, cov))
                rec.log_scalars(k, t, {"coverage": k / TICKS, "radio/packets_sent": 3.0 * k})
    return path


def _chunks(path: Path) -> dict[str, list[pa.RecordBatch]]:
    from rerun.chunk import RrdReader

    by_entity: dict[str, list[pa.RecordBatch]] = defaultdict(list)
    for chunk in RrdReader(path).stream().to_chunks():
        if not chunk.is_static:
            by_entity[chunk.entity_path.lstrip("/")].append(chunk.to_record_batch())
    return by_entity


def _paths(path: Path) -> set[str]:
    from rerun.chunk import RrdReader

    return {c.entity_path.lstrip("/") for c in RrdReader(path).stream().to_chunks()}


def _ticks(batches: list[pa.RecordBatch]) -> list[int]:
    return sorted(int(v) for b in batches for v in b.column("tick").to_pylist())


def test_that_recording_holds_every_agents_entity_paths(rrd: Path) -> None:
    paths = _paths(rrd)

    expected = {p.format(i=i) for i in range(N_AGENTS) for p in PER_AGENT}
    expected |= {"world", "world/walls", "world/starts", "series/coverage"}
    expected |= {"series/radio/packets_sent"}
    assert expected <= paths


def test_that_truth_is_logged_once_per_tick_on_both_timelines(rrd: Path) -> None:
    chunks = _chunks(rrd)

    for i in range(N_AGENTS):
        for entity in (f"world/uav/{i}", f"world/uav/{i}/footprint", f"agent/{i}/pose"):
            batches = chunks[entity]
            assert _ticks(batches) == list(range(TICKS))
            ns = sorted(
                v for b in batches for v in b.column("sim_time").cast(pa.int64()).to_pylist()
            )
            assert ns == pytest.approx([k * TICK_S * 1e9 for k in range(TICKS)], abs=1e3)


def test_that_maps_are_logged_once_per_report(rrd: Path) -> None:
    chunks = _chunks(rrd)
    n_reports = len(range(0, TICKS, MAP_EVERY))

    for i in range(N_AGENTS):
        assert _ticks(chunks[f"agent/{i}/map"]) == list(range(0, TICKS, MAP_EVERY))
        assert len(_ticks(chunks.get(f"agent/{i}/coverage", []))) == (0 if i == 2 else n_reports)
    assert len(_ticks(chunks["series/coverage"])) == n_reports


def test_that_logged_positions_and_footprints_match_the_truth(rrd: Path) -> None:
    from deploy.recording_scene import camera_footprints

    chunks = _chunks(rrd)
    batch = chunks["world/uav/1"][0]
    k = int(batch.column("tick")[0].as_py())
    pos = np.array(batch.column("Points2D:positions")[0].as_py())
    fp_batch = chunks["world/uav/1/footprint"][0]
    strip = np.array(fp_batch.column("LineStrips2D:strips")[0].as_py()[0])

    assert pos[0] == pytest.approx(_truth(k)[1, :2], abs=1e-5)
    assert strip == pytest.approx(camera_footprints(_truth(k)[1:2], 0.5, 0.6, 0.8)[0], abs=1e-5)


def _blueprint(path: Path) -> tuple[dict[str, str], list[str]]:
    """The recording's blueprint: ``{view name: view class}`` and the containers' names."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    assert len(reader.blueprints()) == 1
    views: dict[str, str] = {}
    containers: list[str] = []
    for chunk in reader.stream(store=reader.blueprints()[0]).to_chunks():
        batch = chunk.to_record_batch()
        if "ViewBlueprint:display_name" in batch.schema.names:
            kind = batch.column("ViewBlueprint:class_identifier")[0].as_py()[0]
            views[batch.column("ViewBlueprint:display_name")[0].as_py()[0]] = kind
        if "ContainerBlueprint:display_name" in batch.schema.names:
            containers += [
                v[0] for v in batch.column("ContainerBlueprint:display_name").to_pylist() if v
            ]
    return views, containers


def test_that_recording_holds_a_blueprint_with_a_view_per_agent(rrd: Path) -> None:
    views, containers = _blueprint(rrd)

    for i in range(N_AGENTS):
        assert views[f"UAV {i}: SLAM map"] == "2D"
        assert views[f"UAV {i}: coverage"] == "2D"
    assert views["world (truth)"] == "2D"
    assert views["how to read"] == "TextDocument"
    for plot in ("coverage [% of free area]", "radio [packets]", "contacts"):
        assert views[plot] == "TimeSeries"
    assert containers == ["maps: UAVs 0–2"]  # one row, no tabs


def test_that_a_large_swarm_s_maps_go_in_tabs_of_four(tmp_path: Path) -> None:
    from deploy.recording import Recorder
    from deploy.recording_scene import Scene

    starts = np.array([[1.0 + 0.5 * (i % 6), 1.0 + 0.5 * (i // 6), 0.0] for i in range(9)])
    path = tmp_path / "recording.rrd"
    with Recorder(path, Scene("box", WALLS, starts, 9, duration_s=60.0)) as rec:
        rec.log_truth(0, 0.0, starts, np.ones(9, dtype=bool))
    views, containers = _blueprint(path)

    assert sorted(c for c in containers if c.startswith("maps")) == [
        "maps: UAVs 0–3", "maps: UAVs 4–7", "maps: UAVs 8–8"
    ]  # fmt: skip
    assert sum(v == "2D" for v in views.values()) == 1 + 2 * 9


def test_that_a_map_view_is_cropped_to_the_building_in_its_frame() -> None:
    from deploy.recording_scene import Scene, map_crop
    from deploy.report import CROP_MARGIN_M

    m = CROP_MARGIN_M
    # the 8 x 5 m box from start 0 at (1, 1) facing x: (-1, -1) to (7, 4), the map 10 m wide
    assert map_crop(Scene("box", WALLS, STARTS, 3), 0, 5.0) == pytest.approx(
        (-1.0 - m, 5.0, -1.0 - m, 4.0 + m)
    )
    assert map_crop(Scene("box", WALLS[:0], STARTS, 3), 0, 5.0) == (-5.0, 5.0, -5.0, 5.0)


def test_that_camera_footprint_is_the_papers_rectangle() -> None:
    from deploy.recording_scene import camera_footprints

    fp = camera_footprints(np.array([[1.0, 2.0, math.pi / 2]]), 0.5, 0.6, 0.8)[0]

    assert fp[:4].mean(axis=0) == pytest.approx([1.0, 2.5], abs=1e-12)
    assert np.ptp(fp[:, 1]) == pytest.approx(0.6, abs=1e-12)  # along the heading (y)
    assert np.ptp(fp[:, 0]) == pytest.approx(0.8, abs=1e-12)  # across it (x)
    assert fp[4] == pytest.approx(fp[0])


def test_that_coverage_colours_leave_unseen_cells_transparent() -> None:
    from deploy.recording_scene import coverage_lut

    lut = coverage_lut()

    assert lut.shape == (256, 4)
    assert lut[0, 3] == 0
    assert (lut[1:, 3] == 255).all()
    assert lut[255, 0] > lut[1, 0]  # viridis: dark purple to yellow


def test_that_only_recording_and_viewer_import_rerun() -> None:
    code = (
        "import sys, deploy, deploy.report, deploy.terminal, deploy.scoring, deploy.summary; "
        "print(any(m == 'rerun' or m.startswith('rerun.') for m in sys.modules))"
    )
    root = Path(__file__).resolve().parents[1]
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=root, capture_output=True, text=True, check=True
    )

    assert out.stdout.strip() == "False"


def test_that_logged_maps_hold_the_agents_pixels_and_size(tmp_path: Path) -> None:
    from deploy.recording import Recorder
    from deploy.recording_scene import Scene

    rng = np.random.default_rng(3)
    maps = {k: rng.integers(0, 256, (80, 100), dtype=np.uint8) for k in (0, 10, 20)}
    bigger = rng.integers(0, 256, (120, 120), dtype=np.uint8)  # a restart with a larger map
    path = tmp_path / "maps.rrd"
    with Recorder(path, Scene("box", WALLS, STARTS, 1)) as rec:
        for k, m in maps.items():
            rec.log_agent_maps(k, k * TICK_S, 0, (m, None))
        rec.log_agent_maps(30, 30 * TICK_S, 0, (bigger, None))

    got: dict[int, np.ndarray] = {}
    for b in _chunks(path)["agent/0/map"]:
        for tick, buf, fmt in zip(
            b.column("tick").to_pylist(),
            b.column("Image:buffer").to_pylist(),
            b.column("Image:format").to_pylist(),
            strict=True,
        ):
            got[int(tick)] = np.asarray(buf[0], dtype=np.uint8).reshape(
                fmt[0]["height"], fmt[0]["width"]
            )
    assert sorted(got) == [0, 10, 20, 30]
    for k, m in maps.items():
        np.testing.assert_array_equal(got[k], m)
    np.testing.assert_array_equal(got[30], bigger)


def test_that_logged_coverage_maps_are_drawn_in_the_colour_table_pixel_for_pixel(
    tmp_path: Path,
) -> None:
    from rerun.chunk import RrdReader

    from deploy.recording import Recorder
    from deploy.recording_scene import Scene, coverage_lut

    cov = np.random.default_rng(4).integers(0, 256, (70, 90), dtype=np.uint8)
    path = tmp_path / "coverage.rrd"
    with Recorder(path, Scene("box", WALLS, STARTS, 1)) as rec:
        rec.log_agent_maps(0, 0.0, 0, (None, cov))
    (batch,) = _chunks(path)["agent/0/coverage"]
    buf = batch.column("SegmentationImage:buffer").to_pylist()[0][0]
    fmt = batch.column("SegmentationImage:format").to_pylist()[0][0]
    ids = np.asarray(buf, dtype=np.uint8).reshape(fmt["height"], fmt["width"])
    (context,) = [
        c.to_record_batch().column("AnnotationContext:context").to_pylist()[0][0]
        for c in RrdReader(path).stream().to_chunks()
        if c.is_static and c.entity_path.lstrip("/") == "agent"
    ]
    # each class's colour, 0xRRGGBBAA, back to (R, G, B, A)
    colours = np.zeros((256, 4), dtype=np.uint8)
    for entry in context:
        word = entry["class_description"]["info"]["color"]
        colours[entry["class_id"]] = [(word >> s) & 0xFF for s in (24, 16, 8, 0)]

    np.testing.assert_array_equal(ids, cov)
    np.testing.assert_array_equal(colours[ids], coverage_lut()[cov])
    assert len(context) == 256


def test_that_buffered_maps_are_sent_before_they_outgrow_the_buffer(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import deploy.recording as recording
    from deploy.recording_scene import Scene

    monkeypatch.setattr(recording, "IMAGE_BUFFER_BYTES", 25_000)  # two 100 x 100 maps
    path = tmp_path / "maps.rrd"
    rec = recording.Recorder(path, Scene("box", WALLS, STARTS, 1))
    m = np.zeros((100, 100), dtype=np.uint8)
    for k in range(7):
        rec.log_agent_maps(k, k * TICK_S, 0, (m, None))
        assert rec._image_bytes <= 25_000
    rec.close()
    assert _ticks(_chunks(path)["agent/0/map"]) == list(range(7))


def test_that_a_file_gets_its_columns_in_fewer_chunks_than_flushes_and_every_row(
    tmp_path: Path,
) -> None:
    """Every send is a chunk, and a file's sink holds an entry of every chunk until it
    closes: to a file alone the columns go at every ``columns_every``-th flush and the time
    series at every ``series_every``-th, the trails are re-logged at each, and no row is
    lost."""
    from deploy.recording import Recorder, RecorderConfig
    from deploy.recording_scene import Scene

    ticks, config = 400, replace(RecorderConfig(), flush_every=5, trail_every=1)
    flushes = ticks // config.flush_every
    path = tmp_path / "long.rrd"
    with Recorder(path, Scene("box", WALLS, STARTS[:1], 1), config) as rec:
        for k in range(ticks):
            t = k * TICK_S
            rec.log_truth(k, t, _truth(k)[:1], np.array([True]))
            rec.log_agent_pose(k, t, 0, np.array([0.01 * k, 0.0, 0.0]), {})
            rec.log_scalars(k, t, {"coverage": k / ticks})
    chunks = _chunks(path)

    for entity in ("world/uav/0", "world/uav/0/footprint", "agent/0/pose"):
        assert len(chunks[entity]) <= flushes // config.columns_every + 1, entity
        assert _ticks(chunks[entity]) == list(range(ticks)), entity
    assert len(chunks["series/coverage"]) <= flushes // config.series_every + 1
    assert _ticks(chunks["series/coverage"]) == list(range(ticks))
    # a trail at each flush up to its true pose; a path up to the agent's pose before it
    # (logged after the truth of its tick), and the last one at the end
    at_flush = [config.flush_every * (f + 1) - 1 for f in range(flushes)]
    assert _ticks(chunks["world/uav/0/trail"]) == at_flush
    assert _ticks(chunks["agent/0/path"]) == [t - 1 for t in at_flush] + [ticks - 1]


def test_that_an_agents_belief_of_the_others_is_logged_with_their_ids_and_colours(
    tmp_path: Path,
) -> None:
    from deploy.recording import Recorder
    from deploy.recording_scene import Scene, rgba

    path = tmp_path / "others.rrd"
    rows = np.array([[12.0, 1.0, 2.0, 0.5], [1.0, 3.0, 4.0, 0.0]])
    with Recorder(path, Scene("box", WALLS, STARTS, 2)) as rec:
        rec.log_agent_pose(0, 0.0, 0, np.zeros(3), {12: (1.0, 2.0, 0.5), 1: (3.0, 4.0, 0.0)})
        rec.log_agent_pose(1, TICK_S, 0, np.zeros(3), rows)  # as telemetry carries them
    batches = _chunks(path)["agent/0/others"]
    colours = [c for b in batches for c in b.column("Arrows2D:colors").to_pylist()]
    labels = [c for b in batches for c in b.column("Arrows2D:labels").to_pylist()]
    origins = [c for b in batches for c in b.column("Arrows2D:origins").to_pylist()]
    packed = [int.from_bytes(bytes(rgba(j)), "big") for j in (12, 1)]
    assert colours == [packed, packed]
    assert labels == [["12", "1"], ["12", "1"]]
    assert origins == [[[1.0, 2.0], [3.0, 4.0]]] * 2


def _image_translations(path: Path) -> dict[str, list[float]]:
    """The last static translation of each agent's map and coverage images."""
    from rerun.chunk import RrdReader

    out = {}
    for c in RrdReader(path).stream().to_chunks():
        entity = c.entity_path.lstrip("/")
        if c.is_static and entity.endswith(("/map", "/coverage")):
            column = c.to_record_batch().column("Transform3D:translation").to_pylist()
            out[entity] = column[-1][0]
    return out


def test_that_map_images_sit_centred_on_the_map_frame_at_any_map_size(tmp_path: Path) -> None:
    from deploy.recording import Recorder, RecorderConfig
    from deploy.recording_scene import Scene

    told, untold = tmp_path / "told.rrd", tmp_path / "untold.rrd"
    big = np.full((400, 400), 127, dtype=np.uint8)
    with Recorder(told, Scene("box", WALLS, STARTS, 3), RecorderConfig(map_size=400)) as rec:
        rec.log_agent_maps(0, 0.0, 0, (big, big))
    with Recorder(untold, Scene("box", WALLS, STARTS, 3)) as rec:  # a monitor told no size
        rec.log_agent_maps(0, 0.0, 1, (big, None))

    # 400 cells of 0.1 m: the image spans -20 ... 20 m of its map frame
    assert _image_translations(told)["agent/0/map"] == pytest.approx([-20.0, -20.0, 0.0])
    assert _image_translations(told)["agent/2/coverage"] == pytest.approx([-20.0, -20.0, 0.0])
    placed = _image_translations(untold)
    assert placed["agent/1/map"] == pytest.approx([-20.0, -20.0, 0.0])
    assert placed["agent/1/coverage"] == pytest.approx([-20.0, -20.0, 0.0])
    assert placed["agent/0/map"] == pytest.approx([-5.0, -5.0, 0.0])  # the default 100 cells


def test_that_the_monitors_recording_places_maps_for_the_map_size_it_was_told(
    tmp_path: Path,
) -> None:
    from deploy.outputs import Outputs
    from deploy.scoring import Mission
    from deploy.summary import OptionsSummary
    from world.worldfile import load_world

    mission = Mission(load_world("warehouse"), 2, 0, options=OptionsSummary(map_size=400))
    outputs = Outputs(mission, tmp_path, None)
    outputs.rec.close()

    placed = _image_translations(tmp_path / "recording.rrd")
    assert placed["agent/1/coverage"] == pytest.approx([-20.0, -20.0, 0.0])


def test_that_maps_logged_as_parts_are_recorded_whole(tmp_path: Path) -> None:
    from deploy.recording import Recorder, RecorderConfig
    from deploy.recording_scene import Scene
    from protocol.map_window import crop, parts
    from protocol.messages import Telemetry

    n = 60
    slam = np.full((n, n), 127, dtype=np.uint8)
    slam[10:20, 30:45] = np.arange(150, dtype=np.uint8).reshape(10, 15)
    cov = np.zeros((n, n), dtype=np.uint8)
    cov[12:25, 33:40] = 7
    tel = Telemetry(
        0, 0, (0.0, 0.0, 0.0), slam_map=slam.tobytes(), coverage_map=cov.tobytes(), map_size=n
    )
    sent = crop(tel)
    assert sent.map_window == (10, 30, 15, 15)  # rows 10-24, columns 30-44
    r0, c0 = sent.map_window[:2]

    path = tmp_path / "parts.rrd"
    with Recorder(path, Scene("box", WALLS, STARTS, 1), RecorderConfig(map_size=n)) as rec:
        rec.log_agent_maps(0, 0.0, 0, parts(sent), (n, r0, c0))
    chunks = _chunks(path)
    (m,) = chunks["agent/0/map"]
    (c,) = chunks["agent/0/coverage"]

    got_slam = np.asarray(m.column("Image:buffer").to_pylist()[0][0], dtype=np.uint8)
    got_cov = np.asarray(c.column("SegmentationImage:buffer").to_pylist()[0][0], dtype=np.uint8)
    np.testing.assert_array_equal(got_slam.reshape(n, n), slam)
    np.testing.assert_array_equal(got_cov.reshape(n, n), cov)
