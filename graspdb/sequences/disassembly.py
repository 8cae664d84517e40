"""Assembly sequences by disassembly: stances, removals and the disassembly graph.

An assembly of N parts, each at its pose in the assembly frame (a ``graspdb-task/2``
task), is planned backwards: take one part out at a time along a straight, collision-free
line (:mod:`graspdb.sequences.removal`) such that what remains still stands
(:mod:`graspdb.sequences.standing`),
down to one part resting alone on the table; the assembly sequence is that, reversed.
Everything here is a pure function of the parts, their poses, the gripper and the
parameters (no database, no randomness): the same inputs give identical rows.

Canonical order
---------------
Parts are ordered by geometry sha256, then by assembled pose (rounded to 1e-9), so the
order and the names of a task's parts change nothing: the rows are keyed by content
(:mod:`graspdb.sequences.assembled`, which also checks the assembled poses).

Stances
-------
How the whole assembly stands on the table: each stable placement of each part, with
the other parts where the assembly puts them, gives the assembly frame's pose on the
table (``frame``); placements giving the same frame up to a turn about the vertical are
one stance, and those that put a part below the table top are none. A stance is usable
when the whole assembly stands in it and some part rests on the table alone in one of
its stable placements (a *base*: where an assembly starts, at the task's ``at``).
Stances are ordered by how upright the assembly frame is (its z axis up first: the frame
the task was written in), then by how many bases they offer; the first
DISASSEMBLY_MAX_STANCES are searched.

The graph
---------
Nodes are sub-assemblies (bit masks over the canonical parts), edges removals; each edge
is checked once (:meth:`Disassembler.edge`): a free direction, what remains stands, and
a grasp valid at both ends of the path, else rejected with the reason. The search of
each stance's graph (a dive, then a widening, within a budget) is
:mod:`graspdb.sequences.disassembly_search`'s.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np

from graspdb import tolerances as tol
from graspdb.geometry.sweep import candidate_directions
from graspdb.grippers.gripper import Gripper
from graspdb.sequences.assembled import (
    DisassemblyParams,
    assembly_key,
    canonical_order,
    check_assembly,
    content_key,
)
from graspdb.sequences.disassembly_search import search_stance
from graspdb.sequences.removal import Removals, SeqPart
from graspdb.sequences.screw_removal import ScrewRemovals
from graspdb.sequences.standing import Standing, listing, members
from graspdb.store.records import CandidateStatus
from graspdb.store.rows import DisassemblyRows, EdgeRow, NodeRow, RemovalRow, StanceRow
from graspdb.transforms import inverse, transform_points

# Bump when the algorithm changes what it stores: every assembly's key changes.
DISASSEMBLY_VERSION = "2"  # 2: removals on the meshes where the pieces bulge (exact_sweep)
OK, REJECTED = CandidateStatus.OK, CandidateStatus.REJECTED


def disassembly_key(
    geometry: Sequence[str],
    build_keys: Sequence[str],
    poses: Sequence[np.ndarray],
    gripper_digest: str,
    params: DisassemblyParams,
    screws: Sequence | None = None,
) -> str:
    """The key of an assembly's rows (:func:`graspdb.sequences.assembled.assembly_key` with
    DISASSEMBLY_VERSION); screws : the parts' screw joints (None each: not threaded)."""
    return assembly_key(
        geometry, build_keys, poses, gripper_digest, params, DISASSEMBLY_VERSION, screws
    )


# ---------------------------------------------------------------------- the disassembler


