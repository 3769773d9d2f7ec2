"""The tuning of what one agent does with the others (:class:`agent.swarm.Swarm`).

Periods are in ticks of :data:`protocol.messages.TICK_S`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from agent.alignment import AlignConfig
from protocol.messages import TICK_S


@dataclass(frozen=True)
class SwarmConfig:
    """The swarm's parameters; the defaults are what flies.

    Attributes:
        point_spacing_m: the sparse points sent over the radio: spacing [m] ...
        max_points: ... and at most this many.
        own_spacing_m: the receiver's own points (ICP's target) are denser: it has its whole
            map [m] ...
        own_max_points: ... and at most this many.
        min_own_points: a point set of fewer points is neither sent nor aligned.
        occupied_below: a map cell darker than this is a wall to the alignment (the
            planner's ``occupied_threshold`` in :mod:`agent.params`, 115, is looser: it keeps
            clear of fainter walls too).
        points_every: ticks between the point sets sent.
        transforms_every: ticks between broadcasts of the held transforms.
        align_every: ticks between alignment attempts with a neighbour before one is held ...
        realign_every: ... and between refinements of a held transform.
        search_every: the search budget refills by one search every this many ticks ...
        search_burst: ... and holds at most this many searches.
        confirm_m: a first fit is held once a later one agrees with it within this [m] ...
        confirm_rad: ... and this [rad].
        refine_jump_m: a refinement of a held transform moving it farther than this [m] ...
        refine_jump_rad: ... or turning it more than this [rad] is a miss.
        layout_search_m: with a start layout, the search and acceptance window around the
            layout's transform [m] ...
        layout_search_rad: ... and [rad] (the placement error).
        min_separation_m: two UAVs are never closer [m] (contact at 0.15 m, plus ICP error).
        sure_free: a map cell at least this bright is free space the map is sure of ...
        in_free_max: ... and a fit putting this many of the other's wall points (of at most
            ``max_points``) in such cells is an alias: walls where this agent has flown.
        pose_fresh_ticks: a neighbour's pose older than this is not used.
        resolve_every: ticks between re-resolutions of the transform chain (same edges).
        jump_m: a neighbour's pose that moves this much farther than a UAV can fly [m] ...
        max_speed_m_s: ... at this speed [m/s] says it restarted its map.
        restart_near_m: a silent neighbour that speaks again this close to a map's origin
            [m] ...
        restart_turn_rad: ... and heading [rad], while it was well away from it, restarted.
        align: the ICP parameters of the blind search; the refinement of a held transform
            and the layout-window search change only its search ranges.
    """

    point_spacing_m: float = 0.35
    max_points: int = 48
    own_spacing_m: float = 0.2
    own_max_points: int = 160
    min_own_points: int = 12
    occupied_below: int = 90
    points_every: int = 10
    transforms_every: int = 10
    align_every: int = 10
    realign_every: int = 50
    search_every: int = 10
    search_burst: int = 20
    confirm_m: float = 0.15
    confirm_rad: float = math.radians(3.0)
    refine_jump_m: float = 0.3
    refine_jump_rad: float = math.radians(5.0)
    layout_search_m: float = 0.15
    layout_search_rad: float = math.radians(8.0)
    min_separation_m: float = 0.25
    sure_free: int = 230
    in_free_max: int = 3
    pose_fresh_ticks: int = 20
    resolve_every: int = 5
    jump_m: float = 0.5
    max_speed_m_s: float = 0.5
    restart_near_m: float = 0.3
    restart_turn_rad: float = math.radians(10.0)
    align: AlignConfig = field(default_factory=AlignConfig)

    @property
    def max_step_m(self) -> float:
        """The farthest a UAV flies in one tick [m]."""
        return self.max_speed_m_s * TICK_S
