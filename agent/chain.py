"""SE(2) transforms between agents' map frames, and the chain that composes them.

Transforms follow :mod:`protocol.geometry`: ``T_a<-b`` maps frame ``b`` into frame ``a``.

The paper chains the ICP transforms of predetermined neighbours so that every agent can
express every other agent's pose in its own map. :class:`TransformChain` generalises this to a
graph: an agent holds the transforms it computed itself (ICP against the points it heard)
and the transforms it heard others broadcast; :meth:`TransformChain.resolve` composes along
the cheapest known path (fewest hops, then freshest and lowest-residual edges), so that a
missing link is bridged by any other path. Pure: no I/O, no clock of its own
(ticks are passed in).
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from protocol.geometry import compose, identity, invert, wrap_angle

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Edge:
    """A known transform ``T_to<-frm`` between two agents' map frames.

    Attributes:
        to: id of the target frame.
        frm: id of the source frame.
        T: ``(3,)`` ``T_to<-frm`` [m, m, rad].
        tick: tick at which it was computed (freshness).
        residual_m: ICP residual [m]; lower is better.
    """

    to: int
    frm: int
    T: FloatArray
    tick: int
    residual_m: float = 0.0
    T_inv: FloatArray = field(init=False, compare=False, repr=False)
    """``T_frm<-to`` (`invert` of ``T``), kept with the edge: the search uses both directions."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "T_inv", invert(self.T))


@dataclass(frozen=True)
class ChainConfig:
    """The cost of a path: each edge costs ``hop_cost + residual_m / residual_scale_m + age /
    age_scale_ticks`` (age in ticks)."""

    hop_cost: float = 1.0
    residual_scale_m: float = 0.05
    age_scale_ticks: float = 600.0


class TransformChain:
    """The transforms one agent knows, as an undirected graph over agent ids.

    Each ordered pair ``(to, frm)`` keeps its newest edge (a newer tick replaces an older one;
    at equal ticks the lower residual wins). The two directions of a pair are separate entries
    (agent i computes ``T_i<-j``, agent j computes ``T_j<-i``) and the search may use either,
    inverted as needed. :meth:`resolve` returns the composition along the cheapest path
    (Dijkstra over the costs of :class:`ChainConfig`; for a handful of agents the cost is
    negligible).
    """

    def __init__(self, config: ChainConfig | None = None) -> None:
        self.config = config if config is not None else ChainConfig()
        self._edges: dict[tuple[int, int], Edge] = {}
        #: changes whenever the set of held (to, frm, tick) does: a cheap key for callers
        #: that cache what they derive from the edges
        self.version = 0

    def add(self, to: int, frm: int, T: ArrayLike, tick: int, residual_m: float = 0.0) -> bool:
        """Record ``T_to<-frm``; returns whether it was kept (not older/worse than the held one)."""
        if to == frm:
            return False
        t = np.asarray(T, dtype=np.float64).reshape(3).copy()
        t[2] = float(wrap_angle(t[2]))
        new = Edge(to, frm, t, int(tick), float(residual_m))
        old = self._edges.get((to, frm))
        if old is not None and (
            old.tick > new.tick or (old.tick == new.tick and old.residual_m < new.residual_m)
        ):
            return False
        self._edges[(to, frm)] = new
        if old is None or old.tick != new.tick:
            self.version += 1
        return True

    def forget_agent(self, agent: int) -> None:
        """Forget every edge touching ``agent`` (it restarted with a new map)."""
        for key in [k for k in self._edges if agent in k]:
            del self._edges[key]
            self.version += 1

    def __len__(self) -> int:
        """How many edges are held."""
        return len(self._edges)

    def edges(self) -> list[Edge]:
        """All held edges (e.g. to broadcast), sorted by (to, frm)."""
        return [self._edges[k] for k in sorted(self._edges)]

    def direct(self, to: int, frm: int) -> Edge | None:
        """The held edge ``T_to<-frm`` itself, if any."""
        return self._edges.get((to, frm))

    def _cost(self, e: Edge, now: int) -> float:
        c = self.config
        age = max(0, now - e.tick)
        return c.hop_cost + e.residual_m / c.residual_scale_m + age / c.age_scale_ticks

    def _adjacency(self, now: int) -> dict[int, list[tuple[int, float, FloatArray]]]:
        """For each node a: (b, cost, T_a<-b) using each edge in both directions."""
        adj: dict[int, list[tuple[int, float, FloatArray]]] = {}
        for e in self._edges.values():
            c = self._cost(e, now)
            adj.setdefault(e.to, []).append((e.frm, c, e.T))
            adj.setdefault(e.frm, []).append((e.to, c, e.T_inv))
        return adj

    def resolve_all(self, i: int, now: int) -> dict[int, FloatArray]:
        """``{j: T_i<-j}`` for every agent j reachable from i (including ``i: identity``)."""
        adj = self._adjacency(now)
        best: dict[int, float] = {i: 0.0}
        out: dict[int, FloatArray] = {}
        # an entry holds its parent's transform and the edge's: composed only when it wins
        heap: list[tuple[float, int, int, FloatArray, FloatArray | None]] = [
            (0.0, 0, i, identity(), None)
        ]
        counter = 1
        while heap:
            cost, _, node, T_i_parent, T_parent_node = heapq.heappop(heap)
            if node in out:
                continue
            T_i_node = T_i_parent if T_parent_node is None else compose(T_i_parent, T_parent_node)
            out[node] = T_i_node
            for nb, c, T_node_nb in adj.get(node, []):
                nc = cost + c
                if nb not in out and nc < best.get(nb, np.inf):
                    best[nb] = nc
                    heapq.heappush(heap, (nc, counter, nb, T_i_node, T_node_nb))
                    counter += 1
        return out

    def resolve(self, i: int, j: int, now: int) -> FloatArray | None:
        """``T_i<-j`` composed along the cheapest known path, or ``None`` when unreachable."""
        return self.resolve_all(i, now).get(j)
