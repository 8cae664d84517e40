"""Removing a threaded part from a sub-assembly: only by unscrewing it.

A part with a screw joint (:mod:`graspdb.parts.screw`) comes off along its helix from s = 0
(seated) to s = turns (the thread's start), then by any straight removal from there
(:mod:`graspdb.sequences.removal`, with the part at its start pose). Its edge in the disassembly
graph (:meth:`ScrewRemovals.edge`) is accepted when

- the helix is free of the parts that stay (:func:`graspdb.geometry.screw_sweep.helix_sweep`:
  certified, overlapping them by at most the screw depth) and of the table;
- some straight direction removes it from its start pose, and what stays stands;
- some grasp can turn it: the hand's approach axis within SCREW_GRASP_TILT of the screw
  axis and its contact midpoint within SCREW_GRASP_OFFSET of the axis (the wrist turns
  it), the hand free of the parts that stay at every pose of the helix (sampled so that
  no hand point moves farther than SCREW_SWEEP_STEP between two samples, checked with
  that margin: free between samples too) and above the table, and valid for the
  straight removal from the start pose.

Such an edge has kind 'screw'; its removals' directions and distances start at the
thread's start pose, not at the assembled one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from graspdb import tolerances as tol
from graspdb.geometry.screw_sweep import (
    HelixSweep,
    HelixSweeper,
    Mate,
    helix_radius,
    helix_samples,
)
from graspdb.grippers.gripper import Gripper
from graspdb.grippers.hand import HandCollision, hand_min_z
from graspdb.parts.screw import Screw
from graspdb.sequences.removal import Removals, SeqPart
from graspdb.sequences.standing import listing, members
from graspdb.store.records import CandidateStatus
from graspdb.store.rows import EdgeRow, RemovalRow

OK, REJECTED = CandidateStatus.OK, CandidateStatus.REJECTED


class ScrewRemovals:
    """The threaded parts' removals of one assembly (module doc), parts in canonical order.

    screws : per part its Screw or None;  the other arguments as ``Removals``'.
    """

    def __init__(
        self,
        parts: Sequence[SeqPart],
        poses: Sequence[np.ndarray],
        gripper: Gripper,
        params,
        D: np.ndarray,
        screws: Sequence[Screw | None],
    ):
        self.parts, self.poses, self.gripper, self.params, self.D = (
            list(parts), [np.asarray(T, np.float64) for T in poses], gripper, params, D,
        )  # fmt: skip
        self.screws = list(screws)
        self._start: dict[int, Removals] = {}
        self._helix: dict[tuple[int, tuple[int, ...]], HelixSweep] = {}
        self._turning: dict[tuple, np.ndarray] = {}
        self._sweeper: dict[int, HelixSweeper] = {}
        self._against: dict[tuple[int, int], tuple | None] = {}  # (p, q): p's helix vs q
        self._turners: dict[int, tuple] = {}  # p: its grasps around the axis, along the helix
        self._hand_hit: dict[tuple[int, int], np.ndarray] = {}  # (p, q): those meeting q
        self.helix_sweeps = 0  # statistics

    def threaded(self, p: int) -> bool:
        return self.screws[p] is not None

    def start_pose(self, p: int) -> np.ndarray:
        """(4, 4) part p at its thread's start (s = turns), assembly frame."""
        sc = self.screws[p]
        return self.poses[p] @ sc.at(sc.turns)[0]

    def removals_from_start(self, p: int) -> Removals:
        if p not in self._start:
            poses = list(self.poses)
            poses[p] = self.start_pose(p)
            self._start[p] = Removals(self.parts, poses, self.gripper, self.params, self.D)
        return self._start[p]

    def _near(self, p: int, others: Sequence[int]) -> tuple[int, ...]:
        """The parts that stay whose boxes come within the helix's reach of p's."""
        sc, R = self.screws[p], self.removals_from_start(p)
        reach = sc.length + 2.0 * helix_radius(self.parts[p].record.vertices, sc)
        return tuple(q for q in others if R.box_gap(p, q) <= reach)

    def helix(self, p: int, others: Sequence[int]) -> HelixSweep:
        """p's helix against the parts that stay near it: swept against each once, for
        every sub-assembly (``HelixSweeper``: the same answer as all of them at once)."""
        near = self._near(p, others)
        key = (p, near)
        if key not in self._helix:
            part = self.parts[p]
            if p not in self._sweeper:
                self._sweeper[p] = HelixSweeper(
                    self.screws[p], part.pieces, self.poses[p], excess=_excess(part),
                    mesh=(part.record.vertices, part.record.faces), name=f"{{{p}}}",
                )  # fmt: skip
            sweeper = self._sweeper[p]
            for q in near:
                if (p, q) not in self._against:
                    mate = Mate(self.parts[q].pieces, self.poses[q], _excess(self.parts[q]),
                                (self.parts[q].record.vertices, self.parts[q].record.faces),
                                f"{{{q}}}")  # fmt: skip
                    self._against[(p, q)] = sweeper.against(mate)
            self.helix_sweeps += 1
            self._helix[key] = sweeper.result([self._against[(p, q)] for q in near])
        return self._helix[key]

    def helix_low(self, p: int, frame: np.ndarray) -> float:
        """[m] the lowest point of part p over its helix, table frame of stance ``frame``."""
        sc = self.screws[p]
        V = np.asarray(self.parts[p].record.vertices, dtype=np.float64)
        S = helix_samples(sc, helix_radius(V, sc))
        P = frame @ self.poses[p] @ sc.at(S)  # (k, 4, 4)
        # between samples a point moves at most SCREW_SWEEP_STEP: as low as that below
        return float((np.einsum("kj,vj->kv", P[:, 2, :3], V) + P[:, 2, 3:4]).min()) - (
            tol.SCREW_SWEEP_STEP / 2.0
        )

    def turning(self, p: int, others: Sequence[int], frame: np.ndarray) -> np.ndarray:
        """Indices (m,) of p's grasps that can turn it along its whole helix (module doc).
        Each part that stays is checked against once, for every sub-assembly."""
        near = self._near(p, others)
        key = (p, near, tuple(np.round(frame[2], 9).tolist()))
        if key in self._turning:
            return self._turning[key]
        idx, held, hands, S, Hs = self._turners_of(p)
        H = np.asarray(self.parts[p].grasps.hand_in_part, np.float64).reshape(-1, 4, 4)
        if len(idx):
            hit = np.zeros(len(idx), dtype=bool)
            for q in near:
                if (p, q) not in self._hand_hit:
                    self._hand_hit[(p, q)] = self._hand_hits((q,), Hs, H[idx], held, hands)
                hit |= self._hand_hit[(p, q)]
            idx, held = idx[~hit], held[~hit]
            if len(idx):
                poses = np.einsum("ij,kjl,glm->kgim", frame, Hs, H[idx]).reshape(-1, 4, 4)
                low = hand_min_z(self.gripper, poses, np.tile(held, len(S)))
                idx = idx[low.reshape(len(S), -1).min(axis=0) >= self.params.table_clearance]
        self._turning[key] = idx.astype(np.int64)
        return self._turning[key]

    def _turners_of(self, p: int) -> tuple:
        """p's grasps around its axis (module doc): (indices (g,), finger values (g,), hand
        points [(v, 3)] part frame, helix samples s (k,), the part along them (k, 4, 4))."""
        if p in self._turners:
            return self._turners[p]
        sc, part = self.screws[p], self.parts[p]
        H = np.asarray(part.grasps.hand_in_part, dtype=np.float64).reshape(-1, 4, 4)
        width = np.asarray(part.grasps.width, dtype=np.float64)
        z = H[:, :3, 2]
        mid = _midpoints(H, width, self.gripper)
        d = mid - sc.point
        off = np.linalg.norm(d - np.outer(d @ sc.axis, sc.axis), axis=1)
        ok = (np.abs(z @ sc.axis) >= math.cos(tol.SCREW_GRASP_TILT)) & (
            off <= tol.SCREW_GRASP_OFFSET
        )
        idx = np.flatnonzero(ok)
        held = width[idx] / 2.0
        # the hand's own farthest point from the axis sets how finely it is sampled
        hands = [
            np.vstack(self.gripper.pieces(f)) @ T[:3, :3].T + T[:3, 3]
            for T, f in zip(H[idx], held, strict=True)
        ]  # (v, 3) each, part frame
        S = helix_samples(sc, max((helix_radius(W, sc) for W in hands), default=0.0))
        Hs = self.poses[p] @ sc.at(S)  # (k, 4, 4) the part along the helix
        self._turners[p] = (idx, held, hands, S, Hs)
        return self._turners[p]

    def _hand_hits(self, near, Hs, H, held, hands) -> np.ndarray:
        """(g,) True for the grasps H (g, 4, 4) (fingers at ``held`` (g,), hand points
        ``hands`` [(v, 3)] in the part frame) whose hand meets a part of ``near`` at some
        pose Hs (k, 4, 4) of the helix, with the margin SCREW_SWEEP_STEP.

        The answer is whether any sample collides, so the samples are tried coarse ones
        first (every SCREW_COARSE_STRIDE-th, then the others): a grasp that hits in the
        first pass is not tried at the rest. Same answer as trying all, in any order."""
        hit = np.zeros(len(H), dtype=bool)
        grow = 2.0 * tol.SCREW_SWEEP_STEP  # the margin, and the motion between samples
        mates = []
        for q in near:
            placed = _placed(self.parts[q].pieces, self.poses[q])
            V = np.vstack([v for v, _ in placed])
            hc = HandCollision(self.gripper, placed, margin=tol.SCREW_SWEEP_STEP)
            mates.append((V.min(axis=0) - grow, V.max(axis=0) + grow, hc))
        if not mates:
            return hit
        k = np.arange(len(Hs))
        stride = tol.SCREW_COARSE_STRIDE
        for ks in (k[::stride], k[k % stride != 0]):
            alive = np.flatnonzero(~hit)
            if not len(alive) or not len(ks):
                continue
            lo, hi = _boxes_along(Hs[ks], [hands[i] for i in alive])  # (k, g, 3) each
            for qlo, qhi, hc in mates:
                kg = np.argwhere(((lo <= qhi) & (hi >= qlo)).all(axis=2) & ~hit[alive][None])
                if not len(kg):
                    continue
                g = alive[kg[:, 1]]
                bad = hc.collides(Hs[ks[kg[:, 0]]] @ H[g], held[g])
                hit[np.unique(g[bad])] = True
        return hit

    def edge(self, dis, sidx: int, mask: int, p: int) -> EdgeRow:
        """Take the threaded part p out of ``mask`` in stance ``sidx`` (module doc);
        ``dis`` is the Disassembler (its standing check, stances and direction choice)."""
        A = dis.candidates[sidx][0]
        others = [q for q in members(mask) if q != p]
        hs = self.helix(p, others)
        if not hs.ok:
            return EdgeRow(sidx, mask, p, REJECTED, hs.reason, "blocked", 0.0)
        low = self.helix_low(p, A)
        if low < -self.params.table_tol:
            why = f"{{{p}}} cannot be unscrewed: its helix goes {-low * 1e3:.2f} mm into the table"
            return EdgeRow(sidx, mask, p, REJECTED, why, "blocked", 0.0)
        R = self.removals_from_start(p)
        dirs = R.directions(p, others, A)
        if not dirs.valid.any():
            why = "at its thread's start, " + R.blocked_reason(p, dirs)
            return EdgeRow(sidx, mask, p, REJECTED, why, "blocked", 0.0)
        rest = mask & ~(1 << p)
        why = dis.standing.stands(sidx, A, rest)
        if why:
            why = f"without {{{p}}}, {listing(others)} would not stand: {why}"
            return EdgeRow(sidx, mask, p, REJECTED, why, "falls", 0.0)
        turn = self.turning(p, others, A)
        rows = []
        for d in R.choose(dirs, A, dis.up[sidx]):
            r = float(dirs.retract[d])
            g = np.intersect1d(R.grasps(p, others, A, d, r), turn)
            if len(g):
                rows.append(RemovalRow(self.D[d].copy(), r, g.astype(np.int64)))
        if not rows:
            why = (
                f"no grasp of {{{p}}} can turn it along its thread ({len(turn)} around its "
                f"axis clear of {listing(others)} over the whole helix) and remove it from the "
                f"thread's start along any of its {int(dirs.valid.sum())} free directions tried"
            )
            return EdgeRow(sidx, mask, p, REJECTED, why, "grasps", 0.0)
        score = math.log2(1 + len(rows[0].grasps)) + float(rows[0].direction @ A[2, :3])
        return EdgeRow(sidx, mask, p, OK, "", "screw", score, rows)


