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
with the seam planes moved out; it is kept only where its whole surface is inside the
part: its new vertices in the mesh, and points at most SIM_SEAM_SPACING apart on its
moved seam faces in the union of the pieces (else the overlap is halved, down to a
tenth, then the piece is left as it is). The vertices alone are not enough: a seam face
along a bar, grown into the bar's neighbour piece, has its corners in the solid and its
middle in the holes beside them (the frame's crossbar stuck 2 mm into its square holes,
onto the pins, whose clearance is 0.5 mm).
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
    solid = _Union([np.asarray(V, dtype=float) for V, _ in pieces])
    return [_grown(np.asarray(V, dtype=float), mesh, solid) for V, _ in pieces]


class _Union:
    """The union of the stored pieces (the part itself for exact pieces): a point is in
    it when it is within SIM_SEAM_SURFACE_TOL of inside one piece's hull."""

    def __init__(self, pieces: list[np.ndarray]) -> None:
        eqs = []
        for V in pieces:
            try:
                eqs.append(ConvexHull(V).equations)
            except Exception:  # a flat piece holds no volume
                continue
        self.eq = np.vstack(eqs)  # (F, 4)
        self.starts = np.cumsum([0] + [len(e) for e in eqs[:-1]])  # each piece's first row

    def contains(self, points: np.ndarray) -> np.ndarray:
        """(k,) bool for points (k, 3) [m]."""
        out = np.zeros(len(points), dtype=bool)
        for lo in range(0, len(points), 4096):  # (chunk, F) floats at a time
            P = points[lo : lo + 4096]
            worst = np.maximum.reduceat(P @ self.eq[:, :3].T + self.eq[:, 3], self.starts, axis=1)
            out[lo : lo + 4096] = (worst <= tol.SIM_SEAM_SURFACE_TOL).any(axis=1)
        return out


def _signed(mesh, points: np.ndarray) -> np.ndarray:
    import trimesh  # heavy: only when a scene is built (see _grown_pieces)

    return trimesh.proximity.signed_distance(mesh, points)


def _seam_lattice(W: np.ndarray, planes: np.ndarray) -> np.ndarray:
    """(k, 3) points [m] on the faces of W's hull (W (n, 3)) that lie on the moved seam
    planes (s, 4), at most SIM_SEAM_SPACING apart along each triangle's edges (the rest
    of the grown surface is the part's surface, extended by the overlap from a seam
    face's edge: the seam faces' points on their edges stand for it), and W."""
    hull = ConvexHull(W)
    eq = hull.equations  # (f, 4), unit normals
    cos = eq[:, :3] @ planes[:, :3].T  # (f, s)
    on = ((cos > 1.0 - 1e-9) & (np.abs(eq[:, 3:] - planes[:, 3]) < 1e-9)).any(axis=1)
    out = [W]
    for tri in W[hull.simplices[on]]:  # (3, 3)
        edge = np.linalg.norm(tri - np.roll(tri, 1, axis=0), axis=1).max()
        n = max(1, int(np.ceil(edge / tol.SIM_SEAM_SPACING)))
        ij = np.array([(i, j) for i in range(n + 1) for j in range(n + 1 - i)], dtype=float)
        out.append(np.column_stack([ij, n - ij.sum(axis=1)]) @ tri / n)
    return np.vstack(out)


def _grown(V: np.ndarray, mesh, solid: _Union) -> np.ndarray:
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
        # its new vertices inside the mesh or on it (trimesh's signed distance is positive
        # inside), and its moved seam faces inside the pieces
        inside = len(new) == 0 or (_signed(mesh, new) > -tol.SIM_SEAM_SURFACE_TOL).all()
        if inside and solid.contains(_seam_lattice(W, shifted[seam])).all():
            return W
        overlap /= 2
    return V
