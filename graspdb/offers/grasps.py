"""Force-closure grasps of a free part, and hand collision checks (coal).

Conventions are those of docs/internals.md: a grasp is ``hand_in_part (4, 4)`` with the
contact midpoint at ``gripper.pad_center(width / 2) + depth * e_z`` of the hand frame:
at the pads' centre (for the Franka Hand ``(0, 0, pad_center_z)``) or ``depth`` [m]
towards the fingertips (a fingertip pinch), and the contact segment along the gripper's
closing axis (``gripper.hand_axes[:, 1]``: hand y for the Franka Hand, hand x for the
2F-85); ``p0`` is the contact on the -closing side. The pose says it all: the planner
and the plan's ``contacts`` need no other field.

The sampler (:func:`plan_grasps`)
---------------------------------
1. ``n_samples`` surface points, chosen by area with ``numpy.random.default_rng(seed)``.
2. The closing line through each sample along its inward normal is intersected with
   every triangle of the mesh (one vectorised Moeller-Trumbore pass, no Python loop per
   ray; :mod:`graspdb.offers.mesh_rays`, as is step 1). The sample is where the line enters
   material (``p0``); every later hit where it leaves material is a far contact ``p1``:
   the thinnest wall through the sample, a cup's rim, one wall of a tube or a frame,
   and (the last exit) the outermost pair. A finger may sit in a hole or a pocket on
   the sample's side; whether it fits is the hand collision check's to say (step 5).
   Hits at one point (an edge, a vertex) count once; where they disagree the line only
   grazes the surface there.
3. Force closure with Coulomb friction ``mu``: both contact normals within
   ``atan(mu)`` of the line (at ``p0`` the line *is* the normal). The jaw must open to
   ``width + 2 * clearance <= gripper.jaw_max``, and ``width >= max(JAW_MIN_WIDTH,
   gripper.jaw_min)``.
4. ``n_rolls`` palm orientations per pair: rotations about the contact line by
   ``2 pi k / n_rolls``, starting from the part-frame axis most perpendicular to the line
   (so box-like parts get palm directions along their faces); the hand's closing axis
   along the line, the pads at the opening the width asks for.
4b. Depths along the pads (as Dex-Net and ACRONYM sample the grasp depth along the
   approach): GRASP_DEPTH_LEVELS offsets of the contact midpoint from the pads' centres
   towards the fingertips, the last PAD_EDGE_MARGIN inside the pads' ends
   (``gripper.pad_reach``). The centre level is tried for every pair and roll; a
   shallower level only where its closed hand clears a table by TABLE_CLEARANCE that no
   deeper collision-free level of that pair and roll clears (:class:`_TableCover`). The
   tables: the ``placements`` given, and the plane touching the part's hull across the
   approach (the table under a grasp from above, whatever the part rests on: a pin
   lying on its side is in no stable placement). Without ``placements`` nothing asks
   for a pinch: the centres only. Nor is a candidate checked whose hand is nearly where
   a collision-free deeper grasp at least as good has it (step 6 would remove it as
   that one's near-duplicate). A pin, a plate or a peg lying on the table is pinched by
   the fingertips where the pads' centres would put the hand into the table; an
   ordinary part gets few more grasps.
5. Collision-free against the part's convex pieces (coal): the palm, and each finger
   over its whole closing stroke, from the pre-grasp finger ``width / 2 + clearance``
   down to ``width / 2 + GRASP_CLOSED_EPS`` (the pads touch the part at the contacts by
   construction, so they stop GRASP_CLOSED_EPS short). The closed end is what makes "the
   contacts fit the pads": a flat pad closing on the part must meet it at the contact,
   not first somewhere else (on a tilted or curved face, or a neighbouring feature); the
   stroke is what the plan checker's finger sweep tests. The pre-grasp clearance per
   side is JAW_CLEARANCE; a grasp whose fingers only fit with less (a finger in a narrow
   hole, a part almost as wide as the jaw) is checked again with JAW_CLEARANCE_MIN, and
   each grasp keeps the clearance it passed with (the planner opens the hand that far).
6. Quality in [0, 1] (see :func:`grasp_quality`, times ``1 - GRASP_DEPTH_WEIGHT`` at the
   fingertip end, linearly from the centre: the deeper grasp first where both are
   feasible), order by descending quality (ties: by sample, roll index, then depth),
   then greedy removal of near-duplicates (see :func:`dedup`: by the hand's pose, so a
   fingertip grasp whose hand is where a deeper grasp's is, on the same faces, goes).
Same inputs and seed give bit-identical arrays.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from graspdb.errors import BuildError, MeshError
from graspdb.grippers.gripper import Gripper
from graspdb.grippers.hand import HandCollision, hand_min_z, open_finger
from graspdb.offers.mesh_rays import line_exits, sample_surface
from graspdb.tolerances import (
    FRICTION_MU,
    GRASP_CLOSED_EPS,
    GRASP_DEDUP_ANG,
    GRASP_DEDUP_POS,
    GRASP_DEPTH_LEVELS,
    GRASP_DEPTH_WEIGHT,
    GRASP_ROLLS,
    GRASP_SAMPLES,
    JAW_CLEARANCE,
    JAW_CLEARANCE_MIN,
    JAW_MIN_WIDTH,
    PAD_EDGE_MARGIN,
    TABLE_CLEARANCE,
)
from graspdb.transforms import Piece

# ---------------------------------------------------------------------- grasp set


@dataclass
class GraspSet:
    """Grasps of one part, best first.

    hand_in_part : (n, 4, 4) float64 hand frames in the part frame.
    p0, p1 : (n, 3) float64 contacts [m] on the -closing and +closing finger sides.
    width : (n,) float64 contact width |p1 - p0| [m] (finger = width / 2 when closed).
    quality : (n,) float64 in [0, 1], see :func:`grasp_quality`.
    cone_angle : (n,) float64 largest angle [rad] between a contact normal and the line.
    arm : (n,) float64 distance [m] of the centre of mass from the contact line.
    roll : (n,) int64 roll index k (rotation 2 pi k / n_rolls about the contact line).
    sample : (n,) int64 index of the surface sample that produced the grasp.
    clearance : (n,) float64 [m] per side: the hand opens to width / 2 + this before it
        closes (JAW_CLEARANCE, or JAW_CLEARANCE_MIN where only that fits).
    depth : (n,) float64 [m] how far the contact midpoint sits from the pads' centres
        towards the fingertips (0: at the centres; see step 4b).
    gripper_digest : Gripper.digest() of the gripper the grasps are for.
    params : the parameters used (mu, n_samples, n_rolls, seed, ...), JSON-safe.
    """

    hand_in_part: np.ndarray
    p0: np.ndarray
    p1: np.ndarray
    width: np.ndarray
    quality: np.ndarray
    cone_angle: np.ndarray
    arm: np.ndarray
    roll: np.ndarray
    sample: np.ndarray
    clearance: np.ndarray
    depth: np.ndarray
    gripper_digest: str = ""
    params: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.width)

    @property
    def finger(self) -> np.ndarray:
        """(n,) finger value when closed on the part [m] (= width / 2)."""
        return self.width / 2.0

    def open_finger(self, gripper: Gripper) -> np.ndarray:
        """(n,) pre-grasp finger value [m]: width / 2 + clearance, capped at the jaw."""
        return open_finger(self.width, gripper, self.clearance)

    def subset(self, idx: np.ndarray) -> GraspSet:
        """The grasps at ``idx`` (int indices or bool mask), same order as given."""
        return GraspSet(
            **{k: getattr(self, k)[idx] for k in _ARRAY_FIELDS},
            gripper_digest=self.gripper_digest,
            params=dict(self.params),
        )


_ARRAY_FIELDS = (
    "hand_in_part",
    "p0",
    "p1",
    "width",
    "quality",
    "cone_angle",
    "arm",
    "roll",
    "sample",
    "clearance",
    "depth",
)


def _empty(gripper: Gripper, params: dict) -> GraspSet:
    arrays = {k: np.zeros(0) for k in _ARRAY_FIELDS}
    arrays.update(hand_in_part=np.zeros((0, 4, 4)), p0=np.zeros((0, 3)), p1=np.zeros((0, 3)))
    arrays.update(roll=np.zeros(0, np.int64), sample=np.zeros(0, np.int64))
    return GraspSet(**arrays, gripper_digest=gripper.digest(), params=params)


# ---------------------------------------------------------------------- geometry steps


def roll_frames(y: np.ndarray, n_rolls: int) -> np.ndarray:
    """Hand rotations about the contact lines.

    y : (m, 3) unit closing axes. Returns (m, n_rolls, 3, 3) rotations whose second
    column is y and whose third (approach) column is ``cos(a) e + sin(a) (y x e)``,
    a = 2 pi k / n_rolls, with e the part-frame axis most perpendicular to y (projected).
    """
    axis = np.argmin(np.abs(y), axis=1)  # ties -> lowest index: deterministic
    e = np.zeros_like(y)
    e[np.arange(len(y)), axis] = 1.0
    e = e - np.sum(e * y, axis=1, keepdims=True) * y
    e /= np.linalg.norm(e, axis=1, keepdims=True)
    b = np.cross(y, e)
    ang = 2.0 * np.pi * np.arange(n_rolls) / n_rolls
    ca, sa = np.cos(ang)[None, :, None], np.sin(ang)[None, :, None]
    z = ca * e[:, None, :] + sa * b[:, None, :]  # (m, r, 3)
    yy = np.broadcast_to(y[:, None, :], z.shape)
    x = np.cross(yy, z)
    return np.stack([x, yy, z], axis=-1)  # columns x, y, z


def hand_rotations(grasp_frames: np.ndarray, gripper: Gripper) -> np.ndarray:
    """(n, 3, 3) hand rotations for grasp frames ``(n, 3, 3)`` (columns: x, the closing
    axis, the approach axis, in the part frame): ``R_grasp @ hand_axes^T``. The Franka
    Hand closes along its own y: its hand frame is the grasp frame."""
    C = gripper.hand_axes
    if np.array_equal(C, np.eye(3)):
        return grasp_frames
    return grasp_frames @ C.T


def grasp_quality(cone_angle: np.ndarray, arm: np.ndarray, mu: float, radius: float) -> np.ndarray:
    """Grasp quality in [0, 1], (n,) float64.

    ``0.5 * (1 - cone_angle / atan(mu)) + 0.5 * (1 - min(arm / radius, 1))``:
    the friction-cone margin (how far the worse contact is from slipping under the
    squeeze alone) and the torque arm (distance of the centre of mass from the contact
    line: gravity and inertial loads twist the part about that line, and the pads resist
    only a limited torque), normalised by the part's radius about its centre of mass.
    Equal weights: neither term dominates the other across the demo parts.
    """
    cone = 1.0 - np.asarray(cone_angle) / math.atan(mu)
    torque = 1.0 - np.minimum(np.asarray(arm) / max(radius, 1e-12), 1.0)
    return np.clip(0.5 * cone + 0.5 * torque, 0.0, 1.0)


def dedup(centres: np.ndarray, rotations: np.ndarray, pos_tol: float, ang_tol: float) -> np.ndarray:
    """Greedy near-duplicate removal, (m,) int64 indices kept (increasing).

    centres : (n, 3) grasp centres [m]: the points midway between the pads' centres, in
    the part frame (a grasp at depth 0 has its contact midpoint there), so that with the
    rotation they fix the hand's pose; rotations : (n, 3, 3); the input is sorted best
    first. Grasp j is a near-duplicate of i < j when the centres are closer than
    ``pos_tol`` AND the rotations differ by less than ``ang_tol`` [rad]: the hand is
    in nearly the same pose, closing on the same faces (whether the contacts are at the
    pads' centres or towards the fingertips); walking best first, each kept grasp
    removes its later near-duplicates.
    """
    n = len(centres)
    if n < 2:
        return np.arange(n, dtype=np.int64)
    # Candidate pairs in a 6-d embedding (centre / pos_tol, approach axis / ang_tol): two
    # rotations less than ang_tol apart have approach axes less than ang_tol apart, so
    # every near-duplicate pair lies within sqrt(2) there; the exact test follows.
    emb = np.hstack([centres / pos_tol, rotations[:, :, 2] / ang_tol])
    pairs = cKDTree(emb, balanced_tree=False).query_pairs(
        math.sqrt(2.0) * (1 + 1e-9), output_type="ndarray"
    )
    if not len(pairs):
        return np.arange(n, dtype=np.int64)
    pairs = np.sort(pairs, axis=1)
    i, j = pairs[:, 0], pairs[:, 1]
    near = np.einsum("ki,ki->k", centres[i] - centres[j], centres[i] - centres[j]) < pos_tol**2
    i, j = i[near], j[near]
    tr = np.einsum("kab,kab->k", rotations[i], rotations[j])  # trace(Ri^T Rj)
    close = (tr - 1.0) / 2.0 > math.cos(ang_tol)
    i, j = i[close], j[close]
    order = np.lexsort((j, i))
    i, j = i[order], j[order]
    starts = np.searchsorted(i, np.arange(n + 1))
    removed = np.zeros(n, dtype=bool)
    for a in np.unique(i).tolist():
        if not removed[a]:
            removed[j[starts[a] : starts[a + 1]]] = True
    return np.flatnonzero(~removed).astype(np.int64)


# ---------------------------------------------------------------------- the sampler


def plan_grasps(
    mesh: trimesh.Trimesh,
    com: np.ndarray,
    pieces: Sequence[Piece],
    gripper: Gripper,
    mu: float = FRICTION_MU,
    n_samples: int = GRASP_SAMPLES,
    n_rolls: int = GRASP_ROLLS,
    seed: int = 0,
    placements: np.ndarray | None = None,
    table_clearance: float = TABLE_CLEARANCE,
) -> GraspSet:
    """Force-closure, collision-free grasps of a free part (algorithm: module docstring).

    mesh : the part (watertight, part frame, metres). com : (3,) centre of mass [m].
    pieces : the part's convex pieces [(V (k, 3), F (l, 3))] for hand collision.
    gripper : the hand. mu : friction coefficient. n_samples : surface samples.
    n_rolls : palm orientations per contact pair. seed : surface sampling seed.
    placements : (k, 4, 4) the part's stable placements (part frame in the table frame),
        which decide where shallower pad depths are tried (step 4b); None: no table is
        known, the contacts go to the pads' centres only.
    table_clearance : [m] the hand's height above the table that counts as clearing it.
    Returns a GraspSet, best first (possibly empty). Raises MeshError, BuildError.

    Long on purpose: it reads as the module docstring's numbered stages in order (the
    contact pairs, the palm rolls, the depths, collisions, quality, order and
    near-duplicates), the arrays of one stage feeding the next; the stages' work is in
    the functions above and below.
    """
    if mu <= 0 or n_samples < 1 or n_rolls < 1:
        raise BuildError(
            f"grasp sampling needs mu > 0, n_samples >= 1, n_rolls >= 1 (got {mu}, "
            f"{n_samples}, {n_rolls})"
        )
    if len(mesh.faces) == 0:
        raise MeshError("the mesh has no faces")
    params = dict(
        mu=float(mu),
        n_samples=int(n_samples),
        n_rolls=int(n_rolls),
        seed=int(seed),
        jaw_clearance=JAW_CLEARANCE,
        jaw_clearance_min=JAW_CLEARANCE_MIN,
        closed_eps=GRASP_CLOSED_EPS,
        dedup_pos=GRASP_DEDUP_POS,
        dedup_ang=GRASP_DEDUP_ANG,
        depth_levels=GRASP_DEPTH_LEVELS if placements is not None else 1,
        pad_edge_margin=PAD_EDGE_MARGIN,
        depth_weight=GRASP_DEPTH_WEIGHT,
        depth_by_placements=placements is not None,
    )
    normals = np.asarray(mesh.face_normals, dtype=np.float64)
    if mesh.is_watertight and mesh.volume < 0:
        normals = -normals  # inward-wound file: make the normals point out
    c = _contact_pairs(mesh, normals, np.random.default_rng(seed), n_samples, gripper, mu)
    if not len(c.w):
        return _empty(gripper, params)
    # 4. palm orientations about each contact line
    R = hand_rotations(roll_frames(c.y, n_rolls).reshape(-1, 3, 3), gripper)
    pair = np.repeat(np.arange(len(c.w)), n_rolls)
    roll = np.tile(np.arange(n_rolls, dtype=np.int64), len(c.w))
    mid = (c.p0 + c.p1) / 2.0
    # 4b, 5. depths along the pads, each level's candidates checked for collisions
    pad = gripper.pad_center(c.w / 2.0)[pair]  # (n, 3) the pads' centres, hand frame
    reach = np.maximum(gripper.pad_reach(c.w / 2.0) - PAD_EDGE_MARGIN, 0.0)[pair]  # (n,)
    levels = depth_fractions(GRASP_DEPTH_LEVELS if placements is not None else 1)
    com = np.asarray(com, dtype=np.float64).reshape(3)
    rel = com - c.p0
    arm_pair = np.linalg.norm(rel - np.sum(rel * c.y, axis=1, keepdims=True) * c.y, axis=1)
    radius = float(np.linalg.norm(np.asarray(mesh.vertices) - com, axis=1).max())
    q_pair = grasp_quality(c.ang1, arm_pair, mu, radius)  # (m,) at the pads' centres
    found = []  # per level: (candidate indices, hand poses, clearances, level)
    checks = _HandChecks(gripper, pieces)
    for lv, frac in enumerate(levels):
        T = _hand_poses(R, mid[pair], pad, frac * reach)
        if lv == 0:
            todo = np.arange(len(R))
            if len(levels) > 1:
                hull = np.asarray(mesh.convex_hull.vertices, dtype=np.float64)
                table = _TableCover(placements, gripper, T, c.w[pair], hull, table_clearance)
        else:
            todo = table.useful(frac * reach)
            todo = todo[reach[todo] > 0]
            q = q_pair[pair[todo]] * (1.0 - GRASP_DEPTH_WEIGHT * frac)
            todo = todo[~_dominated(found, pad, q_pair[pair], levels, T[todo], pad[todo], q)]
        ok, clearance = _collision_free(T[todo], c.w[pair][todo], gripper, checks)
        cand = todo[ok]
        if len(levels) > 1:
            table.cover(cand, frac * reach)
        found.append((cand, T[cand], clearance, np.full(len(cand), lv, dtype=np.int64)))
    keep, T, clearance, level = (np.concatenate(a) for a in zip(*found, strict=True))
    if not len(keep):
        return _empty(gripper, params)
    # 6. quality, order, near-duplicates
    pk = pair[keep]
    depth = levels[level] * reach[keep]
    arm, cone = arm_pair[pk], c.ang1[pk]
    qual = q_pair[pk] * (1.0 - GRASP_DEPTH_WEIGHT * levels[level])
    rl = roll[keep]
    # ties: by contact pair (sample, then its exits in order along the line), roll, depth
    order = np.lexsort((level, rl, pk, -qual))
    T, pk, arm, cone, qual, rl, clearance, depth = (
        a[order] for a in (T, pk, arm, cone, qual, rl, clearance, depth)
    )
    # the hands' poses, not the contacts, tell duplicates: mid - depth * approach
    centre = mid[pk] - depth[:, None] * T[:, :3, 2]
    sel = dedup(centre, T[:, :3, :3], GRASP_DEDUP_POS, GRASP_DEDUP_ANG)
    pk = pk[sel]
    return GraspSet(
        hand_in_part=T[sel],
        p0=c.p0[pk],
        p1=c.p1[pk],
        width=c.w[pk],
        quality=qual[sel],
        cone_angle=cone[sel],
        arm=arm[sel],
        roll=rl[sel],
        sample=c.sample[pk],
        clearance=clearance[sel],
        depth=depth[sel],
        gripper_digest=gripper.digest(),
        params=params,
    )


def depth_fractions(levels: int) -> np.ndarray:
    """(levels,) the pad depths tried, as fractions of the reach: 0 (the pads' centres)
    to 1 (PAD_EDGE_MARGIN inside the fingertip end), evenly spaced."""
    if levels < 1:
        raise BuildError(f"GRASP_DEPTH_LEVELS must be at least 1, got {levels}")
    return np.linspace(0.0, 1.0, levels) if levels > 1 else np.zeros(1)


def _hand_poses(R: np.ndarray, mid: np.ndarray, pad: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """(n, 4, 4) hand frames in the part frame: rotations R (n, 3, 3), the contact
    midpoints mid (n, 3) at the hand-frame points ``pad + depth * e_z`` (pad (n, 3),
    depth (n,) [m] towards the fingertips)."""
    at = pad.copy()
    at[:, 2] += depth
    T = np.tile(np.eye(4), (len(R), 1, 1))
    T[:, :3, :3] = R
    T[:, :3, 3] = mid - np.einsum("nij,nj->ni", R, at)
    return T


def _embed(centres: np.ndarray, R: np.ndarray) -> np.ndarray:
    """(n, 6) :func:`dedup`'s embedding: centres / pos_tol, approach axes / ang_tol."""
    return np.hstack([centres / GRASP_DEDUP_POS, R[:, :, 2] / GRASP_DEDUP_ANG])


def _dominated(found, pad, q_cand, levels, T, pad_t, q) -> np.ndarray:
    """(len(T),) which hands T (n, 4, 4) of a shallower level (quality q (n,), pads'
    centres pad_t (n, 3) in the hand frame) have nearly the pose of a collision-free
    grasp of a deeper level at least as good: :func:`dedup` would remove them anyway,
    so they are not collision-checked. found : the deeper levels' (candidate indices,
    hand poses, clearances, level); pad (N, 3), q_cand (N,): every candidate's."""
    idx = np.concatenate([f[0] for f in found])
    if not len(idx) or not len(T):
        return np.zeros(len(T), dtype=bool)
    F = np.concatenate([f[1] for f in found])
    fq = q_cand[idx] * (1.0 - GRASP_DEPTH_WEIGHT * levels[np.concatenate([f[3] for f in found])])
    fc = F[:, :3, 3] + np.einsum("nij,nj->ni", F[:, :3, :3], pad[idx])  # pads' centres, part
    cc = T[:, :3, 3] + np.einsum("nij,nj->ni", T[:, :3, :3], pad_t)
    hits = cKDTree(_embed(fc, F[:, :3, :3]), balanced_tree=False).sparse_distance_matrix(
        cKDTree(_embed(cc, T[:, :3, :3]), balanced_tree=False),
        math.sqrt(2.0) * (1 + 1e-9),
        output_type="ndarray",
    )
    i, j = hits["i"].astype(np.int64), hits["j"].astype(np.int64)
    near = np.einsum("ki,ki->k", fc[i] - cc[j], fc[i] - cc[j]) < GRASP_DEDUP_POS**2
    near &= fq[i] >= q[j]
    i, j = i[near], j[near]  # the rotations' test only on the pairs left (elementwise)
    tr = np.einsum("kab,kab->k", F[i, :3, :3], T[j, :3, :3])
    near = (tr - 1.0) / 2.0 > math.cos(GRASP_DEDUP_ANG)
    out = np.zeros(len(T), dtype=bool)
    out[j[near]] = True
    return out


class _TableCover:
    """Step 4b's bookkeeping: which tables each candidate (pair and roll) already has a
    collision-free grasp clearing, over the depth levels tried so far.

    The tables: the part's ``placements`` (k, 4, 4), and for each candidate the plane
    that touches the part's convex hull across its approach axis (the table under a
    grasp from straight above, whatever the part rests on: a pin lying on its side,
    which no stable placement holds, rests there). T0 : (n, 4, 4) the candidates' hands
    at depth 0; w : (n,) their contact widths [m]; hull : (v, 3) the part's hull
    vertices; clearance : [m] above the table plane.

    A hand at depth s is the one at depth 0 moved back by s along its approach axis, so
    its lowest point moves by ``-s * a_z`` (a_z: the approach axis's table z): the hand
    is measured once, at depth 0, closed on the part (the open hand's lowest point is
    rarely lower: the fingers slide across the approach, or swing back towards the
    palm). This only chooses the depths worth a collision check; the placements' grasp
    lists are computed exactly afterwards (``graspdb.offers.placements.grasps_clearing_table``).
    """

    def __init__(self, placements, gripper: Gripper, T0, w, hull, clearance: float):
        P = np.asarray(placements, dtype=np.float64).reshape(-1, 4, 4)
        a, t = T0[:, :3, 2], T0[:, :3, 3]
        far = np.concatenate(
            [(a[k : k + _HULL_BLOCK] @ hull.T).max(axis=1) for k in range(0, len(a), _HULL_BLOCK)]
        )
        # the hand upside down over the plane across its approach, the part on that plane
        H = np.tile(np.diag([1.0, -1.0, -1.0, 1.0]), (len(T0), 1, 1))
        H[:, 2, 3] = far - np.sum(a * t, axis=1)
        low = [hand_min_z(gripper, H, w / 2.0)]
        low += [hand_min_z(gripper, Q @ T0, w / 2.0) for Q in P]
        self.low = np.stack(low, axis=1) - clearance  # (n, 1 + k) >= 0: clears at depth 0
        self.az = np.hstack([-np.ones((len(T0), 1)), a @ P[:, 2, :3].T])  # (n, 1 + k)
        self.covered = np.zeros(self.low.shape, dtype=bool)

    def _clears(self, idx: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """(len(idx), 1 + k) the candidates idx at depths (len(idx),) [m] clear each table."""
        return self.low[idx] - depth[:, None] * self.az[idx] >= 0.0

    def useful(self, depth: np.ndarray) -> np.ndarray:
        """Candidates (indices) that at ``depth (n,)`` [m] clear a table not yet covered."""
        idx = np.flatnonzero(~self.covered.all(axis=1))
        return idx[(self._clears(idx, depth[idx]) & ~self.covered[idx]).any(axis=1)]

    def cover(self, idx: np.ndarray, depth: np.ndarray) -> None:
        """Candidates idx, found collision-free at ``depth (n,)`` [m]."""
        if len(idx):
            self.covered[idx] |= self._clears(idx, depth[idx])


_HULL_BLOCK = 2048  # approach axes per block against the hull's vertices (memory)


@dataclass
class _Pairs:
    """Antipodal contact pairs: p0, p1 (m, 3), width w (m,), closing axis y (m, 3),
    the far contact's cone angle ang1 (m,) and the surface sample each came from."""

    p0: np.ndarray
    p1: np.ndarray
    w: np.ndarray
    y: np.ndarray
    ang1: np.ndarray
    sample: np.ndarray


def _contact_pairs(mesh, normals, rng, n_samples: int, gripper: Gripper, mu: float) -> _Pairs:
    """Steps 1-3 of the module docstring: samples, their exits, the friction cones."""
    pts, face = sample_surface(mesh, int(n_samples), rng)
    d = -normals[face]  # inward: the direction the sample's finger pushes
    lo_w = max(JAW_MIN_WIDTH, gripper.jaw_min)
    hi_w = gripper.jaw_max - 2.0 * JAW_CLEARANCE_MIN + 1e-12
    tri = np.asarray(mesh.triangles, dtype=np.float64)
    ray, w, f1 = line_exits(tri, normals, pts, d, lo_w, hi_w)
    y = d[ray]
    # friction cone at p1: the far face's outward normal within atan(mu) of the squeeze
    ang1 = np.arccos(np.clip(np.sum(normals[f1] * y, axis=1), -1.0, 1.0))
    fc = ang1 <= math.atan(mu)
    ray, w, y, ang1 = ray[fc], w[fc], y[fc], ang1[fc]
    p0 = pts[ray]
    return _Pairs(p0, p0 + w[:, None] * y, w, y, ang1, ray.astype(np.int64))


def _collision_free(
    T: np.ndarray, w: np.ndarray, gripper: Gripper, checks: _HandChecks
) -> tuple[np.ndarray, np.ndarray]:
    """Step 5: the hand poses ``T (n, 4, 4)`` (contact widths ``w (n,)``) whose palm and
    closing fingers miss the part; returns (kept indices, their clearance per side [m]).

    The fingers are checked over the stroke from width / 2 + JAW_CLEARANCE (where the jaw
    opens that far) and, for those that collide there, from width / 2 +
    JAW_CLEARANCE_MIN, down to GRASP_CLOSED_EPS off the contacts (one swept check each).
    checks : the part's checkers (built once for all the depth levels).
    """
    closed = w / 2.0 + GRASP_CLOSED_EPS
    ok = np.flatnonzero(~checks.palm().collides(T, closed, fingers=False))
    clearance = np.zeros(len(T))
    # what collided over the longer stroke is tried first over the shorter (the checkers'
    # witnesses: the same hand and pieces)
    witness = np.full(len(T), -1, dtype=np.int64)
    for cl in (JAW_CLEARANCE, JAW_CLEARANCE_MIN):
        todo = ok[(clearance[ok] == 0.0) & (w[ok] + 2.0 * cl <= gripper.jaw_max + 1e-12)]
        if not len(todo):
            continue
        sweep = checks.sweep(cl)
        hit = sweep.collides(T[todo], closed[todo], palm=False, first=witness[todo])
        witness[todo] = sweep.witness
        clearance[todo[~hit]] = cl
    keep = np.flatnonzero(clearance > 0.0)
    return keep, clearance[keep]


class _HandChecks:
    """The hand checkers against one part's convex pieces, each built when first asked
    for and then kept (building one converts every piece to coal): the palm at the
    closed opening, and the fingers swept from a clearance [m] down to the contacts."""

    def __init__(self, gripper: Gripper, pieces: Sequence[Piece]):
        self.gripper, self.pieces = gripper, pieces
        self._palm: HandCollision | None = None
        self._sweeps: dict[float, HandCollision] = {}

    def palm(self) -> HandCollision:
        if self._palm is None:
            self._palm = HandCollision(self.gripper, self.pieces)
        return self._palm

    def sweep(self, clearance: float) -> HandCollision:
        if clearance not in self._sweeps:
            self._sweeps[clearance] = HandCollision(
                self.gripper, self.pieces, sweep=clearance - GRASP_CLOSED_EPS
            )
        return self._sweeps[clearance]
