"""docs/summary.md documents every field of summary.json's schema, and nothing else."""

from __future__ import annotations

import dataclasses
import re
import types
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
