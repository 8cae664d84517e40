"""Removing one part from a sub-assembly: the straight lines along which it leaves the
parts that stay, what blocks the others, and the grasps that hold it at both ends.

Conventions of docs/internals.md (poses (4, 4) float64, metres). ``poses[i]`` is part
i's mesh frame in the assembly frame; a stance's ``frame`` is the assembly frame in the
table frame (z up, z = 0 the table top, see :mod:`graspdb.sequences.disassembly`).

Directions (exact: :func:`graspdb.geometry.sweep.pair_sweep`)
----------------------------------------------------
How part p meets part q when it moves does not depend on which other parts are there,
so it is computed once per pair (one Minkowski difference per piece pair serves p moving
and q moving: opposite directions), over the candidate directions D (the 6 axes, a
Fibonacci sphere and each stance's table normal, all in the assembly frame). Removing p
from a sub-assembly along d:

- it travels ``r(d) = max(retract_min, retract_extra + the last s at which it is within
  clear_gap of a part that stays)``, counting every part it comes within clear_gap of
  before r (a fixed point: r only grows), so the retracted pose is clear of them all by
  clear_gap, as a sampling planner needs;
- it is blocked by q if it would go deeper into q than contact before r(d), and by the
  table (in a stance) if its lowest point would go below the table top;
- d is a removal direction when nothing blocks it. Only the parts whose bounding boxes
  come within r of p's are swept against it (the others cannot be met), so the result is
  exact for the straight path to the retracted pose.
- a pair with a part whose pieces stick out of its mesh by more than CAD_CONTACT_TOL
  (coacd's) is swept on the meshes instead, certified (:mod:`graspdb.geometry.exact_sweep`).

Grasps
------
As for a pair (graspdb/pairs/assembly.py): the grasps whose open hand is free of the parts
that stay at the assembled and at the retracted pose, whose closed hand is free of them
along the whole path (their pieces swept by ``-r d``: exact for a translation), and
whose hand (open and closed) is ``table_clearance`` above the table at both poses. The
per-pair hand checks are cached by (part, other, direction, distance), so that a
removal checked from many sub-assemblies costs one AND over the parts that stay.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from scipy.spatial import ConvexHull

from graspdb import tolerances as tol
from graspdb.geometry.exact_sweep import line_sweep, needs_exact
from graspdb.geometry.sweep import pair_sweep
from graspdb.grippers.gripper import Gripper
from graspdb.grippers.hand import HandCollision, hand_min_z, open_finger
from graspdb.pairs.pairparams import GraspsLike, PartLike, PlacementsLike
from graspdb.transforms import Piece, inverse, transform_points

AXES = ("+x", "-x", "+y", "-y", "+z", "-z")  # the first six candidate directions


def _placed(pieces: Sequence[Piece], T: np.ndarray) -> list[Piece]:
    """Convex pieces moved by the pose T (4, 4)."""
    return [(transform_points(np.asarray(v, np.float64), T), np.asarray(f)) for v, f in pieces]


def _swept(pieces: Sequence[Piece], shift: np.ndarray) -> list[Piece]:
    """Each convex piece swept by the translation ``shift (3,)``: the hull of both ends."""
    out = []
    for v, _ in pieces:
        pts = np.vstack([v, v + shift])
        hull = ConvexHull(pts)
        remap = np.full(len(pts), -1, dtype=np.int64)
        remap[hull.vertices] = np.arange(len(hull.vertices))
        out.append((pts[hull.vertices], remap[hull.simplices].astype(np.int64)))
    return out


class RemovalParams(Protocol):
    """What is used of :class:`graspdb.sequences.disassembly.DisassemblyParams`."""

    contact_tol: float
    clear_gap: float
    retract_extra: float
    retract_min: float
    table_tol: float
    table_clearance: float
    max_directions: int
    direction_dedup: float


class StoredPlacements(PlacementsLike, Protocol):
    grasps: list[np.ndarray]  # per placement: grasps clearing the table there


@dataclass(eq=False)
class SeqPart:
    """One part of an assembly as the builder sees it (a stored part, read back).

    record : name, vertices (n, 3), faces, com (3,), volume, geometry_sha256, build_key,
        pieces_excess;  grasps : one gripper's, hand_in_part (g, 4, 4), width (g,),
        clearance (g,), quality (g,);  placements : part_in_table (k, 4, 4), margin (k,),
        grasps (per placement: the grasps clearing the table);  pieces : convex pieces,
        part frame;  grasps_key : the build key of its grasps (a grasp set's).
    """

    record: PartLike
    grasps: GraspsLike
    placements: StoredPlacements
    pieces: list[Piece]
    grasps_key: str = ""  # the build key of its grasps (a grasp set's: part and gripper)

    @property
    def name(self) -> str:
        return self.record.name

    @property
    def build_key(self) -> str:
        """What its rows were built from: its grasps' build key (geometry, gripper and
        every parameter), else the record's."""
        return self.grasps_key or self.record.build_key


