"""Force-closure grasps of a free part, and hand collision checks (coal).

Conventions are those of docs/internals.md: a grasp is ``hand_in_part (4, 4)`` with the
contact midpoint at the pads' centre ``gripper.pad_center(width / 2)`` of the hand frame
(for the Franka Hand ``(0, 0, pad_center_z)``) and the contact segment along the
gripper's closing axis (``gripper.hand_axes[:, 1]``: hand y for the Franka Hand, hand x
for the 2F-85); ``p0`` is the contact on the -closing side.

The sampler (:func:`plan_grasps`)
---------------------------------
1. ``n_samples`` surface points, chosen by area with ``numpy.random.default_rng(seed)``.
2. The closing line through each sample along its inward normal is intersected with
   every triangle of the mesh (one vectorised Moeller-Trumbore pass, no Python loop per
   ray; :mod:`graspdb.mesh_rays`, as is step 1). The sample is where the line enters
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
6. Quality in [0, 1] (see :func:`grasp_quality`), order by descending quality (ties: by
   sample then roll index), then greedy removal of near-duplicates (see :func:`dedup`).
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
from graspdb.gripper import Gripper
from graspdb.hand import HandCollision, open_finger
from graspdb.mesh_rays import line_exits, sample_surface
from graspdb.tolerances import (
    FRICTION_MU,
    GRASP_CLOSED_EPS,
    GRASP_DEDUP_ANG,
    GRASP_DEDUP_POS,
    GRASP_ROLLS,
    GRASP_SAMPLES,
    JAW_CLEARANCE,
    JAW_CLEARANCE_MIN,
    JAW_MIN_WIDTH,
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

    centres : (n, 3) grasp centres (contact midpoints) [m]; rotations : (n, 3, 3); the
    input is sorted best first. Grasp j is a near-duplicate of i < j when the centres
    are closer than ``pos_tol`` AND the rotations differ by less than ``ang_tol`` [rad];
    walking best first, each kept grasp removes its later near-duplicates.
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
) -> GraspSet:
    """Force-closure, collision-free grasps of a free part (algorithm: module docstring).

    mesh : the part (watertight, part frame, metres). com : (3,) centre of mass [m].
    pieces : the part's convex pieces [(V (k, 3), F (l, 3))] for hand collision.
    gripper : the hand. mu : friction coefficient. n_samples : surface samples.
    n_rolls : palm orientations per contact pair. seed : surface sampling seed.
    Returns a GraspSet, best first (possibly empty). Raises MeshError, BuildError.

    Long on purpose: it reads as the module docstring's numbered stages in order (the
    contact pairs, the palm rolls, collisions, quality, order and near-duplicates),
    the arrays of one stage feeding the next; the stages' work is in the functions
    above.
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
    T = np.tile(np.eye(4), (len(R), 1, 1))
    T[:, :3, :3] = R
    # the contact midpoint at the pads' centre, which may move with the opening
    pad = gripper.pad_center(c.w / 2.0)[pair]  # (n, 3) in the hand frame
    T[:, :3, 3] = mid[pair] - np.einsum("nij,nj->ni", R, pad)
    # 5. collisions
    keep, clearance = _collision_free(T, c.w[pair], gripper, pieces)
    if not len(keep):
        return _empty(gripper, params)
    # 6. quality, order, near-duplicates
    pk = pair[keep]
    line = c.y[pk]
    com = np.asarray(com, dtype=np.float64).reshape(3)
    rel = com - c.p0[pk]
    arm = np.linalg.norm(rel - np.sum(rel * line, axis=1, keepdims=True) * line, axis=1)
    radius = float(np.linalg.norm(np.asarray(mesh.vertices) - com, axis=1).max())
    cone = c.ang1[pk]
    qual = grasp_quality(cone, arm, mu, radius)
    rl = roll[keep]
    # ties: by contact pair (sample, then its exits in order along the line), then roll
    order = np.lexsort((rl, pk, -qual))
    keep, pk, arm, cone, qual, rl, clearance = (
        a[order] for a in (keep, pk, arm, cone, qual, rl, clearance)
    )
    sel = dedup(mid[pk], T[keep, :3, :3], GRASP_DEDUP_POS, GRASP_DEDUP_ANG)
    keep, pk = keep[sel], pk[sel]
    return GraspSet(
        hand_in_part=T[keep],
        p0=c.p0[pk],
        p1=c.p1[pk],
        width=c.w[pk],
        quality=qual[sel],
        cone_angle=cone[sel],
        arm=arm[sel],
        roll=rl[sel],
        sample=c.sample[pk],
        clearance=clearance[sel],
        gripper_digest=gripper.digest(),
        params=params,
    )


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
    T: np.ndarray, w: np.ndarray, gripper: Gripper, pieces: Sequence[Piece]
) -> tuple[np.ndarray, np.ndarray]:
    """Step 5: the hand poses ``T (n, 4, 4)`` (contact widths ``w (n,)``) whose palm and
    closing fingers miss the part; returns (kept indices, their clearance per side [m]).

    The fingers are checked over the stroke from width / 2 + JAW_CLEARANCE (where the jaw
    opens that far) and, for those that collide there, from width / 2 +
    JAW_CLEARANCE_MIN, down to GRASP_CLOSED_EPS off the contacts (one swept check each).
    """
    closed = w / 2.0 + GRASP_CLOSED_EPS
    palm = HandCollision(gripper, pieces)
    ok = np.flatnonzero(~palm.collides(T, closed, fingers=False))
    clearance = np.zeros(len(T))
    for cl in (JAW_CLEARANCE, JAW_CLEARANCE_MIN):
        todo = ok[(clearance[ok] == 0.0) & (w[ok] + 2.0 * cl <= gripper.jaw_max + 1e-12)]
        if not len(todo):
            continue
        hc = HandCollision(gripper, pieces, sweep=cl - GRASP_CLOSED_EPS)
        free = todo[~hc.collides(T[todo], closed[todo], palm=False)]
        clearance[free] = cl
    keep = np.flatnonzero(clearance > 0.0)
    return keep, clearance[keep]
