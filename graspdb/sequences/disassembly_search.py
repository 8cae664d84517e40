"""The search of one stance's disassembly graph: the dive, the widening, complete nodes.

The graph's nodes are sub-assemblies (bit masks over the canonical parts), its edges
removals, each checked once by :meth:`graspdb.sequences.disassembly.Disassembler.edge` (where the
graph's rows are assembled: :func:`graspdb.sequences.disassembly.disassembly_rows`). The search,
per stance, from the whole assembly:

1. a dive: depth first, one removal checked at a time, the parts highest in the stance
   first (what lies on others comes off before them), backtracking from dead ends: N - 1
   checks when the top part can always come off (a stack, pegs in a plate), where ASAP's
   random-order baseline needs many more (``bench/bench_sequence.py``);
2. then it widens the graph: best first, every removal of the sub-assembly with the
   fewest parts whose removals so far scored best (a removal's score: log2 of its grasps
   plus how upward it leaves), so the online search gets alternatives for its first
   steps first.

Both stop after DISASSEMBLY_NODES_PER_PART x N sub-assemblies per stance, or
DISASSEMBLY_MAX_CHECKS removal checks in all: the graph grows as O(N) expanded nodes and
O(N^2) removal checks per stance, where the full graph has up to 2^N nodes and
N 2^(N-1) removals (N independent parts). A node is *complete* when removals lead from
it to a base: the online planner follows complete nodes only.
"""

from __future__ import annotations

import heapq
import math
import time
from collections.abc import Sequence
from typing import Protocol

import numpy as np

from graspdb.sequences.assembled import DisassemblyParams
from graspdb.sequences.removal import SeqPart
from graspdb.sequences.standing import Standing, members
from graspdb.store.records import CandidateStatus
from graspdb.store.rows import EdgeRow, NodeRow, StanceRow

OK = CandidateStatus.OK


class StanceGraph(Protocol):
    """What the search uses of :class:`graspdb.sequences.disassembly.Disassembler` (which
    calls it): the parts in canonical order, their poses, the stances' candidate frames,
    the standing checks, the removal check of an edge and its count."""

    params: DisassemblyParams
    parts: list[SeqPart]
    poses: list[np.ndarray]
    n: int
    full: int
    standing: Standing
    candidates: Sequence[tuple[np.ndarray, int, int]]
    checks: int

    def edge(self, sidx: int, mask: int, p: int) -> EdgeRow: ...


def search_stance(
    dis: StanceGraph, stance: StanceRow, stats: dict
) -> tuple[list[NodeRow], list[EdgeRow]]:
    """The disassembly graph of one stance (module doc); ``stats`` gets its counts.

    Long on purpose: the dive and the widening share one memo of the edges and nodes
    checked so far (the ``edge`` closure) and the budget, in the module doc's order."""
    sidx, prm = stance.idx, dis.params
    bases = {j for j, _ in stance.bases}
    nodes = {dis.full: _node(dis, sidx, dis.full, bases)}
    edges: dict[tuple[int, int], EdgeRow] = {}
    budget = prm.nodes_per_part * dis.n
    t0, c0 = time.perf_counter(), dis.checks
    # top first: what lies on others comes off before them
    top = np.argsort(-np.round(_heights(dis, stance.frame), 9), kind="stable")

    def edge(mask: int, p: int) -> EdgeRow:
        if (mask, p) not in edges:
            edges[(mask, p)] = dis.edge(sidx, mask, p)
            child = mask & ~(1 << p)
            if child not in nodes:
                nodes[child] = _node(dis, sidx, child, bases)
        return edges[(mask, p)]

    # 1. the dive: depth first, one removal checked at a time, top parts first
    dead: set[int] = set()
    visits = [0]

    def dive(mask: int) -> bool:
        if nodes[mask].base:
            return True
        visits[0] += 1
        if visits[0] > budget or dis.checks >= prm.max_checks:
            return False
        for p in top.tolist():
            if not mask >> p & 1:
                continue
            if (mask, p) not in edges and dis.checks >= prm.max_checks:
                return False
            if edge(mask, p).status is OK:
                child = mask & ~(1 << p)
                if child not in dead and dive(child):
                    return True
        dead.add(mask)
        return False

    found = dive(dis.full)
    first = (
        dict(checks=dis.checks - c0, seconds=round(time.perf_counter() - t0, 4)) if found else None
    )
    # 2. widen: every removal of the best sub-assemblies, fewest parts first
    score = {dis.full: 0.0}
    heap = [(dis.n, 0.0, dis.full)]
    expanded = 0
    while heap:
        if expanded >= budget or dis.checks >= prm.max_checks:
            break
        k, _, mask = heapq.heappop(heap)
        node = nodes[mask]
        if node.expanded or k == 1:
            continue
        node.expanded = True
        expanded += 1
        for p in members(mask):
            e = edge(mask, p)
            if e.status is not OK:
                continue
            child = mask & ~(1 << p)
            s = score[mask] + e.score
            if s > score.get(child, -math.inf):
                score[child] = s
                heapq.heappush(heap, (k - 1, -s, child))
    out = sorted(edges.values(), key=lambda e: (-bin(e.parent).count("1"), e.parent, e.part))
    _complete(nodes, out)
    stats.update(
        expanded=expanded,
        checks=dis.checks - c0,
        truncated=bool(heap) and any(not nodes[m].expanded for _, _, m in heap),
        first_sequence=first,
        seconds=round(time.perf_counter() - t0, 4),
    )
    ordered = sorted(nodes.values(), key=lambda n: (-bin(n.mask).count("1"), n.mask))
    return ordered, out


def _node(dis: StanceGraph, sidx: int, mask: int, bases: set[int]) -> NodeRow:
    why = dis.standing.stands(sidx, dis.candidates[sidx][0], mask)
    single = mask & (mask - 1) == 0
    base = single and why is None and mask.bit_length() - 1 in bases
    return NodeRow(sidx, mask, why is None, why or "", False, base, base)


def _heights(dis: StanceGraph, A: np.ndarray) -> np.ndarray:
    """(n,) each part's centre of mass height in the stance [m]."""
    return np.array(
        [
            float((A @ T)[2, :3] @ p.record.com + (A @ T)[2, 3])
            for p, T in zip(dis.parts, dis.poses, strict=True)
        ]
    )


def _complete(nodes: dict[int, NodeRow], edges: list[EdgeRow]) -> None:
    """Mark the nodes from which ok removals lead to a base."""
    out: dict[int, list[int]] = {}
    for e in edges:
        if e.status is OK:
            out.setdefault(e.parent, []).append(e.parent & ~(1 << e.part))
    for mask in sorted(nodes, key=lambda m: bin(m).count("1")):
        node = nodes[mask]
        node.complete = node.base or any(nodes[c].complete for c in out.get(mask, []))