class Disassembler:
    """Stances and removal checks of one assembly (module doc), parts in canonical order.

    parts : the parts;  poses : their (4, 4) poses in the assembly frame;  screws : per
    part its screw joint (``graspdb.parts.screw.Screw``) or None (threaded parts come off only
    by unscrewing: :mod:`graspdb.sequences.screw_removal`)
    """

    def __init__(
        self,
        parts: Sequence[SeqPart],
        poses: Sequence[np.ndarray],
        gripper: Gripper,
        params: DisassemblyParams | None = None,
        screws: Sequence | None = None,
    ):
        self.parts, self.poses = list(parts), [np.asarray(T, np.float64) for T in poses]
        self.params = params or DisassemblyParams()
        self.n = len(self.parts)
        self.full = (1 << self.n) - 1
        self.standing = Standing(self.parts, self.poses)
        self.candidates = self._stance_frames()
        ups = np.array([A[2, :3] for A, _, _ in self.candidates]).reshape(-1, 3)
        D = candidate_directions(self.params.n_directions, ups)
        self.up = [len(D) - len(ups) + k for k in range(len(ups))]
        self.removals = Removals(self.parts, self.poses, gripper, self.params, D)
        self.screws = list(screws) if screws is not None else [None] * self.n
        self.screwed = ScrewRemovals(self.parts, self.poses, gripper, self.params, D, self.screws)
        self.checks = 0

    # ------------------------------------------------------------ stances

    def _stance_frames(self) -> list[tuple[np.ndarray, int, int]]:
        """(frame, part, placement) of each distinct way the assembly can be put on the
        table with nothing below its top, in canonical order of (part, placement)."""
        verts = [
            transform_points(np.asarray(p.record.vertices, np.float64), T)
            for p, T in zip(self.parts, self.poses, strict=True)
        ]
        out, seen = [], set()
        for i, part in enumerate(self.parts):
            P = np.asarray(part.placements.part_in_table, np.float64).reshape(-1, 4, 4)
            for k in range(len(P)):
                base = P[k].copy()
                base[:2, 3] = 0.0
                A = base @ inverse(self.poses[i])
                key = tuple((np.round(A[2], 6) + 0.0).tolist())
                if key in seen:
                    continue
                low = min(float((v @ A[2, :3]).min() + A[2, 3]) for v in verts)
                if low < -self.params.table_tol:
                    continue
                seen.add(key)
                out.append((A, i, k))
        return out

    def _bases(self, A: np.ndarray) -> list[tuple[int, int]]:
        """(part, placement) of the parts resting on the table alone, in a stored stable
        placement, with the assembly in the stance ``A``."""
        out = []
        for j, part in enumerate(self.parts):
            X = A @ self.poses[j]
            P = np.asarray(part.placements.part_in_table, np.float64).reshape(-1, 4, 4)
            for k in range(len(P)):
                if (
                    np.abs(X[2, :3] - P[k][2, :3]).max() <= 1e-6
                    and abs(X[2, 3] - P[k][2, 3]) <= tol.REST_TOL
                ):
                    out.append((j, k))
                    break
        return out

    def stances(self) -> list[StanceRow]:
        """Every stance, usable ones first (by the module doc's order), then the others."""
        rows = []
        for sidx, (A, i, k) in enumerate(self.candidates):
            bases = self._bases(A)
            why = self.standing.stands(sidx, A, self.full)
            if why is None and not bases:
                why = (
                    "no part rests on the table alone in one of its stable placements: "
                    "nothing can be put down first"
                )
            status = OK if why is None else REJECTED
            rests = self.standing.rests_on(sidx, A, self.full)
            rows.append(
                StanceRow(sidx, i, k, A, status, why or "", float(A[2, 2]), bases, False, rests)
            )
        rows.sort(
            key=lambda r: (
                r.status is not OK, -round(r.score, 6), -len(r.bases), r.idx
            )
        )  # fmt: skip
        return rows

    # ------------------------------------------------------------ removals

    def edge(self, sidx: int, mask: int, p: int) -> EdgeRow:
        """Take part p out of the sub-assembly ``mask`` in stance ``sidx`` (one check)."""
        self.checks += 1
        if self.screws[p] is not None:  # a threaded part comes off only by unscrewing
            return self.screwed.edge(self, sidx, mask, p)
        A = self.candidates[sidx][0]
        others = [q for q in members(mask) if q != p]
        dirs = self.removals.directions(p, others, A)
        if not dirs.valid.any():
            why = self.removals.blocked_reason(p, dirs)
            return EdgeRow(sidx, mask, p, REJECTED, why, "blocked", 0.0)
        rest = mask & ~(1 << p)
        why = self.standing.stands(sidx, A, rest)
        if why:
            why = f"without {{{p}}}, {listing(others)} would not stand: {why}"
            return EdgeRow(sidx, mask, p, REJECTED, why, "falls", 0.0)
        rows = []
        D = self.removals.D
        for d in self.removals.choose(dirs, A, self.up[sidx]):
            r = float(dirs.retract[d])
            g = self.removals.grasps(p, others, A, d, r)
            if len(g):
                rows.append(RemovalRow(D[d].copy(), r, g))
        if not rows:
            why = (
                f"no grasp of {{{p}}} is valid both at its assembled pose among "
                f"{listing(others)} and at its retracted pose, along any of its "
                f"{int(dirs.valid.sum())} free directions tried"
            )
            return EdgeRow(sidx, mask, p, REJECTED, why, "grasps", 0.0)
        score = math.log2(1 + len(rows[0].grasps)) + float(rows[0].direction @ A[2, :3])
        return EdgeRow(sidx, mask, p, OK, "", "ok", score, rows)


