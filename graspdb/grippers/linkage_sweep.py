"""Hand collision for a linkage gripper (:class:`graspdb.grippers.linkage.LinkageGripper`).

``graspdb.grippers.hand.HandCollision`` hands a linkage gripper to :class:`LinkageCollision`
(same interface): the palm and each finger link against convex obstacles (coal), at one
opening (each link exactly where the joint puts it) or over a whole stroke.

The stroke. A finger link swings along an arc as the joint turns, so its swept volume
is no translated hull. It is the convex hull of the link at enough openings along the
arc (``LinkageGripper.swept_hull``), grown (coal's security margin) by how far a
vertex's path can stray from the chords between them. The stroke's ends are rounded
outwards to a grid of joint values FINGER_SWEEP_TOL / point_speed apart, so that grasps
share their swept hulls (kept with the gripper, built once per process): the closed end
then lies at most FINGER_SWEEP_TOL past the grasp's own, the chords stray at most as
much, and the pads, stopped GRASP_CLOSED_EPS short of the contacts, stay clear.
"""

from __future__ import annotations

from collections.abc import Sequence

import coal
import numpy as np

from graspdb.geometry.convex import coal_convex, obstacle_geoms
from graspdb.grippers.linkage import LinkageGripper
from graspdb.tolerances import FINGER_SWEEP_TOL
from graspdb.transforms import Piece

_BLOCK = 4096  # poses per vectorised block


class _Swept:
    """The swept hulls of every finger link over one stroke of the grid."""

    def __init__(self, g: LinkageGripper, q_lo: float, q_hi: float):
        self.geoms, lo, hi, grow = [], [], [], []
        for k in range(len(g.links)):
            pts, gr = g.swept_hull(k, q_lo, q_hi, FINGER_SWEEP_TOL)
            self.geoms.append(coal_convex(pts))
            lo.append(pts.min(axis=0))
            hi.append(pts.max(axis=0))
            grow.append(gr)
        self.lo, self.hi, self.grow = np.array(lo), np.array(hi), np.array(grow)


