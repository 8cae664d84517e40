"""The dynamic regrasp graph of one part (the paper's Fig. 4) and its shortest paths.

Three layers of *circles*, each a pose of the part and the grasps usable there:
the initial pose (top), stable placements at the part's initial xy at evenly
sampled yaws (middle), and the goal (bottom: the base's final pose, or the other
part's retracted pose). A node is (circle, grasp).

Edges (weights: graspdb.tolerances TRANSFER_COST, REGRASP_COST, QUALITY_COST):
- *transfer*: the same grasp in two circles (carry the part from one pose to the
  other). Rather than joining every pair of circles that share a grasp (a clique
  per grasp), each node joins a per-grasp hub with half the transfer cost;
- *regrasp*: two grasps in one middle circle (put down, release, grasp again),
  through a per-circle hub with half the regrasp cost;
- the start joins every initial node, every goal node joins the end; both
  weighted by (1 - grasp quality) so better grasps are preferred.

The graph is *dynamic*: circles start unevaluated (their candidate grasps are
assumed feasible); a circle is evaluated (IK and collisions for its grasps)
only when a shortest path passes through it, the infeasible nodes are removed,
and the graph is searched again. Once a path is fully evaluated the motions
along it are planned; a motion that fails removes the node it leads to, and
the search goes on, until a plan is found or start and end are disconnected.
When no path is left, an *optimistic* search (the grasps evaluated circles have not
tried yet counted as valid) names the grasps worth trying next; when even it finds no
path, none exists within the circles' caps, and the search stops without trying the
rest.
A motion that only ran out of time is not a proof that the node is infeasible: the
node is *deferred* (taken out for now) and restored, with a larger time budget, when
the graph has no other path.

Graph nodes are internal to this module; callers name a node by (circle key, grasp).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from graspdb.errors import MotionError, PlanningError
from graspdb.tolerances import QUALITY_COST, REGRASP_COST, TRANSFER_COST


class Layer(StrEnum):
    """Which layer of the graph a circle is in."""

    INIT = "init"  # the part where it lies now
    MIDDLE = "middle"  # a stable placement at the part's initial xy, at one yaw
    GOAL = "goal"  # the part's goal (the base's final pose, the other's retracted pose)


class MotionFailed(MotionError):
    """A motion along a graph path failed; the node (circle key, grasp) it leads to is the
    one to take out. ``timed_out``: the motion only ran out of time (no proof). ``also``:
    other nodes the same failure proves infeasible (taken out with it)."""

    def __init__(
        self,
        message: str,
        node: tuple[str, int] | None,
        timed_out: bool = False,
        also: tuple[tuple[str, int], ...] = (),
    ):
        super().__init__(message)
        self.node = node
        self.timed_out = timed_out
        self.also = also


@dataclass(eq=False)
class Circle:
    """One circle: a part pose and its grasps.

    pose : (4, 4) world pose of the part;  candidates : (m,) grasp indices
    valid : grasp index -> arm configuration (7,) at the grasp [rad]
    """

    key: str
    layer: Layer
    pose: np.ndarray
    candidates: np.ndarray
    placement: int | None = None
    yaw: float = 0.0
    evaluated: bool = False
    valid: dict[int, np.ndarray] = field(default_factory=dict)
    reason: str = ""
    tried: int = 0  # IK attempts spent on this circle
    cursor: int = 0  # position in the circle's evaluation order
    order: np.ndarray | None = None  # evaluation order, fixed at the first evaluation
    exhausted: bool = False  # every candidate tried (or the per-circle caps reached)
    checked: set[int] = field(default_factory=set)  # tried out of order (``untried``)
    wrist_checked: bool = False  # its untried grasps with the wrist in the table: checked
    capped: bool = False  # a per-circle cap stopped it with candidates left untried
    unproven: int = 0  # its grasps that failed without a proof (``part_circles.Failed``)
    _untried: tuple = (None, frozenset())  # (state it was computed in, the set)

    def untried(self) -> frozenset[int]:
        """The candidates an evaluated circle could still offer: not yet tried, while
        its caps allow more (empty once exhausted)."""
        if self.exhausted or self.order is None:
            return frozenset()
        state = (self.cursor, len(self.checked))
        if self._untried[0] != state:
            self._untried = (state, frozenset(self.order[self.cursor :].tolist()) - self.checked)
        return self._untried[1]


class RegraspGraph:
    """The graph over circles. Evaluating circles (IK, collisions) is the caller's; the
    graph keeps the nodes, what was taken out and why, and finds shortest paths."""

    def __init__(self, circles: list[Circle], quality: np.ndarray, per_circle: int):
        self.circles = {c.key: c for c in circles}
        self.quality = np.asarray(quality, dtype=np.float64)
        self.per_circle = per_circle
        self.pruned: list[tuple[str, int, str]] = []  # (circle, grasp, why)
        self.deferred: dict[tuple[str, int], str] = {}  # timed out: (circle, grasp) -> why
        self._gone: set[tuple[str, int]] = set()  # pruned: never added again
        self.searches = 0
        self._nodes: dict[str, set[int]] = {c.key: set() for c in circles}
        self._cands: dict[str, set[int]] = {}  # unevaluated circles' candidates, as sets
        for c in circles:  # a circle evaluated before (shared between attempts): its grasps
            self._add_nodes(c, sorted(c.valid) if c.evaluated else c.candidates[:per_circle])
        for c in circles:
            if c.evaluated:
                self.set_valid(c)

    def _add_nodes(self, c: Circle, grasps) -> None:
        nodes = self._nodes[c.key]
        for g in grasps:
            g = int(g)
            if (c.key, g) not in self.deferred and (c.key, g) not in self._gone:
                nodes.add(g)

    def nodes_of(self, key: str) -> list[int]:
        return sorted(self._nodes[key])

    def set_valid(self, c: Circle) -> None:
        """Replace a circle's nodes by its evaluated, valid grasps, then let every
        unevaluated circle offer the grasps that could connect to it."""
        self._nodes[c.key] = {
            g for g in self._nodes[c.key] if g in c.valid and (c.key, g) not in self._gone
        }
        self._add_nodes(c, sorted(c.valid))
        c.evaluated = True
        valid = set(c.valid)
        if not valid:
            return
        for other in self.circles.values():
            if other.evaluated:
                continue
            cands = self._cands.get(other.key)
            if cands is None:
                cands = self._cands[other.key] = set(other.candidates.tolist())
            self._add_nodes(other, (cands & valid) - self._nodes[other.key])

    def _take_out(self, key: str, grasp: int) -> bool:
        nodes = self._nodes[key]
        if int(grasp) not in nodes:
            return False
        nodes.discard(int(grasp))
        return True

    def remove(self, node: tuple[str, int], why: str) -> None:
        """Take out the node (circle key, grasp) for good: it was proven infeasible."""
        key, grasp = node
        if self._take_out(key, grasp):
            self.pruned.append((key, int(grasp), why))
            self._gone.add((key, int(grasp)))  # the circle keeps it: another attempt may use it

    def defer(self, node: tuple[str, int], why: str) -> None:
        """Take out the node for now: a motion to it ran out of time (not a proof)."""
        key, grasp = node
        if self._take_out(key, grasp):
            self.deferred[(key, int(grasp))] = why

    def restore_deferred(self) -> int:
        """Put every deferred node back (to try again with more time); returns how many."""
        back = dict(self.deferred)
        self.deferred.clear()
        for (key, g), _why in back.items():
            c = self.circles[key]
            if g in c.valid or not c.evaluated:
                self._add_nodes(c, [g])
        return len(back)

    def shortest(self, optimistic: bool = False) -> list[tuple[str, int]] | None:
        """The cheapest start-to-end path as [(circle key, grasp)], or None.

        optimistic : also through the grasps evaluated circles have not tried yet
        (``Circle.untried``), as if they were valid: None then proves that no path
        exists within the circles' caps, whatever the untried grasps turn out to be.

        A path holds grasp g0 from the initial circle, regrasps in k middle circles and
        reaches the goal holding gk; it costs (k + 1) TRANSFER + k REGRASP +
        QUALITY ((1 - q0) + (1 - qk)) (the module doc's edges). The quality term is
        below one transfer, so the cheapest path has the fewest regrasps and, among
        those, the best end grasps: a search by levels of regrasps over the circle x
        grasp incidence matrix finds it exactly (ties: lowest grasp index, then circle
        order), without walking a node graph.
        """
        self.searches += 1
        nodes = self._nodes
        if optimistic:
            nodes = {
                k: (v | {g for g in self.circles[k].untried() if (k, g) not in self._gone})
                if self.circles[k].evaluated
                else v
                for k, v in nodes.items()
            }
        init = [k for k, c in self.circles.items() if c.layer is Layer.INIT]
        goal = [k for k, c in self.circles.items() if c.layer is Layer.GOAL]
        mids = [k for k, c in self.circles.items() if c.layer is Layer.MIDDLE and nodes[k]]
        if not init or not goal or not nodes[init[0]] or not nodes[goal[0]]:
            return None
        start, end = nodes[init[0]], nodes[goal[0]]
        grasps = np.array(sorted(set().union(start, end, *(nodes[k] for k in mids))))
        col = {int(g): i for i, g in enumerate(grasps)}
        M = np.zeros((len(mids), len(grasps)), dtype=bool)  # middle circle x grasp
        for r, k in enumerate(mids):
            M[r, [col[g] for g in nodes[k]]] = True
        bad = QUALITY_COST * (1.0 - self.quality[grasps])  # (G,) an end grasp's cost
        at_goal = np.zeros(len(grasps), dtype=bool)
        at_goal[[col[g] for g in end]] = True
        # off[g]: the cheapest start cost of a path holding g after the current number of
        # regrasps; via[g] = (circle row, previous grasp) it was reached by
        off = np.full(len(grasps), np.inf)
        idx = [col[g] for g in start]
        off[idx] = bad[idx]
        reached = np.isfinite(off)
        via: list[dict[int, tuple[int, int]]] = [{}]
        used = np.zeros(len(mids), dtype=bool)
        frontier = reached.copy()
        while True:
            total = np.where(at_goal & frontier, off + bad, np.inf)
            if np.isfinite(total).any():
                return self._unwind(int(np.argmin(total)), via, mids, grasps, init[0], goal[0])
            if not len(mids):
                return None
            # circles entered holding a frontier grasp: the best such grasp per circle
            cost = np.where(M & frontier, off, np.inf)  # (C, G)
            best = cost.argmin(axis=1)
            best_off = cost[np.arange(len(mids)), best]
            open_ = np.isfinite(best_off) & ~used
            if not open_.any():
                return None
            used |= open_
            # grasps taken up there that no cheaper level reached: the next frontier
            cand = np.where(M & open_[:, None], best_off[:, None], np.inf)  # (C, G)
            row = cand.argmin(axis=0)
            new_off = cand[row, np.arange(len(grasps))]
            new = np.isfinite(new_off) & ~reached
            if not new.any():
                return None
            off = np.where(new, new_off, off)
            via.append({int(g): (int(row[g]), int(best[row[g]])) for g in np.flatnonzero(new)})
            reached |= new
            frontier = new

    def _unwind(self, g: int, via, mids, grasps, init: str, goal: str) -> list[tuple[str, int]]:
        """The path ending at the goal holding grasp column ``g`` (see `shortest`)."""
        path = [(goal, int(grasps[g]))]
        for level in reversed(via[1:]):
            r, prev = level[g]
            path += [(mids[r], int(grasps[g])), (mids[r], int(grasps[prev]))]
            g = prev
        path.append((init, int(grasps[g])))
        return path[::-1]

    def size(self) -> dict:
        n = {k: len(v) for k, v in self._nodes.items()}
        mids = [k for k, c in self.circles.items() if c.layer is Layer.MIDDLE and n[k]]
        hubs = len(set().union(*self._nodes.values())) + len(mids)
        return dict(
            nodes=2 + sum(n.values()) + hubs,
            edges=2 * sum(n.values()),
            circles=len(self.circles),
            evaluated=sum(c.evaluated for c in self.circles.values()),
            pruned=len(self.pruned),
            deferred=len(self.deferred),
            searches=self.searches,
        )

    def describe(self, chosen: list[tuple[str, int]] | None) -> dict:
        """The graph for the plan's ``search`` (and the Fig. 4 drawing)."""
        return dict(
            circles=[
                dict(
                    key=c.key,
                    layer=str(c.layer),
                    placement=c.placement,
                    yaw_deg=round(math.degrees(c.yaw), 1),
                    evaluated=c.evaluated,
                    candidates=[int(g) for g in c.candidates[: self.per_circle]],
                    valid=sorted(int(g) for g in c.valid),
                    reason=c.reason,
                )
                for c in self.circles.values()
            ],
            pruned=[dict(circle=k, grasp=int(g), why=w) for k, g, w in self.pruned],
            path=[dict(circle=k, grasp=int(g)) for k, g in (chosen or [])],
            size=self.size(),
        )


def path_cost(path: list[tuple[str, int]], quality: np.ndarray) -> float:
    """A node path's cost in the graph's units (transfers, regrasps, grasp quality)."""
    holds = path_holds(path)
    if not holds:
        return 0.0
    q0, q1 = quality[holds[0][0]], quality[holds[-1][0]]
    return (
        TRANSFER_COST * len(holds)
        + REGRASP_COST * (len(holds) - 1)
        + QUALITY_COST * ((1 - q0) + (1 - q1))
    )


def reachable(hand_poses: np.ndarray, robot) -> np.ndarray:
    """(n,) bool: hand origins within the robot's reach of its shoulder (a necessary test).

    robot : a planner.robot.arm.Robot (``base``, ``shoulder_in_base``, ``reach`` from its URDF).
    """
    shoulder = robot.base[:3, :3] @ robot.shoulder_in_base + robot.base[:3, 3]
    d = np.linalg.norm(hand_poses[:, :3, 3] - shoulder, axis=1)
    return d <= robot.reach


def prioritise(
    cands: np.ndarray, quality: np.ndarray, preferred: set[int] | list[set[int]]
) -> np.ndarray:
    """Candidate grasps in evaluation order: those valid in already evaluated circles
    first, taking turns between the circles (so a middle circle keeps grasps that
    connect to the initial pose *and* to the goal), each by quality; then the rest."""
    cands = np.asarray(cands, dtype=np.int64)
    by_q = cands[np.lexsort((cands, -quality[cands]))]
    groups = [preferred] if isinstance(preferred, set) else list(preferred)
    # vectorised (a circle offers thousands of grasps): the turns are the entries ordered
    # by (rank in its list, list), each grasp kept where it first comes
    # (membership by a mask over the grasp indices: np.isin sorts, and this runs per circle)
    lists = [by_q[_member(grp, len(quality))[by_q]] for grp in groups if grp]
    first = np.zeros(0, dtype=np.int64)
    if lists:
        turns = np.concatenate(lists)[
            np.lexsort(
                (
                    np.concatenate([np.full(len(x), i) for i, x in enumerate(lists)]),
                    np.concatenate([np.arange(len(x)) for x in lists]),
                )
            )
        ]
        _, at = np.unique(turns, return_index=True)
        first = turns[np.sort(at)]
    return np.concatenate([first, by_q[~_member(first, len(quality))[by_q]]])


def _member(grasps: set[int] | np.ndarray, n: int) -> np.ndarray:
    """(n,) bool: which of the grasp indices 0..n-1 are in ``grasps`` (others ignored)."""
    mask = np.zeros(n, dtype=bool)
    if isinstance(grasps, set):
        grasps = np.fromiter(grasps, np.int64, len(grasps))
    mask[grasps[(grasps >= 0) & (grasps < n)]] = True
    return mask


def chain_costs(
    init: np.ndarray, goal: np.ndarray, placements: list[np.ndarray], n: int
) -> tuple[np.ndarray, np.ndarray]:
    """Fewest regrasps over the stored model, every offered grasp taken as valid (no IK,
    any yaw): ``from_init (n,)``, the regrasps from the initial pose to holding grasp g,
    and ``to_goal (n,)``, from holding g to the goal (inf: none). ``init``, ``goal``:
    the grasp indices usable there; ``placements``: each placement's (table-clearing)
    grasp indices; n: the part's grasp count. A grasp g at placement p lies on a chain
    of ``from_init[g] + 1 + to_goal[p's best]`` regrasps (or the other way round)."""
    M = np.zeros((len(placements), n), dtype=bool)  # placement x grasp
    for p, g in enumerate(placements):
        M[p, np.asarray(g, dtype=np.int64)] = True
    return _levels(init, M, n), _levels(goal, M, n)


def _levels(ends: np.ndarray, M: np.ndarray, n: int) -> np.ndarray:
    """(n,) regrasps from holding one of ``ends`` to holding each grasp (see chain_costs):
    a breadth-first search over the placement x grasp incidence ``M (m, n)``."""
    d = np.full(n, np.inf)
    frontier = np.zeros(n, dtype=bool)
    frontier[np.asarray(ends, dtype=np.int64)] = True
    d[frontier] = 0.0
    used = np.zeros(len(M), dtype=bool)
    k = 0
    while frontier.any() and len(M):
        k += 1
        enter = M[:, frontier].any(axis=1) & ~used  # placements put down in, holding one
        used |= enter
        frontier = M[enter].any(axis=0) & ~np.isfinite(d)  # grasps taken up there
        d[frontier] = k
    return d


def by_chain(order: np.ndarray, cost: np.ndarray) -> np.ndarray:
    """``order`` (grasp indices) stably sorted by ``cost`` (per grasp index): grasps on
    the fewest-regrasp chains first, the given order within a cost."""
    order = np.asarray(order, dtype=np.int64)
    return order[np.argsort(cost[order], kind="stable")]


def path_holds(path: list[tuple[str, int]]) -> list[tuple[int, str, str]]:
    """A node path -> holds [(grasp, from circle, to circle)]; consecutive holds are
    joined by a regrasp in the circle where one ends and the next starts."""
    holds = []
    i = 0
    while i + 1 < len(path):
        (c0, g0), (c1, g1) = path[i], path[i + 1]
        if g0 == g1 and c0 != c1:
            holds.append((g0, c0, c1))
            i += 1
        elif c0 == c1:
            i += 1  # a regrasp: the next hold starts here
        else:
            raise PlanningError(f"malformed regrasp path at {path[i]} -> {path[i + 1]}")
    return holds


__all__ = [
    "Circle",
    "by_chain",
    "chain_costs",
    "Layer",
    "MotionFailed",
    "RegraspGraph",
    "path_cost",
    "path_holds",
    "prioritise",
    "reachable",
]
