"""The helix sweep: a threaded part turned along its helix (:mod:`graspdb.parts.screw`) against
the other parts of its assembly, certified along the whole helix, not on samples only.

A helix is not a translation, so the Minkowski differences of the straight sweep
(:mod:`graspdb.geometry.sweep`) do not apply; the certificate is a Lipschitz bound instead. Under
H(s) a point at distance rho from the axis moves at |dx/ds| = sqrt(pitch^2 + (2 pi rho)^2)
[m / turn]; with rho_max the part's largest distance from its axis, between two samples
Delta s apart no point moves farther than ``step`` = Delta s * that speed. The
penetration depth of two convex pieces, and the signed distance, change by at most what
any point of one moves (B moved by at most e lies in B grown by e), so every pose
between two samples overlaps at most ``step / 2`` deeper than the nearer sample: the
helix's deepest overlap is at most ``deepest sample + step / 2`` (``HelixSweep.bound``),
exactly, with samples ``SCREW_SWEEP_STEP`` apart in point motion.

On the helix a threaded part may overlap the other parts by its ``depth`` (the format's
rule), plus what the two parts' convex pieces are measured to stick out of their meshes
(check-plan's allowance). Where the pieces go deeper, the meshes are measured
(:mod:`graspdb.geometry.exact_contact`, certified) at the deepest sample, so that a refusal
names the thread's real overlap.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import coal
import numpy as np

from graspdb import tolerances as tol
from graspdb.geometry.convex import coal_convex
from graspdb.geometry.exact_contact import cached_contact
from graspdb.parts.screw import Screw
from graspdb.transforms import Piece, inverse, transform_points


@dataclass(frozen=True)
class Mate:
    """Another part of the assembly: pieces (part frame), pose (4, 4) in the assembly
    frame, excess [m] of its pieces outside its mesh, mesh (V, F) or None, name."""

    pieces: Sequence[Piece]
    pose: np.ndarray
    excess: float = 0.0
    mesh: tuple[np.ndarray, np.ndarray] | None = None
    name: str = "mate"


@dataclass(frozen=True)
class HelixSweep:
    """The helix s = 0 .. turns of one threaded part (lengths in metres).

    ok : no pose on the helix overlaps a mate deeper than allowed;
    deepest : the deepest sampled overlap of the pieces (negative: the smallest gap), at
    s = ``at`` [turns] against ``mate``;
    bound : no pose overlaps deeper (certified: the worst piece's deepest + its step / 2);
    allowed : the allowance against that mate;
    mesh_depth : the meshes' overlap there (measured when the pieces went deeper than
    allowed; else None);  samples : poses of the most sampled piece;
    reason : why not ok ('' when ok).
    """

    ok: bool
    deepest: float
    at: float
    mate: str
    bound: float
    allowed: float
    samples: int
    step: float
    mesh_depth: float | None = None
    reason: str = ""


def helix_radius(vertices: np.ndarray, screw: Screw) -> float:
    """[m] the largest distance of vertices (n, 3) (part frame) from the screw's axis."""
    d = np.asarray(vertices, dtype=np.float64) - screw.point
    along = d @ screw.axis
    return float(np.sqrt(np.maximum((d * d).sum(axis=1) - along * along, 0.0)).max())


def helix_samples(screw: Screw, radius: float, step: float = tol.SCREW_SWEEP_STEP) -> np.ndarray:
    """s (k,) from 0 to turns, evenly, no point within ``radius`` [m] of the axis moving
    farther than ``step`` [m] between two."""
    speed = math.hypot(screw.pitch, 2.0 * math.pi * radius)  # [m / turn]
    k = max(2, int(math.ceil(screw.turns * speed / step)) + 1)
    return np.linspace(0.0, screw.turns, k)


def helix_sweep(
    screw: Screw,
    pieces: Sequence[Piece],
    assembled: np.ndarray,
    mates: Sequence[Mate],
    *,
    excess: float = 0.0,
    mesh: tuple[np.ndarray, np.ndarray] | None = None,
    step: float = tol.SCREW_SWEEP_STEP,
    name: str = "the threaded part",
) -> HelixSweep:
    """Sweep the part (``pieces`` in its frame, at ``assembled`` (4, 4) in the assembly
    frame when seated) along its helix against ``mates`` (module doc)."""
    sweeper = HelixSweeper(screw, pieces, assembled, excess=excess, mesh=mesh, step=step,
                           name=name)  # fmt: skip
    return sweeper.result([sweeper.against(m) for m in mates])


