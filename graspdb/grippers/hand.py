"""Hand collision: the gripper against convex obstacles (coal), and against a plane.

Used offline by grasps (hand vs the part), placements (hand vs the table) and assembly
candidates (hand vs the base), and online by the planner (hand vs the table at a
circle). Conventions of docs/internals.md: hand frame z = approach. The checks go
through the gripper record: a parallel gripper's fingers slide along hand y (this
module's ``HandCollision``), a linkage gripper's swing along arcs
(``graspdb.grippers.linkage_sweep.LinkageCollision``, which ``HandCollision`` hands it to).
"""

from __future__ import annotations

from collections.abc import Sequence

import coal
import numpy as np

from graspdb.geometry.convex import box_corners, coal_convex, obstacle_geoms
from graspdb.grippers.gripper import PALM, Gripper
from graspdb.tolerances import JAW_CLEARANCE
from graspdb.transforms import Piece

_CHECK_BLOCK = 4096  # poses per vectorised collision prefilter block


class HandCollision:
    """Hand-vs-obstacles collision checker, built once per set of obstacles.

    gripper : the hand.
    obstacles : convex pieces ``[(V (k, 3), F (l, 3))]`` [m], all in one frame W (e.g. a
        part frame); hand poses passed to :meth:`collides` are hand frames in W.
    margin : [m] objects closer than this count as colliding (coal security margin).
    sweep : [m] >= 0: each finger is tested over the whole stroke from ``finger`` to
        ``finger + sweep`` (the convex hull of its boxes at both ends, exact for a
        translation), e.g. the closing motion from the pre-grasp opening. 0: at finger.

    A cheap vectorised prefilter (axis-aligned boxes of each hand piece and each obstacle
    piece must overlap both in the hand frame and in W) leaves coal GJK calls only for
    pairs that may touch; coal's ``ComputeCollision`` functors are built once per
    (hand piece, obstacle piece).
    """

    def __new__(cls, gripper: Gripper, *args, **kwargs):
        # One constructor for every kind: a linkage gripper's fingers do not translate,
        # its checker (same interface) sweeps them along their arcs.
        if gripper.kind == "linkage":
            # the linkage kind's checker: not loaded where only the Franka Hand is used
            from graspdb.grippers.linkage_sweep import LinkageCollision

            return LinkageCollision(gripper, *args, **kwargs)
        return super().__new__(cls)

    def __init__(
        self,
        gripper: Gripper,
        obstacles: Sequence[Piece],
        *,
        margin: float = 0.0,
        sweep: float = 0.0,
    ):
        self._obs_geoms, self._obs_lo, self._obs_hi = obstacle_geoms(obstacles, sweep)
        self.gripper = gripper
        self.margin = float(margin)
        self.sweep = float(sweep)
        sides = gripper.piece_sides()
        hand = [
            v if s == PALM or sweep == 0.0 else np.vstack([v, v + [0.0, s * self.sweep, 0.0]])
            for v, s in zip(gripper.pieces_at_zero(), sides, strict=True)
        ]
        self._sides = gripper.piece_sides().astype(np.float64)
        self._hand_lo = np.array([v.min(axis=0) for v in hand])  # (p, 3) at finger 0
        self._hand_hi = np.array([v.max(axis=0) for v in hand])
        # the functors keep raw pointers to the geometries: hold on to them
        self._hand_geoms = hand_geoms = [coal_convex(v) for v in hand]
        # Each piece's axis-aligned box in its own frame, by its 8 corners: moved into the
        # other frame they bound the piece there (a looser box than its vertices give, so
        # a few more GJK calls, but 8 points a piece whatever its vertex count).
        self._hand_v = _corners(self._hand_lo, self._hand_hi)  # (8 p, 3)
        self._hand_start = np.arange(0, len(self._hand_v), 8)
        self._obs_v = _corners(self._obs_lo, self._obs_hi)  # (8 o, 3)
        self._obs_start = np.arange(0, len(self._obs_v), 8)
        self._fns = [[coal.ComputeCollision(h, o) for o in self._obs_geoms] for h in hand_geoms]
        self._req = coal.CollisionRequest()
        # Keep enable_contact = True: in coal 3.0.3 the collision-only path (False) misses
        # some deep overlaps (a pad 1.8 mm into a tilted face, about 1 in 3000 near-contact
        # poses; tests/test_grasps.py::test_closed_pads_meet_the_contacts). EPA only runs
        # on collision, so the cost is the same.
        self._req.enable_contact = True
        self._req.num_max_contacts = 1
        self._req.security_margin = self.margin
        self._res = coal.CollisionResult()
        self._eye = coal.Transform3s()
        self.gjk_calls = 0  # statistics, for benchmarks
        # collisions found per (hand piece, obstacle piece): the order pairs are tried in
        self._hits = [[0] * len(self._obs_geoms) for _ in hand_geoms]

    def _candidates(self, poses: np.ndarray, finger: np.ndarray, use: np.ndarray) -> np.ndarray:
        """(c, 3) int rows (pose, hand piece, obstacle piece) that may touch, sorted.

        Two necessary conditions (six of the separating axes of a box pair): the axis-
        aligned boxes overlap both in the hand frame and in the obstacles' frame. Only the
        hand pieces in ``use`` are considered.
        """
        pid = np.flatnonzero(use)
        R, t = poses[:, :3, :3], poses[:, :3, 3]
        sy = finger[:, None] * self._sides[None, pid]  # (n, p) finger shift along hand y
        g = self.margin + 1e-9
        # hand boxes in the obstacles' frame, R v + t (+ finger shift along R's y column):
        # (n, p) boxes, the cheap test, first
        RT = R.transpose(0, 2, 1)
        zero = np.zeros((len(poses), len(pid), 3))
        plo, phi = _moved_box(self._hand_lo[pid][None] + zero, self._hand_hi[pid][None] + zero, RT)
        plo += t[:, None, :]  # (n, p, 3)
        phi += t[:, None, :]
        shift = sy[:, :, None] * R[:, None, :, 1]  # (n, p, 3)
        plo += shift
        phi += shift
        near = np.all(
            (plo[:, :, None, :] <= self._obs_hi[None, None] + g)
            & (self._obs_lo[None, None] <= phi[:, :, None, :] + g),
            axis=3,
        )  # (n, p, o)
        # obstacle boxes in each hand frame, R^T (v - t), vs the hand pieces' boxes: only
        # the (pose, obstacle) pairs left (elementwise, so the same bounds as for all).
        # A box's extreme corner along each axis takes each coordinate's extreme product
        # (the sum is separable, rounding monotonic): its corners' bounds, without them
        # (as the corners' matrix product gives them, to its rounding: 1e-17 m).
        k, jp, o = np.nonzero(near)
        if len(k):
            pair, inv = np.unique(k * len(self._obs_lo) + o, return_inverse=True)
            pk, po = pair // len(self._obs_lo), pair % len(self._obs_lo)
            olo, ohi = _moved_box(
                (self._obs_lo[po] - t[pk])[:, None], (self._obs_hi[po] - t[pk])[:, None], R[pk]
            )
            olo, ohi = olo[inv, 0], ohi[inv, 0]  # (c, 3)
            hlo, hhi = self._hand_lo[pid[jp]], self._hand_hi[pid[jp]]
            hlo[:, 1] += sy[k, jp]
            hhi[:, 1] += sy[k, jp]
            near[k, jp, o] = np.all((hlo <= ohi + g) & (olo <= hhi + g), axis=1)
        rows = np.argwhere(near)
        rows[:, 1] = pid[rows[:, 1]]  # back to the hand's piece numbers
        return rows

    def collides(
        self,
        hand_poses: np.ndarray,
        finger: float | np.ndarray,
        *,
        palm: bool = True,
        fingers: bool = True,
    ) -> np.ndarray:
        """Which hand poses collide with the obstacles.

        hand_poses : (n, 4, 4) float64 hand frames in the obstacles' frame.
        finger : half the jaw gap [m], a scalar or (n,) (with a sweep: the stroke's
            closed end, the fingers being tested from finger to finger + sweep).
        palm, fingers : which hand pieces to test (e.g. fingers only for a closed check
            whose palm was already tested open).
        Returns (n,) bool.
        """
        poses = np.asarray(hand_poses, dtype=np.float64).reshape(-1, 4, 4)
        n = len(poses)
        f = np.broadcast_to(np.asarray(finger, dtype=np.float64), (n,))
        out = np.zeros(n, dtype=bool)
        if n == 0 or not self._obs_geoms:
            return out
        use = np.where(self._sides == PALM, palm, fingers)
        if not use.any():
            return out
        req, res, eye, fns, hits = self._req, self._res, self._eye, self._fns, self._hits
        # one transform object of each kind, set per pose (building one costs more than
        # a GJK call)
        tf_obs, tf_pos, tf_neg = coal.Transform3s(), coal.Transform3s(), coal.Transform3s()
        tf_side = {0.0: eye, 1.0: tf_pos, -1.0: tf_neg}
        shift = np.zeros(3)
        for s in range(0, n, _CHECK_BLOCK):
            blk = slice(s, min(s + _CHECK_BLOCK, n))
            cand = self._candidates(poses[blk], f[blk], use)
            if not len(cand):
                continue
            cand[:, 0] += s
            starts = np.flatnonzero(np.r_[True, cand[1:, 0] != cand[:-1, 0]])
            ends = np.r_[starts[1:], len(cand)]
            for a, b in zip(starts.tolist(), ends.tolist(), strict=True):
                k = int(cand[a, 0])
                T = poses[k]
                Rt = T[:3, :3].T
                tf_obs.setTransform(Rt, -Rt @ T[:3, 3])  # obstacle frame in the hand frame
                shift[1] = f[k]
                tf_pos.setTranslation(shift)
                shift[1] = -f[k]
                tf_neg.setTranslation(shift)
                pairs = cand[a:b, 1:].tolist()
                if len(pairs) > 1:
                    # The pairs that hit most often first: a pose collides if any pair
                    # does, so the order changes how soon that is known, not the answer.
                    pairs.sort(key=lambda ij: -hits[ij[0]][ij[1]])
                for i, j in pairs:
                    res.clear()
                    self.gjk_calls += 1
                    if fns[i][j](tf_side[self._sides[i]], tf_obs, req, res):
                        out[k] = True
                        hits[i][j] += 1
                        break
        return out


