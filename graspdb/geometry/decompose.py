"""A part's collision geometry: convex pieces, and how far they depart from the mesh.

Tight fits need pieces that follow the mesh to well below the clearance: coacd's hulls
bulge past concave regions by a millimetre or more (a bore of 1 mm clearance looked
"interpenetrating by 1.46 mm"). So, for a polyhedral part, the pieces are *exact*: the
solid is split recursively by planes through its reflex edges (an edge where the solid
turns inwards) until every piece is convex, with manifold3d's exact plane split. A cut
along a plane through a reflex edge removes that edge and creates no new reflex edge, so
the recursion ends; among the candidate planes of an edge (its two faces' planes and the
bisector of its dihedral angle) the one that contains the most other reflex edges is
chosen (a blind bore's bottom plane removes its whole rim at once; a bore's bisectors are
its radial planes), ties broken by the order of the edges, so the result is
deterministic. Pieces are their own convex hulls.

A curved CAD part (a bore or a fillet tessellated in 240 facets) has thousands of reflex
edges, each turning by a degree or two: the split stops at a piece whose hull departs
from it by at most DECOMPOSE_NEAR_CONVEX (sampled; ``_near_convex``), which is then taken
as its hull, and prefers, among equally good planes, the one that halves the reflex
lines (a bore is cut into wedges by bisection, not chipped facet by facet). A mesh that
would need more than DECOMPOSE_MAX_PIECES pieces (a scan) falls back to coacd, with the
concavity threshold lowered until the measured excess meets the target or the budget
is spent.

Both ways, :func:`graspdb.geometry.piece_error.piece_error` measures the departure in both
directions: the *excess* (how far the pieces stick out of the mesh: false collisions,
refused tight fits) and the *deficit* (how far the mesh sticks out of the pieces: missed
collisions).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from graspdb import tolerances as tol
from graspdb.errors import BuildError
from graspdb.geometry.piece_error import piece_error
from graspdb.geometry.surface_distance import all_within, grid_samples
from graspdb.transforms import Piece


@dataclass(frozen=True)
class Decomposition:
    """Convex pieces and their fidelity.

    pieces : [(vertices (k, 3) float64, faces (l, 3) int64)] in the part frame [m]
    method : 'hull' (the part is convex), 'exact' (split at its reflex edges) or
        'coacd t=<threshold>'
    excess, deficit : [m] largest distance of the pieces outside the mesh, and of the
        mesh outside the pieces (sampled; see :func:`piece_error`)
    """

    pieces: list[Piece]
    method: str
    excess: float
    deficit: float

    def to_dict(self) -> dict:
        return dict(method=self.method, excess=self.excess, deficit=self.deficit)


# ---------------------------------------------------------------------- exact pieces


def _manifold(mesh: trimesh.Trimesh):
    # optional-heavy: manifold3d only for the exact pieces of a polyhedral part
    import manifold3d as m3d

    return m3d.Manifold(
        m3d.Mesh64(
            vert_properties=np.array(mesh.vertices, dtype=np.float64, order="C", subok=False),
            tri_verts=np.array(mesh.faces, dtype=np.uint64, order="C", subok=False),
        )
    )


def _trimesh(man) -> trimesh.Trimesh:
    # manifold3d's output shares its vertices (it is manifold by construction): no merging
    out = man.to_mesh64()
    v = np.asarray(out.vert_properties, dtype=np.float64)[:, :3]
    return trimesh.Trimesh(v, np.asarray(out.tri_verts, dtype=np.int64), process=False)


def reflex_edges(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray]:
    """Edges (e, 2) where the solid turns inwards by more than REFLEX_ANGLE, and their two
    faces (e, 2)."""
    bad = (~mesh.face_adjacency_convex) & (mesh.face_adjacency_angles > tol.REFLEX_ANGLE)
    # A sliver triangle (a boolean's T-junction) has no meaningful normal: its edges are
    # not reflex edges of the solid (its neighbours' are, and are found through them).
    # Its height is over its own longest edge: a fine tessellation's small faces are not
    # slivers because the mesh has a long edge elsewhere.
    fa = mesh.face_adjacency
    e = mesh.face_adjacency_edges
    length = np.linalg.norm(mesh.vertices[e[:, 0]] - mesh.vertices[e[:, 1]], axis=1)
    tri = mesh.triangles
    longest = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1)
    height = 2 * mesh.area_faces / np.maximum(longest, 1e-12)
    thin = (height[fa[:, 0]] < tol.DECOMPOSE_SLIVER) | (height[fa[:, 1]] < tol.DECOMPOSE_SLIVER)
    bad &= ~thin & (length > tol.DECOMPOSE_SLIVER)
    return e[bad], fa[bad]


def _candidates(mesh: trimesh.Trimesh, e: np.ndarray, f: np.ndarray, turned: bool = False):
    """Candidate cutting planes of the reflex edges e (e, 2) with faces f (e, 2): unit
    normals (c, 3), offsets (c,), and whether each is a face's plane (c,), deduplicated
    (first occurrence kept, in edge order). turned: only the bisectors turned by
    +-DECOMPOSE_TURN (the fallback when no other plane may cut)."""
    V, N = mesh.vertices, mesh.face_normals
    p0, p1 = V[e[:, 0]], V[e[:, 1]]
    u = p1 - p0
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    bis = np.cross(u, N[f[:, 0]] + N[f[:, 1]])
    nb = np.linalg.norm(bis, axis=1)
    bis = np.where(nb[:, None] > 1e-9, bis / np.maximum(nb, 1e-12)[:, None], N[f[:, 0]])
    c, s_ = math.cos(tol.DECOMPOSE_TURN), math.sin(tol.DECOMPOSE_TURN)
    side = np.cross(u, bis)  # both bis and side are perpendicular to the edge
    if turned:
        cands = [c * bis + s_ * side, c * bis - s_ * side, np.full_like(bis, np.nan)]
    else:
        cands = [bis, np.full_like(bis, np.nan), np.full_like(bis, np.nan)]
    # The axis planes that hold the edge: a ring of a surface of revolution about an axis
    # (a fillet, a groove) lies in one, and one cut there removes the whole ring.
    for a in np.eye(3):
        cands.append(np.where((np.abs(u @ a) < 1e-9)[:, None], a, np.nan))
    cands += [N[f[:, 0]], N[f[:, 1]]]
    k_c = len(cands)
    normals = np.stack(cands, axis=1).reshape(-1, 3)
    face = np.tile(np.arange(k_c) >= k_c - 2, len(e))
    aligned = np.isclose(np.abs(normals).max(axis=1), 1.0, rtol=0, atol=1e-12)
    # only an axis-aligned face plane may cut (see _best_plane)
    keep = np.isfinite(normals).all(axis=1) & (~face | aligned)
    normals, face = normals[keep], face[keep]
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    offsets = np.einsum("ij,ij->i", normals, np.repeat(p0, k_c, axis=0)[keep])
    # one plane, however many edges propose it: canonical sign, then rounded
    sgn = np.sign(normals[np.arange(len(normals)), np.argmax(np.abs(normals) > 1e-9, axis=1)])
    key = np.round(np.hstack([normals * sgn[:, None] * 1e9, offsets[:, None] * sgn[:, None] * 1e8]))
    key = np.hstack([key, face[:, None]])
    _, first = np.unique(key, axis=0, return_index=True)
    first = np.sort(first)
    return normals[first], offsets[first], face[first]


def _best_plane(mesh: trimesh.Trimesh) -> tuple[np.ndarray, float] | None:
    """The cutting plane (n, d) with n . x = d for a non-convex piece, or None.

    Candidates per reflex edge (``_candidates``): its dihedral angle's bisector, the
    bisector turned by +-DECOMPOSE_TURN about the edge, the axis planes that hold it and
    its two faces' planes. Score: the distinct reflex *lines* a plane contains (a
    boolean's T-junctions split one edge into collinear segments), and a face's plane
    only when axis-aligned and holding three lines or more (a bore's flat bottom: its
    whole rim; on a curved surface a face plane is a tangent plane and chips off
    slivers). A plane that passes through a vertex off those lines is not used
    (manifold3d's split through such coincidences was measured to add volume). Among
    the best, the one that leaves the most reflex lines on its smaller side wins (it
    halves a bore's ring of radial planes, rather than chipping off one facet), then
    the first in edge order: deterministic.
    """
    e, f = reflex_edges(mesh)
    if not len(e):
        return None
    V = mesh.vertices
    p0, p1 = V[e[:, 0]], V[e[:, 1]]
    u = (p1 - p0) / np.linalg.norm(p1 - p0, axis=1, keepdims=True)
    line = _line_ids(p0, u)
    # one representative edge per line, for scoring: lines (l,), their end points
    _, rep = np.unique(line, return_index=True)
    a, b, mid = p0[rep], p1[rep], (p0[rep] + p1[rep]) / 2
    for turned in (False, True):
        plane = _first_valid(mesh, e, line, (a, b, mid), _candidates(mesh, e, f, turned))
        if plane is not None:
            return plane
    # only degenerate planes left: the plain bisector of the first edge that splits
    n, d = _candidates(mesh, e[:1], f[:1])[:2]
    dist = V @ n[0] - d[0]
    eps = tol.DECOMPOSE_PLANE_TOL
    if (dist > eps).any() and (dist < -eps).any():
        return n[0], float(d[0])
    return None


def _line_scores_exact(a, b, mid, n_, d_) -> tuple[np.ndarray, np.ndarray]:
    """Per candidate (columns of n_ (3, k), d_ (k,)): the lines (l, 3 ends a, b) on its
    plane, and the fewer of the other lines' midpoints on either side: (k,) int each."""
    eps = tol.DECOMPOSE_PLANE_TOL
    on = (np.abs(a @ n_ - d_) < eps) & (np.abs(b @ n_ - d_) < eps)
    side = mid @ n_ - d_
    return on.sum(axis=0), np.minimum(
        ((side > eps) & ~on).sum(axis=0), ((side < -eps) & ~on).sum(axis=0)
    )


def _line_scores(a, b, mid, normals, offsets) -> tuple[np.ndarray, np.ndarray]:
    """``_line_scores_exact`` of every candidate (normals (k, 3), offsets (k,)), by chunks
    of 512, with the same answers: only the midpoints' products are computed for all
    (lines x candidates). A line on a plane has its midpoint within eps (+ rounding, far
    below ``slack``) of it, so the end points are tested only where the midpoint is that
    close (a few per plane). Their products are taken one by one (rounding may differ
    from the matrix product's by far less than ``slack``): a chunk with one within
    ``slack`` of eps is computed as before, whole."""
    eps = tol.DECOMPOSE_PLANE_TOL
    scale = np.abs(np.vstack([a, b])).max(initial=0.0) * 3 + np.abs(offsets).max(initial=0.0)
    slack = 1e-12 + 64 * np.finfo(np.float64).eps * scale
    score = np.zeros(len(normals), dtype=np.int64)
    smaller = np.zeros(len(normals), dtype=np.int64)
    for s in range(0, len(normals), 512):  # chunks: lines x candidates stays small
        n_, d_ = normals[s : s + 512].T, offsets[s : s + 512]
        side = mid @ n_ - d_
        r, c = np.nonzero(np.abs(side) < eps + slack)
        pa = np.einsum("ij,ij->i", a[r], n_.T[c]) - d_[c]
        pb = np.einsum("ij,ij->i", b[r], n_.T[c]) - d_[c]
        if (np.abs(np.abs(pa) - eps) <= slack).any() or (np.abs(np.abs(pb) - eps) <= slack).any():
            score[s : s + 512], smaller[s : s + 512] = _line_scores_exact(a, b, mid, n_, d_)
            continue
        on = (np.abs(pa) < eps) & (np.abs(pb) < eps)
        r, c = r[on], c[on]
        k = n_.shape[1]
        score[s : s + 512] = np.bincount(c, minlength=k)
        sv = side[r, c]
        pos = (side > eps).sum(axis=0) - np.bincount(c[sv > eps], minlength=k)
        neg = (side < -eps).sum(axis=0) - np.bincount(c[sv < -eps], minlength=k)
        smaller[s : s + 512] = np.minimum(pos, neg)
    return score, smaller


def _first_valid(mesh, e, line, lines, cands) -> tuple[np.ndarray, float] | None:
    """The best of the candidate planes ``cands`` (normals, offsets, face) that may cut
    (ranked as ``_best_plane`` says), or None. e : the reflex edges, line : their line
    ids, lines : the lines' (l, 3) end points and midpoints."""
    V = mesh.vertices
    a, b, mid = lines
    normals, offsets, face = cands
    eps = tol.DECOMPOSE_PLANE_TOL
    score, smaller = _line_scores(a, b, mid, normals, offsets)
    score = np.where(face & (score < 3), 0, score)
    order = np.lexsort((np.arange(len(score)), -smaller, -score))
    order = order[score[order] > 0]
    ends_of = {}
    for s in range(0, len(order), 64):  # the best first, until one may cut
        k = order[s : s + 64]
        d = V @ normals[k].T - offsets[k]
        d = np.where(face[k], d - tol.DECOMPOSE_OFFSET, d)  # a face plane is moved off it
        ok = (d > eps).any(axis=0) & (d < -eps).any(axis=0)
        for j in np.flatnonzero(ok):
            kk = int(k[j])
            if not face[kk]:
                near = np.flatnonzero(np.abs(d[:, j]) < eps)
                if len(near):
                    on = (np.abs(a @ normals[kk] - offsets[kk]) < eps) & (
                        np.abs(b @ normals[kk] - offsets[kk]) < eps
                    )
                    ids = np.flatnonzero(on)
                    key = tuple(ids)
                    if key not in ends_of:
                        ends_of[key] = np.unique(e[np.isin(line, ids)].ravel())
                    if not np.isin(near, ends_of[key]).all():
                        continue
            if face[kk]:
                # A face's plane is moved DECOMPOSE_OFFSET off that face, along its
                # outward normal: manifold3d's split exactly through a coplanar face leaves
                # a zero-thickness skin (measured on a blind bore's floor). The piece under
                # it keeps a ring that thin and is taken as its hull (see _near_convex).
                return normals[kk], float(offsets[kk]) + tol.DECOMPOSE_OFFSET
            return normals[kk], float(offsets[kk])
    return None


def _near_convex(piece: trimesh.Trimesh) -> bool:
    """True when the piece's hull departs from it by no more than DECOMPOSE_NEAR_CONVEX: no
    vertex of the piece lies deeper inside the hull, and no sample of the hull's faces
    (``_hull_samples``), nor the centroid of a hole in one of its flat faces lying on
    the hull (``_hole_witnesses``: a bore far smaller than the samples' grid), lies
    farther from the piece (a slab across a hole has shallow vertices but a hull that
    covers the hole), and the hull is no more than its area times that larger. A
    finely tessellated curve has reflex edges whose hull departs from it by
    micrometres: it is taken as its hull. This decides the split only; the pieces'
    error is measured afterwards (``piece_error``) and stored."""
    hull = piece.convex_hull
    if hull.volume - abs(piece.volume) <= 1e-15:  # convex (to rounding)
        return True
    near = tol.DECOMPOSE_NEAR_CONVEX
    # Within ``near`` of its hull, the piece leaves out of it at most the hull's band that
    # deep, whose volume is at most the hull's area times ``near``.
    if hull.volume - abs(piece.volume) > hull.area * near:
        return False
    n_, d_ = hull.face_normals, np.einsum("ij,ij->i", hull.face_normals, hull.triangles[:, 0])
    deep = _maybe_deep(piece, hull, n_, d_, near)
    for s in range(0, len(deep), 4096):
        gap = d_[None, :] - deep[s : s + 4096] @ n_.T  # (k, faces) >= 0 inside
        if gap.min(axis=1).max() > near:
            return False
    # a hull face that is one of the piece's own faces is at distance 0 from it: only the
    # others' samples are measured (the same answer, without the queries)
    own = _own_faces(hull, piece)
    samples = np.vstack([_hull_samples(hull, ~own), _hole_witnesses(piece, n_, d_)])
    return all_within(piece.triangles, samples, near)


def _hole_witnesses(piece: trimesh.Trimesh, n_: np.ndarray, d_: np.ndarray) -> np.ndarray:
    """Points (w, 3) on the hull (faces' unit normals n_ (h, 3), offsets d_ (h,)) over the
    holes of the piece's flat faces: the centroid of each boundary loop of each facet (a
    set of coplanar adjacent faces) that lies on a hull plane. A bore through a plate's
    face leaves a loop whose centroid is its axis, as far from the piece as its radius,
    however small the bore is next to the hull samples' grid. (Each is measured like a
    sample: a loop whose centroid is on the piece costs nothing.)"""
    if not len(piece.facets):
        return np.zeros((0, 3))
    V = np.asarray(piece.vertices, dtype=np.float64)
    out = []
    for edges in piece.facets_boundary:
        if len(edges) < 6:  # a facet with a hole has two loops of three edges at least
            continue
        ids, inv = np.unique(edges, return_inverse=True)
        inv = inv.reshape(-1, 2)
        g = coo_matrix((np.ones(len(inv)), (inv[:, 0], inv[:, 1])), shape=(len(ids),) * 2)
        k, label = connected_components(g, directed=False)
        if k < 2:
            continue
        count = np.bincount(label, minlength=k)[:, None]
        out.append(np.stack([np.bincount(label, V[ids, j], k) for j in range(3)], 1) / count)
    if not out:
        return np.zeros((0, 3))
    w = np.vstack(out)
    on = (d_[None, :] - w @ n_.T).min(axis=1) <= tol.DECOMPOSE_PLANE_TOL  # on the hull
    return w[on]


def _maybe_deep(piece, hull, n_, d_, near: float) -> np.ndarray:
    """The piece's vertices (k, 3) that may lie deeper than ``near`` inside its hull
    (faces' unit normals n_ (h, 3), offsets d_ (h,)): not the hull's own vertices (on a
    hull plane), nor those within ``near`` of the plane of one of the hull faces nearest
    them (their centroids'). A vertex is deeper only when every plane is farther."""
    v = np.asarray(piece.vertices, dtype=np.float64)
    on = _rows_in(v, np.asarray(hull.vertices, dtype=np.float64))
    v = v[~on]
    if not len(v):
        return v
    k = min(_NEAR_FACES, len(n_))
    nn = cKDTree(hull.triangles_center).query(v, k=k)[1].reshape(len(v), k)
    gap = d_[nn] - np.einsum("vj,vkj->vk", v, n_[nn])
    return v[~(gap <= near).any(axis=1)]


_NEAR_FACES = 8  # hull faces (nearest centroids) tried per vertex before all of them


def _rows_in(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(len(a),) True for the rows of a (n, 3) equal, bit for bit, to a row of b (m, 3)."""
    pts = np.vstack([a, b])
    _, ids = np.unique(pts, axis=0, return_inverse=True)
    ids = ids.ravel()
    return np.isin(ids[: len(a)], ids[len(a) :])


def _own_faces(hull: trimesh.Trimesh, piece: trimesh.Trimesh) -> np.ndarray:
    """(h,) True for the hull's faces that are faces of the piece (the same three corner
    points, bit for bit, in any order)."""
    pts = np.vstack([hull.vertices, piece.vertices])
    _, ids = np.unique(pts, axis=0, return_inverse=True)
    ids = ids.ravel().astype(np.int64)
    n = int(ids.max()) + 1

    def keys(faces, offset):
        f = np.sort(ids[np.asarray(faces, np.int64) + offset], axis=1)
        return (f[:, 0] * n + f[:, 1]) * n + f[:, 2]

    return np.isin(keys(hull.faces, 0), keys(piece.faces, len(hull.vertices)))


def _hull_samples(hull: trimesh.Trimesh, which: np.ndarray | None = None) -> np.ndarray:
    """Points (p, 3) on a hull's faces: a barycentric grid
    (``surface_distance.grid_samples``) of about DECOMPOSE_HULL_SAMPLES points over its
    area, and every face's centroid; only on the faces ``which`` (h,) bool when given (the
    grid's step is the whole hull's). Deterministic."""
    tris = hull.triangles
    step = max(tol.DECOMPOSE_NEAR_CONVEX, math.sqrt(2 * hull.area / tol.DECOMPOSE_HULL_SAMPLES))
    # (a face no longer than the step has only its corners on the grid: the piece's own
    # vertices, at distance 0, so only its centroid is kept)
    large = np.linalg.norm(tris - np.roll(tris, 1, axis=1), axis=2).max(axis=1) > step
    if which is not None:
        tris, large = tris[which], large[which]
    return np.vstack([grid_samples(tris[large], step)[0], tris.mean(axis=1)])


def _line_ids(p0: np.ndarray, u: np.ndarray) -> np.ndarray:
    """(e,) an id per edge, equal for collinear edges (same unit direction up to sign, and
    the same foot point of the line on the origin's perpendicular plane)."""
    s = np.where((u[:, 0] < -1e-9) | ((abs(u[:, 0]) <= 1e-9) & (u[:, 1] < 0)), -1.0, 1.0)
    d = u * s[:, None]
    d = np.where((abs(d[:, :1]) <= 1e-9) & (abs(d[:, 1:2]) <= 1e-9), np.abs(d), d)
    foot = p0 - np.einsum("ij,ij->i", p0, d)[:, None] * d
    key = np.round(np.hstack([d * 1e4, foot * 1e6]), 0)
    return np.unique(key, axis=0, return_inverse=True)[1].ravel()


def exact_pieces(mesh: trimesh.Trimesh) -> list | None:
    """Convex pieces of a watertight mesh, split at its reflex edges until each piece is
    convex or within DECOMPOSE_NEAR_CONVEX of its hull; None when it has more than
    DECOMPOSE_MAX_REFLEX reflex edges or would need more than DECOMPOSE_MAX_PIECES
    pieces. The work is bounded by the piece count, not by a clock, so the pieces do not
    depend on the machine's load."""
    if len(reflex_edges(mesh)[0]) > tol.DECOMPOSE_MAX_REFLEX:
        return None
    todo, done = [mesh], []
    while todo:
        if len(done) + len(todo) > tol.DECOMPOSE_MAX_PIECES:
            return None
        m = todo.pop()
        plane = None if _near_convex(m) else _best_plane(m)
        if plane is None:
            done.append(m)
            continue
        n, d = plane
        solid = _manifold(m)
        halves = solid.split_by_plane(tuple(float(x) for x in n), d)
        comps = [c for half in halves for c in half.decompose()]
        whole = solid.volume()
        ok = all(c.status().name == "NoError" for c in comps)
        if not ok or abs(sum(c.volume() for c in comps) - whole) > 1e-9 * whole:
            # manifold3d's split was measured to lose volume in some degenerate spots
            # (a plane through a small piece's edges): that piece stays whole, as its
            # hull; piece_error then measures what that costs
            done.append(m)
            continue
        todo.extend(_trimesh(c) for c in comps if c.volume() > tol.DECOMPOSE_MIN_VOLUME)
    return done


# ---------------------------------------------------------------------- the part's pieces


def _hull_piece(m: trimesh.Trimesh) -> Piece:
    h = m.convex_hull
    return np.ascontiguousarray(h.vertices, np.float64), np.ascontiguousarray(h.faces, np.int64)


def _order(pieces: list[Piece]) -> list[Piece]:
    """A stable order independent of the splitting's or coacd's traversal."""
    return sorted(pieces, key=lambda p: tuple(np.round(p[0].mean(axis=0), 9)))


def decompose(
    mesh: trimesh.Trimesh, seed: int = 0, threshold: float = tol.COACD_THRESHOLD
) -> Decomposition:
    """The part's convex pieces and their measured error (algorithm: module docstring).

    mesh : the part (watertight, outward-wound) in its frame [m]
    seed : coacd's seed (the fallback); threshold : coacd's first concavity threshold
    """
    if mesh.is_convex:
        pieces = [_hull_piece(mesh)]
        return Decomposition(pieces, "hull", 0.0, 0.0)
    exact = exact_pieces(mesh)
    if exact is not None:
        pieces = _order([_hull_piece(m) for m in exact])
        return Decomposition(pieces, "exact", *piece_error(mesh, pieces, seed))
    return _coacd(mesh, seed, threshold)


def _coacd(mesh: trimesh.Trimesh, seed: int, threshold: float) -> Decomposition:
    # heavy: coacd (its native library) only when a part needs an approximate split
    import coacd

    coacd.set_log_level("error")
    best = None
    th = threshold
    t_end = time.perf_counter() + tol.DECOMPOSE_SECONDS
    while True:
        res = coacd.run_coacd(
            coacd.Mesh(mesh.vertices, mesh.faces),
            threshold=th,
            max_convex_hull=tol.COACD_MAX_PIECES,
            seed=seed,
        )
        pieces = _order([_hull_piece(trimesh.Trimesh(v, f)) for v, f in res])
        err = piece_error(mesh, pieces, seed)
        if best is None or err[0] < best.excess:
            best = Decomposition(pieces, f"coacd t={th:g}", *err)
        if best.excess <= tol.PIECE_EXCESS_TARGET or th <= tol.COACD_MIN_THRESHOLD:
            return best
        if time.perf_counter() > t_end:
            return best
        th = max(th / 2, tol.COACD_MIN_THRESHOLD)


def check_pieces(pieces: list[Piece]) -> None:
    """BuildError unless every piece is a finite (k >= 4, 3) point set with (l, 3) faces."""
    for i, (v, f) in enumerate(pieces):
        if v.ndim != 2 or v.shape[1] != 3 or len(v) < 4 or not np.isfinite(v).all():
            raise BuildError(f"convex piece {i} is degenerate")
        if f.ndim != 2 or f.shape[1] != 3:
            raise BuildError(f"convex piece {i} has malformed faces")
