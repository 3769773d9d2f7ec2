"""A user's world or fault file is read with bounds: a huge, endless, deep or wall-laden file
gives one line naming it and exit status 2, never a hang, a traceback or the OOM killer."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from deploy.cli import main
from protocol.jsonfile import JsonFileError, nesting_depth, read_json
from world.worldfile import MAX_WALLS

BOX = [[0, 0, 4, 0], [4, 0, 4, 4], [4, 4, 0, 4], [0, 4, 0, 0]]


def _one_line_exit_2(argv: list[str], capsys: pytest.CaptureFixture[str], *needles: str) -> None:
    code = main(argv)
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(lines) == 1, lines
    for needle in needles:
        assert needle in lines[0], lines[0]


def test_that_an_endless_device_as_world_is_refused_at_once(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    _one_line_exit_2(
        ["run", "--world", "/dev/zero", "--out", str(tmp_path / "o")], capsys, "/dev/zero",
        "not a regular file",
    )  # fmt: skip


@pytest.mark.parametrize(
    "argv",
    [
        ["run", "--faults", "/dev/zero"],
        ["slam-log", "/dev/zero"],
        ["view", "/dev/zero"],
    ],
)
def test_that_an_endless_device_as_any_input_file_is_named_not_a_regular_file(
    argv: list[str], capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    out = [] if argv[0] == "view" else ["--out", str(tmp_path / "o")]
    _one_line_exit_2([*argv, *out], capsys, "/dev/zero", "not a regular file")


def test_that_deeply_nested_json_is_refused_for_worlds_and_faults(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000)
    out = str(tmp_path / "o")
    _one_line_exit_2(["run", "--world", str(deep), "--out", out], capsys, str(deep), "nested")
    _one_line_exit_2(["run", "--faults", str(deep), "--out", out], capsys, str(deep), "nested")


def test_that_a_file_over_the_size_cap_is_refused(tmp_path: Path) -> None:
    big = tmp_path / "big.json"
    big.write_text(json.dumps({"walls": BOX, "pad": "x" * 2000}))
    with pytest.raises(JsonFileError, match="larger than 1,000 bytes"):
        read_json(big, max_bytes=1000)
    assert read_json(big, max_bytes=10_000)["walls"] == BOX


def test_that_a_world_with_too_many_walls_names_the_file_and_the_limit(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    walls = BOX + [[1.0, 1.0 + 1e-4 * i, 1.05, 1.0 + 1e-4 * i] for i in range(MAX_WALLS)]
    path = tmp_path / "walls.json"
    path.write_text(json.dumps({"walls": walls, "starts": [[2, 2, 0]]}))
    _one_line_exit_2(
        ["run", "--world", str(path), "--out", str(tmp_path / "o")], capsys, str(path),
        f"{MAX_WALLS:,} allowed",
    )  # fmt: skip


def test_that_a_world_too_large_to_grid_names_its_file(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    path = tmp_path / "huge.json"
    path.write_text(
        json.dumps({"walls": [[0, 0, 1000, 0], [0, 0, 0, 1000]], "starts": [[1, 1, 0]]})
    )
    _one_line_exit_2(
        ["run", "--world", str(path), "--out", str(tmp_path / "o")], capsys, str(path), "allowed"
    )


def test_that_nesting_depth_ignores_brackets_inside_strings() -> None:
    assert nesting_depth('{"a": [1, [2]], "b": "[[[[\\"]]"}') == 3
    assert nesting_depth("[]") == 1 and nesting_depth('"x"') == 0
