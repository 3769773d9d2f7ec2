"""Generated floor plans: closed, every room reached through doors a UAV passes, starts in
free space beside a wall; the same seed gives the same plan; bad sizes are one line, exit 2."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from deploy.cli import main
from world.generate import PlanConfig, PlanError, check_plan, generate
from world.geometry import distance_to_walls, thicken
from world.worldfile import load_world

CFG = PlanConfig()


@pytest.mark.parametrize("kind", ["office", "house"])
def test_that_plans_are_closed_connected_and_passable(kind: str) -> None:
    for seed in range(12):
        plan = generate(kind, seed)
        check_plan(plan)  # closed, every room's free space reached from the first start
        walls = thicken(np.asarray(plan["walls"], dtype=np.float64), plan["wall_thickness_m"])
        doors = np.asarray(plan["doors"], dtype=np.float64)
        assert len(doors) >= len(plan["rooms"]) - 1  # a tree of rooms needs one door fewer
        assert (doors[:, 2] >= CFG.door_min_m - 1e-9).all()
        assert (doors[:, 2] <= CFG.door_max_m + 1e-9).all()
        # the gap's centre is half its clear width from the nearest jamb (or farther)
        clear = distance_to_walls(walls, doors[:, :2])
        assert (clear >= doors[:, 2] / 2 - 1e-6).all(), (kind, seed)
        starts = np.asarray(plan["starts"], dtype=np.float64)
        assert len(starts) >= 4
        assert (distance_to_walls(walls, starts[:, :2]) >= 0.35).all()


def test_that_a_plan_has_about_the_area_asked_for() -> None:
    for area in (60.0, 90.0, 120.0):
        world = load_world_from(generate("office", 4, area_m2=area))
        assert 0.7 * area <= world.free.area_m2 <= area


def test_that_the_same_seed_gives_the_same_plan_and_another_seed_another() -> None:
    assert generate("house", 5) == generate("house", 5)
    assert generate("house", 5)["walls"] != generate("house", 6)["walls"]


def test_that_a_size_or_seed_that_cannot_make_a_plan_is_refused() -> None:
    with pytest.raises(PlanError, match="each side"):
        generate("office", 0, size=(3.0, 3.0))
    with pytest.raises(PlanError, match="seed"):
        generate("office", -1)


def test_that_the_command_writes_a_plan_a_mission_can_fly(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "office.json"
    assert main(["worlds", "--generate", "office", "--seed", "2", "--out", str(out)]) == 0
    assert "office_2" in capsys.readouterr().out
    world = load_world(str(out))
    assert world.name == "office_2" and len(world.starts) >= 4
    for argv, needle in (
        (["worlds", "--generate", "office", "--size", "3x3", "--out", str(out)], "each side"),
        (["worlds", "--generate", "house", "--area", "5", "--out", str(out)], "--area 5"),
        (["worlds", "--generate", "house"], "--out"),
    ):
        assert main(argv) == 2
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and needle in lines[0], lines


def load_world_from(plan: dict[str, object]):  # type: ignore[no-untyped-def]
    from world.worldfile import build_world

    return build_world(json.loads(json.dumps(plan)), "plan")


def test_that_a_swarm_explores_a_small_generated_office_to_its_last_room() -> None:
    # an 8 m x 6 m office (a corridor, three rooms through 0.7-1.2 m doors, furniture), three
    # UAVs for 180 s in process: nine tenths of the free space seen, no room left unseen (at
    # most one unseen region, under a third of the smallest room), no contact
    import agent.onboard as onboard
    from deploy.local import fly_local
    from world.worldfile import build_world

    plan = generate("office", 2, size=(8.0, 6.0))
    world = build_world(plan, plan["name"])
    params = onboard.AgentParams(map_size=world.map_cells_needed(3))
    s = fly_local(world, 3, 0, 180.0, agent_params=params).summary
    assert s["coverage"]["final"] > 0.90
    smallest_m2 = min((x1 - x0) * (y1 - y0) for x0, y0, x1, y1 in plan["rooms"])
    assert s["coverage"]["unseen_regions"] <= 1
    assert s["coverage"]["unseen_m2"] < smallest_m2 / 3
    assert s["safety"]["wall_contacts"] == 0 and s["safety"]["uav_contacts"] == 0
    assert s["safety"]["uav_min_distance_m"] >= 0.3