class LinkageCollision:
    """Hand-vs-obstacles checks of a linkage gripper (see the module docstring).

    gripper : the hand;  obstacles : convex pieces ``[(V (k, 3), F (l, 3))]`` in one frame W
    margin : [m] closer than this counts as colliding
    sweep : [m] >= 0: each finger link is tested over the whole stroke from ``finger`` to
        ``finger + sweep`` (finger values, capped at the open jaw); 0: at ``finger``.
    """

    def __init__(
        self,
        gripper: LinkageGripper,
        obstacles: Sequence[Piece],
        *,
        margin: float = 0.0,
        sweep: float = 0.0,
    ):
        self._obs_geoms, lo, hi = obstacle_geoms(obstacles, sweep)
        self.gripper, self.margin, self.sweep = gripper, float(margin), float(sweep)
        self._obs_lo, self._obs_hi = lo, hi  # (o, 3) in W
        self._obs_mid, self._obs_half = (lo + hi) / 2.0, (hi - lo) / 2.0
        self._n_obs = len(lo)
        local = list(gripper.palm) + [k.vertices for k in gripper.links]
        self._n_palm = len(gripper.palm)
        # the functors keep raw pointers: the geometries live with the gripper, built once
        self._geoms = gripper._cache.get("coal pieces")
        if self._geoms is None:
            self._geoms = gripper._cache["coal pieces"] = [coal_convex(v) for v in local]
        self._piece_lo = np.array([v.min(axis=0) for v in local])  # (p, 3) each piece's
        self._piece_hi = np.array([v.max(axis=0) for v in local])  # box in its own frame
        self._fns = [[coal.ComputeCollision(h, o) for o in self._obs_geoms] for h in self._geoms]
        self._req = coal.CollisionRequest()
        self._req.enable_contact = True  # coal 3.0.3 misses overlaps without (hand.py)
        self._req.num_max_contacts = 1
        self._res = coal.CollisionResult()
        self._eye = coal.Transform3s()
        self._step = FINGER_SWEEP_TOL / gripper.point_speed  # [rad] the strokes' grid
        self.gjk_calls = 0
        # collisions found per (hand piece, obstacle): the order a pose's pairs are tried in
        self._hits = [0] * (len(local) * self._n_obs)

    def collides(
        self,
        hand_poses: np.ndarray,
        finger: float | np.ndarray,
        *,
        palm: bool = True,
        fingers: bool = True,
        first: np.ndarray | None = None,
    ) -> np.ndarray:
        """(n,) bool: which hand frames ``(n, 4, 4)`` (in W) collide, the pads at ``finger``
        (scalar or (n,); with a sweep the stroke's closed end). palm, fingers: which
        pieces to test. first : (n,) int, each pose's pair to try first (a checker's
        ``witness`` for the same poses and obstacles, e.g. over a longer stroke), or -1.
        Afterwards ``witness`` (n,) int64 is each pose's colliding pair, -1 where free."""
        poses = np.asarray(hand_poses, dtype=np.float64).reshape(-1, 4, 4)
        n = len(poses)
        f = np.broadcast_to(np.asarray(finger, dtype=np.float64), (n,))
        out = np.zeros(n, dtype=bool)
        self.witness = np.full(n, -1, dtype=np.int64)
        if n == 0 or not self._n_obs or not (palm or fingers):
            return out
        hint = np.full(n, -1, dtype=np.int64) if first is None else np.asarray(first, np.int64)
        for s in range(0, n, _BLOCK):
            blk = slice(s, min(s + _BLOCK, n))
            out[blk] = self._block(poses[blk], f[blk], palm, fingers, hint[blk], self.witness[blk])
        return out

    # ------------------------------------------------------------------ internals

    def _block(self, poses, f, palm: bool, fingers: bool, hint, witness) -> np.ndarray:
        n, g = len(poses), self.gripper
        R, t = poses[:, :3, :3], poses[:, :3, 3]
        # (n, o, 3) the obstacle boxes' boxes in the hand frames, R^T (c - t) -+ |R|^T h (the
        # rotated corners' bounds, to rounding: _near's 1e-9 covers it)
        d, A, h = self._obs_mid[None] - t[:, None, :], np.abs(R), self._obs_half
        mid = _rows_times(d, R)
        half = h[None, :, 0, None] * A[:, None, 0] + h[None, :, 1, None] * A[:, None, 1]
        half += h[None, :, 2, None] * A[:, None, 2]
        olo, ohi = mid - half, mid + half
        # The checks: (hand piece, coal geometry or None for the piece's own functors, the
        # piece's poses in the hand frame (n, 4, 4) or None for the identity, grow [m]),
        # and the candidates found for each: (pose, check, obstacle) rows.
        checks, rows = [], []

        def add(check, lo, hi, grow):
            """Candidates of the check(s) ``check`` (an index, or (n,) one per pose) for a
            piece box [lo, hi] ((3,) or (n, 3), hand frame) grown by ``grow`` ((n,) or a
            number [m])."""
            k, j = self._near(lo, hi, grow, olo, ohi)
            if not len(k):
                return
            per_row = [np.ndim(lo) == 2] * 2 + [np.ndim(grow) == 1, np.ndim(check) == 1]
            lo, hi, grow, check = (
                x[k] if p else x for x, p in zip((lo, hi, grow, check), per_row, strict=True)
            )
            far = self._apart_in_w(lo, hi, grow, R[k], t[k], j)
            k, j = k[~far], j[~far]
            rows.append(np.stack([k, np.broadcast_to(check, far.shape)[~far], j], axis=1))

        if palm:
            for i in range(self._n_palm):
                add(len(checks), *self._box(i, None), 0.0)
                checks.append((i, None, None, 0.0))
        if fingers and self.sweep == 0.0:
            q = np.atleast_1d(g.joint_value(f))
            for i, T in enumerate(g.link_poses_each(q)):
                add(len(checks), *self._box(self._n_palm + i, T), 0.0)
                checks.append((self._n_palm + i, None, T, 0.0))
        elif fingers:
            keys, inv = self._strokes(f)
            sws = [self._swept_hulls(key) for key in keys]
            for i in range(len(g.links)):
                # each pose's stroke's swept hull of link i: one check per stroke
                lo, hi = (np.array([getattr(w, a)[i] for w in sws])[inv] for a in ("lo", "hi"))
                grow = np.array([w.grow[i] for w in sws])
                add(len(checks) + inv, lo, hi, grow[inv])
                checks += [(self._n_palm + i, w.geoms[i], None, w.grow[i]) for w in sws]
        hit = np.zeros(n, dtype=bool)
        if not rows:
            return hit
        cand = np.concatenate(rows)
        # by pose; its hinted pair, then those most often colliding so far first (the order
        # decides how soon a collision is known, not the answer), then piece and obstacle
        piece = np.array([c[0] for c in checks], dtype=np.int64)[cand[:, 1]]
        code = piece * self._n_obs + cand[:, 2]
        seen = np.asarray(self._hits)[code]
        hinted = code == hint[cand[:, 0]]
        cand = cand[np.lexsort((cand[:, 2], piece, -seen, ~hinted, cand[:, 0]))]
        self._run(cand, checks, R, t, hit, witness)
        return hit

    def _run(self, cand: np.ndarray, checks: list, R, t, hit, witness) -> None:
        """coal on the candidates (c, 3) (pose, check, obstacle), in order, grouped by
        pose: hit[k] set for each pose k one of whose pairs collides (its later pairs are
        not tried), witness[k] that pair's code."""
        req, res, eye, fns, hits = self._req, self._res, self._eye, self._fns, self._hits
        Rt = np.ascontiguousarray(R.transpose(0, 2, 1))
        pt = -np.einsum("nij,nj->ni", Rt, t)  # the obstacles' frame in each hand frame
        tf_obs, tf_link = coal.Transform3s(), coal.Transform3s()
        n_obs, margin, obs = self._n_obs, self.margin, self._obs_geoms
        done = cur = -1
        for k, c, j in cand.tolist():
            if k == done:
                continue
            if k != cur:
                tf_obs.setTransform(Rt[k], pt[k])
                cur = k
            piece, geom, T, grow = checks[c]
            if T is None:
                tf = eye
            else:
                tf = tf_link
                tf.setTransform(T[k, :3, :3], T[k, :3, 3])
            req.security_margin = margin + grow
            res.clear()
            self.gjk_calls += 1
            if geom is None:
                found = fns[piece][j](tf, tf_obs, req, res)
            else:
                found = coal.collide(geom, tf, obs[j], tf_obs, req, res)
            if found:
                hit[k] = True
                witness[k] = piece * n_obs + j
                hits[witness[k]] += 1
                done = k

    def _apart_in_w(self, lo, hi, grow, R, t, j) -> np.ndarray:
        """(c,) bool: the piece boxes [lo, hi] ((3,) or (c, 3), hand frame), grown by
        ``grow`` ((c,) or a number [m]), moved by the poses (R (c, 3, 3), t (c, 3)) into
        W, miss the obstacle boxes j (c,) there: the other half of the boxes' test (each
        box's own axes)."""
        g = (self.margin + 1e-9 + np.asarray(grow, dtype=np.float64)).reshape(-1, 1)
        c = np.broadcast_to((lo + hi) / 2.0, (len(R), 3))
        h = np.broadcast_to((hi - lo) / 2.0, (len(R), 3)) + g
        cw = _rows_times(c[:, None], R.transpose(0, 2, 1))[:, 0] + t
        hw = _rows_times(h[:, None], np.abs(R).transpose(0, 2, 1))[:, 0]
        hw = hw * (1.0 + 1e-12) + 1e-12  # the products' rounding, outwards
        return np.any((cw - hw > self._obs_hi[j] + g) | (self._obs_lo[j] - g > cw + hw), axis=1)

    def _box(self, piece: int, T: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """The piece's box in the hand frame: (3,) each, or (n, 3) for poses T (n, 4, 4)
        (its box's rotated box, R c + t -+ |R| h: the corners' bounds to rounding, which
        _near's 1e-9 covers)."""
        lo, hi = self._piece_lo[piece], self._piece_hi[piece]
        if T is None:
            return lo, hi
        c, h = (lo + hi) / 2.0, (hi - lo) / 2.0
        R = T[:, :3, :3]
        mid = R[:, :, 0] * c[0] + R[:, :, 1] * c[1] + R[:, :, 2] * c[2] + T[:, :3, 3]
        A = np.abs(R)
        half = A[:, :, 0] * h[0] + A[:, :, 1] * h[1] + A[:, :, 2] * h[2]
        return mid - half, mid + half

    def _near(self, lo, hi, grow, olo, ohi) -> tuple[np.ndarray, np.ndarray]:
        """(rows, obstacles) (c,) each of the pairs whose boxes meet: a piece box [lo, hi]
        ((3,) or (n, 3)), grown by ``grow`` ((n,) or a number [m]), against the obstacle
        boxes olo, ohi (n, o, 3) of each row."""
        g = (self.margin + 1e-9 + np.asarray(grow, dtype=np.float64)).reshape(-1, 1, 1)
        lo = np.broadcast_to(lo, (len(olo), 3))[:, None, :]
        hi = np.broadcast_to(hi, (len(olo), 3))[:, None, :]
        meet = np.all((lo <= ohi + g) & (olo <= hi + g), axis=2)  # (n, o)
        return np.nonzero(meet)

    def _strokes(self, f: np.ndarray) -> tuple[list[tuple[int, int]], np.ndarray]:
        """(the grid keys (i_lo, i_hi) of the strokes, (n,) each pose's key's index): each
        pose's stroke from ``f`` to ``f + sweep``, its ends rounded outwards to the grid."""
        g = self.gripper
        q_c = np.atleast_1d(g.joint_value(f))
        q_o = np.atleast_1d(g.joint_value(np.minimum(f + self.sweep, g.max_finger)))
        lo, hi = np.minimum(q_c, q_o), np.maximum(q_c, q_o)
        i_lo = np.floor((lo - g.lower) / self._step + 1e-9).astype(np.int64)
        i_hi = np.ceil((hi - g.lower) / self._step - 1e-9).astype(np.int64)
        span = int(i_hi.max()) + 2  # the grid's keys as one integer each, in (i_lo, i_hi) order
        uniq, inv = np.unique(i_lo * span + i_hi, return_inverse=True)
        return [(int(u // span), int(u % span)) for u in uniq], inv.reshape(-1)

    def _swept_hulls(self, key: tuple[int, int]) -> _Swept:
        g = self.gripper
        cache = g._cache.setdefault("swept", {})
        if key not in cache:
            q_lo = max(g.lower, g.lower + key[0] * self._step)
            q_hi = min(g.upper, g.lower + key[1] * self._step)
            cache[key] = _Swept(g, q_lo, q_hi)
        return cache[key]


def _rows_times(d: np.ndarray, R: np.ndarray) -> np.ndarray:
    """(n, o, 3) ``d[k, j] @ R[k]`` for d (n, o, 3), R (n, 3, 3): three broadcast products
    (einsum and stacked matmul of 3 x 3 blocks are several times slower)."""
    out = d[:, :, 0, None] * R[:, None, 0]
    out += d[:, :, 1, None] * R[:, None, 1]
    out += d[:, :, 2, None] * R[:, None, 2]
    return out