@dataclass
class Directions:
    """Removal of one part from a sub-assembly, per candidate direction (nd,).

    valid : free of every part that stays and of the table;  retract : [m] the travel;
    blockers : other part -> (nd,) bool, blocked by it;  table : (nd,) bool, by the table
    """

    valid: np.ndarray
    retract: np.ndarray
    blockers: dict[int, np.ndarray] = field(default_factory=dict)
    table: np.ndarray | None = None


class Removals:
    """Removal directions and grasps of the parts of one assembly (module doc).

    parts : the parts;  poses : their (4, 4) poses in the assembly frame
    D : (nd, 3) unit candidate directions in the assembly frame (the first six: AXES)
    """

    def __init__(
        self,
        parts: Sequence[SeqPart],
        poses: Sequence[np.ndarray],
        gripper: Gripper,
        params: RemovalParams,
        D: np.ndarray,
    ):
        self.parts, self.poses, self.gripper, self.params = (
            list(parts),
            list(poses),
            gripper,
            params,
        )
        self.D = np.asarray(D, dtype=np.float64)
        self.placed = [_placed(p.pieces, T) for p, T in zip(self.parts, self.poses, strict=True)]
        self.verts = [
            transform_points(np.asarray(p.record.vertices, np.float64), T)
            for p, T in zip(self.parts, self.poses, strict=True)
        ]
        self.lo = np.array([np.vstack([v for v, _ in pl]).min(axis=0) for pl in self.placed])
        self.hi = np.array([np.vstack([v for v, _ in pl]).max(axis=0) for pl in self.placed])
        # every hand point is within this of the grasp's contact midpoint, on the part
        self.hand_reach = gripper.contact_reach
        self._pairs: dict[tuple[int, int], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._hc: dict[int, HandCollision] = {}
        self._masks: dict[tuple, np.ndarray] = {}
        self._fingers: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self.pair_sweeps = 0  # statistics
        self.hand_checks = 0

    # ------------------------------------------------------------------ geometry

    def box_gap(self, p: int, q: int) -> float:
        """[m] distance between the two parts' axis-aligned boxes (0 if they overlap)."""
        d = np.maximum(self.lo[q] - self.hi[p], self.lo[p] - self.hi[q])
        return float(np.linalg.norm(np.maximum(d, 0.0)))

    def pair(self, p: int, q: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(hit, near_lo, near_hi) (nd,) of p moving along D with q in place."""
        if (p, q) not in self._pairs:
            a, b = min(p, q), max(p, q)
            nd = len(self.D)
            both = (
                self._exact_pair(a, b)
                if self._exact(a, b)
                else pair_sweep(
                    self.placed[b],
                    self.placed[a],
                    np.eye(4),
                    np.vstack([self.D, -self.D]),
                    self.params.contact_tol,
                    self.params.clear_gap,
                )
            )
            self.pair_sweeps += 1
            self._pairs[(a, b)] = tuple(x[:nd] for x in both)
            self._pairs[(b, a)] = tuple(x[nd:] for x in both)
        return self._pairs[(p, q)]

    def _exact(self, a: int, b: int) -> bool:
        """Do a's or b's pieces bulge past the fidelity bound (exact_sweep.needs_exact)?"""
        return needs_exact(*(getattr(self.parts[i].record, "pieces_excess", None) for i in (a, b)))

    def _exact_pair(self, a: int, b: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``pair``'s (hit, near_lo, near_hi) (2 nd,) on the meshes, certified: b moving
        along D and along -D (a moving along D) in a's frame (graspdb.geometry.exact_sweep)."""
        ra, rb = self.parts[a].record, self.parts[b].record
        Ra = self.poses[a][:3, :3]
        ls = line_sweep(
            (ra.vertices, ra.faces),
            (rb.vertices, rb.faces),
            inverse(self.poses[a]) @ self.poses[b],
            np.vstack([self.D, -self.D]) @ Ra,  # rows R_a^T d: a's frame
            self.params.contact_tol,
            self.params.clear_gap,
        )
        nd = len(self.D)
        # (b, a) first: b moving along D; then (a, b): b along -D, a along D
        return tuple(np.concatenate([x[nd:], x[:nd]]) for x in (ls.hit, ls.near_lo, ls.near_hi))

    def directions(self, p: int, others: Sequence[int], frame: np.ndarray | None) -> Directions:
        """Part p removed from the sub-assembly ``others + [p]`` (module doc); with
        ``frame`` (the stance: assembly frame in the table frame) the table counts too."""
        prm = self.params
        r = np.full(len(self.D), prm.retract_min)
        swept: dict[int, tuple] = {}
        while True:
            reach = float(r.max()) + prm.clear_gap
            new = [q for q in others if q not in swept and self.box_gap(p, q) <= reach]
            for q in new:
                swept[q] = self.pair(p, q)
            grown = False
            for _hit, lo, hi in swept.values():
                m = (lo <= r) & (r < hi + prm.retract_extra)
                if m.any():
                    r = np.where(m, hi + prm.retract_extra, r)
                    grown = True
            if not new and not grown:
                break
        blockers = {q: hit <= r for q, (hit, _, _) in swept.items()}
        valid = np.ones(len(self.D), dtype=bool)
        for b in blockers.values():
            valid &= ~b
        table = np.zeros(len(self.D), dtype=bool)
        if frame is not None:
            low = float((self.verts[p] @ frame[2, :3]).min() + frame[2, 3])
            dz = self.D @ frame[2, :3]  # the directions' table-frame z
            table = low + r * np.minimum(dz, 0.0) < -prm.table_tol
            valid &= ~table
        return Directions(valid, r, blockers, table)

    def choose(self, dirs: Directions, frame: np.ndarray, up: int) -> list[int]:
        """Up to max_directions direction indices, best first: the table normal (index
        ``up``) when free, then the most upward, then the shortest; near-duplicates
        (within direction_dedup) skipped."""
        idx = np.flatnonzero(dirs.valid)
        if not len(idx):
            return []
        dz = np.round(self.D[idx] @ frame[2, :3], 9)
        idx = idx[np.lexsort((idx, np.round(dirs.retract[idx], 9), -dz))]
        if dirs.valid[up]:
            idx = np.r_[up, idx[idx != up]]
        cos_dup = math.cos(self.params.direction_dedup)
        kept: list[int] = []
        for i in idx.tolist():
            if all(float(self.D[i] @ self.D[j]) < cos_dup for j in kept):
                kept.append(i)
                if len(kept) == self.params.max_directions:
                    break
        return kept

    # ------------------------------------------------------------------ grasps

    def _finger_values(self, p: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(open, closed just short of the part, held) finger values (g,) of p's grasps."""
        if p not in self._fingers:
            g = self.parts[p].grasps
            width = np.asarray(g.width, dtype=np.float64)
            f_open = open_finger(width, self.gripper, np.asarray(g.clearance, dtype=np.float64))
            self._fingers[p] = (f_open, width / 2.0 + tol.GRASP_CLOSED_EPS, width / 2.0)
        return self._fingers[p]

    def _hand(self, q: int) -> HandCollision:
        if q not in self._hc:
            self._hc[q] = HandCollision(self.gripper, self.placed[q])
        return self._hc[q]

    def _hits(self, key: tuple, idx: np.ndarray, n: int, check) -> np.ndarray:
        """(len(idx),) bool: do the grasps ``idx`` collide in the check ``key``? Cached per
        grasp: ``check(unknown) -> bool`` runs only on those not asked before."""
        known = self._masks.get(key)
        if known is None:
            known = self._masks[key] = np.full(n, -1, dtype=np.int8)
        unknown = idx[known[idx] < 0]
        if len(unknown):
            known[unknown] = check(unknown)
            self.hand_checks += 1
        return known[idx] == 1

    def grasps(
        self, p: int, others: Sequence[int], frame: np.ndarray, d: int, r: float
    ) -> np.ndarray:
        """Indices (m,) of p's grasps valid for its removal along direction index ``d``
        by ``r`` [m] from ``others + [p]`` in the stance ``frame`` (module doc)."""
        part = self.parts[p]
        H = np.asarray(part.grasps.hand_in_part, dtype=np.float64).reshape(-1, 4, 4)
        n = len(H)
        f_open, f_closed, f_held = self._finger_values(p)
        clr = self.params.table_clearance
        step = r * self.D[d]
        H_ass = self.poses[p] @ H  # hand frames in the assembly frame
        H_ret = H_ass.copy()
        H_ret[:, :3, 3] += step
        rk = round(float(r), 9)
        zrow = tuple(np.round(frame[2], 9).tolist())  # all that the table checks depend on

        def above(Hx: np.ndarray) -> np.ndarray:
            Ht = frame @ Hx
            low = np.minimum(
                hand_min_z(self.gripper, Ht, f_open), hand_min_z(self.gripper, Ht, f_held)
            )
            return low >= clr

        ok = self._table(("table", p, zrow), lambda: above(H_ass))
        ok = ok & self._table(("table", p, zrow, d, rk), lambda: above(H_ret))
        reach = self.hand_reach + r
        near = sorted((self.box_gap(p, q), q) for q in others)
        for gap, q in near:
            if gap > reach:
                break
            hq = self._hand(q)
            checks = (
                (("open", p, q), lambda i, hq=hq: hq.collides(H_ass[i], f_open[i])),
                (("ret", p, q, d, rk), lambda i, hq=hq: hq.collides(H_ret[i], f_open[i])),
                (("closed", p, q, d, rk), lambda i, q=q: self._swept_hand(q, step).collides(
                    H_ass[i], f_closed[i])),
            )  # fmt: skip
            for key, check in checks:
                idx = np.flatnonzero(ok)
                if not len(idx):
                    return idx.astype(np.int64)
                ok[idx[self._hits(key, idx, n, check)]] = False
        return np.flatnonzero(ok).astype(np.int64)

    def _table(self, key: tuple, check) -> np.ndarray:
        if key not in self._masks:
            self._masks[key] = check()
        return self._masks[key]

    def _swept_hand(self, q: int, step: np.ndarray) -> HandCollision:
        """The hand checker against q's pieces swept by ``-step`` (the last one is kept)."""
        key = (q, tuple(np.round(step, 12)))
        if getattr(self, "_swept_key", None) != key:
            self._swept_key = key
            self._swept_hc = HandCollision(self.gripper, _swept(self.placed[q], -step))
        return self._swept_hc

    # ------------------------------------------------------------------ reasons

    def blocked_reason(self, p: int, dirs: Directions) -> str:
        """Why no direction removes p (a template: ``{i}`` names part i): what blocks each
        axis direction, and how many of all the directions each blocker blocks."""
        nd = len(self.D)
        axes = []
        for k, ax in enumerate(AXES):
            who = [f"{{{q}}}" for q, b in sorted(dirs.blockers.items()) if b[k]]
            if dirs.table is not None and dirs.table[k]:
                who.append("the table")
            axes.append(f"{ax} by {' and '.join(who) if who else 'nothing'}")
        counts = [f"{{{q}}} {int(b.sum())}" for q, b in sorted(dirs.blockers.items()) if b.any()]
        if dirs.table is not None and dirs.table.any():
            counts.append(f"the table {int(dirs.table.sum())}")
        return (
            f"{{{p}}} cannot be removed: every one of {nd} directions is blocked ("
            + "; ".join(axes)
            + "); directions blocked: "
            + ", ".join(counts)
        )