def _moved_box(lo: np.ndarray, hi: np.ndarray, R: np.ndarray):
    """Bounds (n, b, 3) of the boxes [lo, hi] (n, b, 3) mapped by the row vectors' ``x @
    R[n]`` (R (n, 3, 3)): per output axis k, the sum over i of the smaller (larger) of
    lo_i R_ik and hi_i R_ik, the value at the box's extreme corner."""
    a = lo[:, :, :, None] * R[:, None, :, :]  # (n, b, i, k)
    b = hi[:, :, :, None] * R[:, None, :, :]
    low, high = np.minimum(a, b), np.maximum(a, b)
    return (
        low[:, :, 0] + low[:, :, 1] + low[:, :, 2],
        high[:, :, 0] + high[:, :, 1] + high[:, :, 2],
    )


def _corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The 8 corners of each box, box by box: (8 b, 3)."""
    return box_corners(lo, hi).reshape(-1, 3)


def hand_min_z(gripper: Gripper, hand_poses: np.ndarray, finger: float | np.ndarray) -> np.ndarray:
    """Lowest z [m] of the hand geometry for each pose, (n,) float64.

    hand_poses : (n, 4, 4) hand frames in a frame whose z = 0 is the plane of interest.
    finger : half the jaw gap [m], scalar or (n,).
    Exact for a plane: every piece is convex, so its lowest point is a vertex.
    """
    return gripper.min_z(hand_poses, finger)


def open_finger(width: np.ndarray, gripper: Gripper, clearance=JAW_CLEARANCE) -> np.ndarray:
    """(n,) pre-grasp finger value [m] for contact widths ``width (n,)`` [m]: width / 2 +
    ``clearance`` (per side [m], scalar or (n,): each grasp's own), capped at the jaw."""
    w = np.asarray(width, dtype=np.float64)
    return np.minimum(w / 2.0 + np.asarray(clearance, dtype=np.float64), gripper.max_finger)
