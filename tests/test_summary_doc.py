"""docs/summary.md documents every field of summary.json's schema, and nothing else."""

from __future__ import annotations

import dataclasses
import json
import re
import types
from pathlib import Path
from typing import Any, Union, get_args, get_origin, get_type_hints, is_typeddict

from deploy.summary import KEY, Summary
from tests.conftest import REPO

DOC = REPO / "docs" / "summary.md"
ROW = re.compile(r"^\|\s*`([^`]+)`\s*\|")


def _records(hint: Any) -> tuple[list[type], bool]:
    """The dataclasses and TypedDicts inside ``hint`` (through lists, unions and None), and
    whether they sit in a list."""
    origin = get_origin(hint)
    if origin is list:
        inner, _ = _records(get_args(hint)[0])
        return inner, True
    if origin in (Union, types.UnionType):
        found: list[type] = []
        in_list = False
        for arg in get_args(hint):
            inner, listed = _records(arg)
            found += inner
            in_list = in_list or listed
        return found, in_list
    if isinstance(hint, type) and (dataclasses.is_dataclass(hint) or is_typeddict(hint)):
        return [hint], False
    return [], False


def schema_fields(record: type, prefix: str = "") -> set[str]:
    """Every key path of ``record`` (``a.b``, ``a[].b`` inside lists), containers included."""
    keys = (
        {f.name: f.metadata.get(KEY, f.name) for f in dataclasses.fields(record)}
        if (dataclasses.is_dataclass(record))
        else {}
    )
    out: set[str] = set()
    for name, hint in get_type_hints(record).items():
        path = prefix + keys.get(name, name)
        out.add(path)
        inner, in_list = _records(hint)
        for r in inner:
            out |= schema_fields(r, path + ("[]." if in_list else "."))
    return out


def documented_fields() -> list[str]:
    return [m.group(1) for line in DOC.read_text().splitlines() if (m := ROW.match(line))]


def test_that_the_summary_document_lists_exactly_the_schema_s_fields() -> None:
    schema = schema_fields(Summary)
    documented = documented_fields()
    assert sorted(set(documented) - schema) == [], "documented, not in the schema"
    assert sorted(schema - set(documented)) == [], "in the schema, not documented"
    assert len(documented) == len(set(documented)), "a field documented twice"


def test_that_the_schema_walk_sees_nested_lists_renamed_keys_and_launcher_fields() -> None:
    schema = schema_fields(Summary)
    assert len(schema) > 80
    assert {
        "per_agent[].ate_rmse_m",
        "faults.observed.realignments[].with",
        "faults.observed.windows[].resync_after_s",
        "faults.observed.windows[].reached",
        "faults.process[].detection_latency_s",
        "wall_phases.mission_s",
    } <= schema
    assert "faults.observed.realignments[].with_" not in schema


def _json_paths(value: Any, prefix: str = "") -> set[str]:
    """Every key path of a decoded JSON value, as `schema_fields` names them."""
    out: set[str] = set()
    if isinstance(value, dict):
        for k, v in value.items():
            out.add(prefix + k)
            out |= _json_paths(v, prefix + k + ".")
    elif isinstance(value, list):
        for v in value:
            out |= _json_paths(v, prefix[:-1] + "[]." if prefix else "")
    return out


def test_that_a_scored_mission_with_faults_writes_only_schema_fields(tmp_path: Path) -> None:
    from agent.onboard import Onboard
    from deploy.scoring import Mission, Scorer
    from deploy.summary import write_summary
    from protocol.messages import SensorFrame
    from world.faults import parse_faults
    from world.process import truth_message
    from world.sim import Simulation
    from world.worldfile import load_world

    world = load_world("two_rooms")
    faults = parse_faults(
        {
            "faults": [
                {"kind": "loss", "p": 0.5, "start_s": 0.5, "end_s": 2.0},
                {"kind": "partition", "groups": [[0], [1]], "start_s": 2.0},
                {"kind": "blackout", "start_s": 100.0},
            ]
        }
    )
    sim = Simulation(world, 2, 1, None, faults)
    scorer = Scorer(Mission(world, 2, 1, faults))
    agents = [Onboard(i, 1) for i in range(2)]
    for tick in range(31):
        reading = sim.sense()
        scorer.on_truth(truth_message(sim, tick, tick == 30, reading.est))
        for i, agent in enumerate(agents):
            est = (float(reading.est[i, 0]), float(reading.est[i, 1]), float(reading.est[i, 2]))
            ranges = tuple(int(v) for v in reading.ranges_mm[i])
            frame = SensorFrame(tick, sim.t_s, i, ranges, est, tuple(reading.inbox[i]))
            sp, tel = agent.tick(frame)
            if tel is not None:
                scorer.on_telemetry(tel)
            sim.command(i, sp.vx, sp.vy, sp.yaw_rate, sp.radio)
        sim.step()
    write_summary(tmp_path / "summary.json", scorer.summary(1.0))
    written = json.loads((tmp_path / "summary.json").read_text())

    paths = _json_paths(written)
    assert paths <= schema_fields(Summary)
    windows = written["faults"]["observed"]["windows"]
    assert [w["reached"] for w in windows] == [True, True, False]
    assert windows[2] == {"index": 2, "kind": "blackout", "reached": False}
    assert written["summary_version"] == 1 and "process" not in written["faults"]


def test_that_floats_are_written_rounded_by_the_unit_of_their_key() -> None:
    from deploy.summary import to_json

    raw = {
        "t90_s": 119.00000000000001,
        "trans_err_m_median": 0.027450000000000002,
        "rot_err_deg_median": 0.07500000000000001,
        "map_wall_coverage": 0.937007874015748,
        "series": [[10.0004, 0.123456789]],
        "resync_after_s": [1.23456, None],
        "pairs": 3,
        "alive": True,
    }
    assert to_json(raw) == {
        "t90_s": 119.0,
        "trans_err_m_median": 0.02745,
        "rot_err_deg_median": 0.075,
        "map_wall_coverage": 0.93701,
        "series": [[10.0004, 0.12346]],
        "resync_after_s": [1.235, None],
        "pairs": 3,
        "alive": True,
    }


def test_that_the_options_name_the_fault_file_by_its_digest(tmp_path: Path) -> None:
    import hashlib

    import pytest

    from deploy.summary import OptionsSummary

    schedule = tmp_path / "faults.json"
    schedule.write_text('{"faults": []}')
    options = OptionsSummary.given({"duration_s": 30.0, "speed": 4.0}, schedule, True)

    assert options.faults_sha256 == hashlib.sha256(b'{"faults": []}').hexdigest()
    assert (options.faults_file, options.duration_s, options.viewer) == (str(schedule), 30.0, True)
    assert options.loss is None  # not told
    with pytest.raises(ValueError, match="unknown run options"):
        OptionsSummary.given({"durration_s": 30.0}, None, False)