def disassembly_rows(
    parts: Sequence[SeqPart],
    poses: Sequence[np.ndarray],
    gripper: Gripper,
    params: DisassemblyParams | None = None,
    screws: Sequence | None = None,
) -> DisassemblyRows:
    """Everything stored for an assembly (module doc).

    parts : the parts, in any order;  poses : (4, 4) each, in the assembly frame;
    screws : per part (same order) its screw joint or None; stored in the rows' params
    (``screws``, canonical order) when any part is threaded.
    Raises TaskError for interpenetrating or untouching assembled poses.
    """
    t0 = time.perf_counter()
    params = params or DisassemblyParams()
    geometry = [p.record.geometry_sha256 for p in parts]
    order = canonical_order(geometry, poses)
    parts = [parts[i] for i in order]
    poses = [np.asarray(poses[i], np.float64) for i in order]
    screws = [None] * len(parts) if screws is None else [screws[i] for i in order]
    threaded = any(s is not None for s in screws)
    names = [p.name for p in parts]
    labels = [f"{n}#{k}" for k, n in enumerate(names)]
    check_assembly(
        labels,
        [p.pieces for p in parts],
        poses,
        [float(getattr(p.record, "pieces_excess", None) or 0.0) for p in parts],
        params,
        meshes=[(p.record.vertices, p.record.faces) for p in parts],
        screws=screws,
    )
    dis = Disassembler(parts, poses, gripper, params, screws)
    stances = dis.stances()
    nodes: list[NodeRow] = []
    edges: list[EdgeRow] = []
    per_stance = []
    searched = 0
    for st in stances:
        if st.status is not OK or searched >= params.max_stances:
            continue
        if dis.checks >= params.max_checks:
            break
        st.searched = True
        searched += 1
        stats: dict = {}
        n, e = search_stance(dis, st, stats)
        nodes += n
        edges += e
        per_stance.append(dict(stance=st.idx, **stats))
    geometry = [p.record.geometry_sha256 for p in parts]
    return DisassemblyRows(
        key=disassembly_key(
            geometry,
            [p.build_key for p in parts],
            poses,
            gripper.digest(),
            params,
            screws if threaded else None,
        ),
        content=content_key(geometry, poses, screws if threaded else None),
        part_names=names,
        poses=poses,
        gripper_digest=gripper.digest(),
        params=dict(
            params.to_dict(),
            **({"screws": [s and s.to_dict() for s in screws]} if threaded else {}),
        ),
        stances=stances,
        nodes=nodes,
        edges=edges,
        stats=dict(
            checks=dis.checks,
            pair_sweeps=dis.removals.pair_sweeps,
            hand_checks=dis.removals.hand_checks,
            rest_calls=dis.standing.rest_calls,
            **({"helix_sweeps": dis.screwed.helix_sweeps} if threaded else {}),
            stances=per_stance,
        ),
        build_seconds=time.perf_counter() - t0,
    )