class HelixSweeper:
    """One threaded part's helix, prepared once (its pieces' shapes and samples) and swept
    against one mate at a time (:meth:`against`: what the mates of several sub-assemblies
    share), the worst of several mates then told by :meth:`result`: the same answer as
    ``helix_sweep`` over those mates. Arguments: ``helix_sweep``'s."""

    def __init__(
        self,
        screw: Screw,
        pieces: Sequence[Piece],
        assembled: np.ndarray,
        *,
        excess: float = 0.0,
        mesh: tuple[np.ndarray, np.ndarray] | None = None,
        step: float = tol.SCREW_SWEEP_STEP,
        name: str = "the threaded part",
    ):
        self.screw, self.pieces, self.excess, self.mesh, self.name = (
            screw, list(pieces), excess, mesh, name,
        )  # fmt: skip
        A = np.asarray(assembled, dtype=np.float64)
        self.geo = [coal_convex(v, f) for v, f in pieces]
        # each piece sampled for its own radius: the thread's pieces need fewer than the head's
        plan = []
        for v, _ in pieces:
            S = helix_samples(screw, helix_radius(v, screw), step)
            speed = math.hypot(screw.pitch, 2.0 * math.pi * helix_radius(v, screw))
            plan.append((S, screw.turns / (len(S) - 1) * speed, A @ screw.at(S)))
        self.plan = plan
        self.samples = max(len(S) for S, _, _ in plan)
        self.real_step = max(st for _, st, _ in plan)
        # the whole part's box along the helix (assembly frame): mates outside it are not met
        sw = [np.einsum("kij,vj->kvi", P[:, :3, :3], np.asarray(v)) + P[:, None, :3, 3]
              for (v, _), (_, _, P) in zip(pieces, plan, strict=True)]  # fmt: skip
        self.grow = grow = self.real_step
        self.plo = np.min([w.min(axis=(0, 1)) for w in sw], axis=0) - grow
        self.phi = np.max([w.max(axis=(0, 1)) for w in sw], axis=0) + grow

    def against(self, mate: Mate) -> tuple | None:
        """The deepest sampled overlap with ``mate`` over the helix, as (bound - allowed,
        bound, sampled depth, s, mate, relative pose, allowed), or None when the mate is
        not near the helix."""
        screw = self.screw
        allowed = max(tol.SWEEP_CONTACT_TOL, screw.depth + self.excess + mate.excess)
        MV = transform_points(np.vstack([np.asarray(v) for v, _ in mate.pieces]), mate.pose)
        if (MV.min(axis=0) > self.phi).any() or (MV.max(axis=0) < self.plo).any():
            return None
        req, res = coal.DistanceRequest(), coal.DistanceResult()
        eye = coal.Transform3s()
        inv_m = inverse(np.asarray(mate.pose, dtype=np.float64))
        mg = [coal_convex(v, f) for v, f in mate.pieces]
        mlo = np.array([np.min(v, axis=0) for v, _ in mate.pieces])
        mhi = np.array([np.max(v, axis=0) for v, _ in mate.pieces])
        worst = None
        for a, (v, _), (S, st, poses) in zip(self.geo, self.pieces, self.plan, strict=True):
            rel = inv_m @ poses  # (k, 4, 4): the piece's part in the mate's frame
            # the piece's box at every sample, grown by its step: pruned only where no pose
            # between samples can reach the mate's piece either (farther than the step
            # apart: no deeper than -step there)
            W = np.einsum("kij,vj->kvi", rel[:, :3, :3], np.asarray(v)) + rel[:, None, :3, 3]
            lo, hi = W.min(axis=1) - st, W.max(axis=1) + st
            hit = ((lo[:, None] <= mhi[None]) & (hi[:, None] >= mlo[None])).all(axis=2)
            deep = np.full(len(S), -st)
            for k, j in np.argwhere(hit).tolist():
                T = rel[k]
                res.clear()
                tf = coal.Transform3s(T[:3, :3].copy(), T[:3, 3].copy())
                deep[k] = max(deep[k], -float(coal.distance(mg[j], eye, a, tf, req, res)))
            k = int(np.argmax(deep))
            cand = (deep[k] + st / 2 - allowed, deep[k] + st / 2, float(deep[k]), float(S[k]),
                    mate, rel[k], allowed)  # fmt: skip
            if worst is None or cand[0] > worst[0]:
                worst = cand
        return worst

    def result(self, worsts: Sequence[tuple | None]) -> HelixSweep:
        """The helix against the mates whose :meth:`against` are ``worsts`` (in order)."""
        worst = None
        for cand in worsts:
            if cand is not None and (worst is None or cand[0] > worst[0]):
                worst = cand
        samples, real_step, screw = self.samples, self.real_step, self.screw
        if worst is None:  # no mate comes near the helix
            return HelixSweep(True, -self.grow, 0.0, "", -self.grow / 2.0, 0.0, samples, real_step)
        _, bound, deepest, at, worst_mate, worst_rel, allowed_at = worst
        who = worst_mate.name
        if bound <= allowed_at:
            return HelixSweep(True, deepest, at, who, bound, allowed_at, samples, real_step)
        mesh_depth = None
        if self.mesh is not None and worst_mate.mesh is not None:
            c = cached_contact(*worst_mate.mesh, *self.mesh, worst_rel)
            mesh_depth = c.depth
        measured = (
            f"; measured on the meshes {mesh_depth * 1e3:.2f} mm" if mesh_depth is not None else ""
        )
        reason = (
            f"the thread of {self.name} overlaps {who} by up to {bound * 1e3:.2f} mm on its "
            f"helix (at s = {at:.3f} turns{measured}), deeper than its screw depth "
            f"{screw.depth * 1e3:.2f} mm (plus {(allowed_at - screw.depth) * 1e3:.2f} mm of the "
            "pieces' excess)"
        )
        return HelixSweep(
            False, deepest, at, who, bound, allowed_at, samples, real_step, mesh_depth, reason
        )


def start_pose(screw: Screw, assembled: np.ndarray) -> np.ndarray:
    """(4, 4) the part's pose at the thread's start (s = turns), assembly frame: where
    its ordinary removal (or insertion) begins."""
    return np.asarray(assembled, dtype=np.float64) @ screw.at(screw.turns)[0]


def points_on_helix(screw: Screw, assembled: np.ndarray, points: np.ndarray, s) -> np.ndarray:
    """Where part-frame points (n, 3) are at helix parameters s (k,): (k, n, 3), assembly
    frame."""
    P = np.asarray(assembled, dtype=np.float64) @ screw.at(s)
    return np.stack([transform_points(points, T) for T in P])