def _excess(part: SeqPart) -> float:
    return float(getattr(part.record, "pieces_excess", None) or 0.0)


def _placed(pieces, T: np.ndarray):
    R, t = T[:3, :3], T[:3, 3]
    return [(np.asarray(v, dtype=np.float64) @ R.T + t, f) for v, f in pieces]


def _midpoints(H: np.ndarray, width: np.ndarray, gripper: Gripper) -> np.ndarray:
    """(g, 3) the grasps' pad centres in the part frame: on the hand's approach line, like
    the contact midpoint (a fingertip grasp's is deeper along it; docs/internals.md)."""
    c = np.asarray(gripper.pad_center(width / 2.0), dtype=np.float64).reshape(-1, 3)
    return np.einsum("gij,gj->gi", H[:, :3, :3], c) + H[:, :3, 3]


def _boxes_along(P: np.ndarray, hands) -> tuple[np.ndarray, np.ndarray]:
    """Each hand's axis-aligned box at each pose: hands [(v, 3)] (part frame) moved by P
    (k, 4, 4); (lo, hi) (k, g, 3). One matrix product a hand (the rotations stacked)."""
    R = P[:, :3, :3].reshape(-1, 3)  # (3 k, 3)
    lo = np.empty((len(P), len(hands), 3))
    hi = np.empty_like(lo)
    for j, w in enumerate(hands):
        X = (R @ np.asarray(w, dtype=np.float64).T).reshape(len(P), 3, -1)  # (k, 3, v)
        lo[:, j], hi[:, j] = X.min(axis=2), X.max(axis=2)
    t = P[:, None, :3, 3]
    return lo + t, hi + t
