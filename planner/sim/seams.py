"""Convex pieces for contact: each piece grown across its seams with the others.

A part's convex pieces meet at internal faces (seams) that are not on its surface. A
pad pressing a face next to a seam overlaps the piece beyond the seam by a sliver, and
MuJoCo's convex collision separates the two along the shortest way out: through the
seam, sideways, so the squeeze pushes the part along the pad (we saw 4 mm on the paper
task's L block). Physics has no seam. Growing each piece by SIM_SEAM_OVERLAP across its
seam faces, into its neighbour (inside the part), makes that way out longer than any
contact penetration, and changes nothing on the surface.

A piece's hull facets whose centres lie farther than SIM_SEAM_SURFACE_TOL from the
part's mesh are seams. Its grown version is the intersection of its facets' half-spaces
with the seam planes moved out; it is kept only where every new vertex is inside the
mesh or on it (else the overlap is halved, down to a tenth, then the piece is left as it is).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull, HalfspaceIntersection

from graspdb import tolerances as tol


def grown_pieces(
    pieces: list[tuple[np.ndarray, np.ndarray]], vertices: np.ndarray, faces: np.ndarray
) -> list[np.ndarray]:
    """The pieces' vertex arrays (k, 3) [m], part frame, each grown across its seams.

    pieces : (vertices (k, 3), faces) as stored; vertices, faces : the part's mesh."""
    if len(pieces) < 2:
        return [np.asarray(V, dtype=float) for V, _ in pieces]
    import trimesh  # the part's mesh for distances and containment (scene build only)

    mesh = trimesh.Trimesh(np.asarray(vertices), np.asarray(faces), process=False)
    return [_grown(np.asarray(V, dtype=float), mesh) for V, _ in pieces]


def _signed(mesh, points: np.ndarray) -> np.ndarray:
    import trimesh  # as above: scene build only

    return trimesh.proximity.signed_distance(mesh, points)


def _grown(V: np.ndarray, mesh) -> np.ndarray:
    try:
        hull = ConvexHull(V)
    except Exception:  # a flat or degenerate piece: MuJoCo takes it as it is
        return V
    eq = hull.equations  # (f, 4): n . x + d <= 0 inside, per hull triangle
    centres = V[hull.simplices].mean(axis=1)  # (f, 3)
    _, dist, _ = mesh.nearest.on_surface(centres)
    seam = dist > tol.SIM_SEAM_SURFACE_TOL
    if not seam.any():
        return V
    inner = V.mean(axis=0)
    overlap = tol.SIM_SEAM_OVERLAP
    while overlap >= tol.SIM_SEAM_OVERLAP / 10:
        shifted = eq.copy()
        shifted[seam, 3] -= overlap  # the seam planes move outwards by `overlap`
        try:
            W = HalfspaceIntersection(shifted, inner).intersections
        except Exception:
            return V
        new = W[np.min(np.linalg.norm(W[:, None, :] - V[None, :, :], axis=2), axis=1) > 1e-9]
        # inside or on the surface (trimesh's signed distance is positive inside)
        if len(new) == 0 or (_signed(mesh, new) > -tol.SIM_SEAM_SURFACE_TOL).all():
            return W
        overlap /= 2
    return V
