"""The A/B tool: both trees fly, in turn, and each pair's ratio is printed."""

from __future__ import annotations

from pathlib import Path

import pytest

from bench.ab import main

ROOT = Path(__file__).resolve().parents[1]


def test_that_ab_flies_both_trees_in_turn_and_prints_their_pair_ratios(
    capsys: pytest.CaptureFixture[str],
) -> None:
    run = ["--world", "two_rooms", "--agents", "2", "--duration", "1", "--seed", "3"]
    assert main([str(ROOT), str(ROOT), "--pairs", "1", "--", *run]) == 0
    out = capsys.readouterr().out.splitlines()
    flown = [line[0] for line in out if line.startswith(("A {", "B {"))]
    assert flown == ["A", "B"]
    ratios = [line for line in out if "B/A per pair" in line]
    assert [line.split()[0] for line in ratios] == ["cpu_s", "mission_s"]


def test_that_ab_refuses_a_folder_that_is_not_a_tree(tmp_path: Path) -> None:
    with pytest.raises(SystemExit) as exc:
        main([str(tmp_path), str(ROOT), "--pairs", "1"])
    assert exc.value.code == 2
