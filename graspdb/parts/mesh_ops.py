"""The mesh operations of the repair (``graspdb.parts.repair``): welding, bad faces, cracks,
sheets, winding, hole filling, crossing triangles and uniting shells.

Every function takes and returns plain arrays: ``v (n, 3) float64`` vertices [m] and
``f (m, 3) int64`` faces; ``where`` names the file in error messages.
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from graspdb import tolerances as tol
from graspdb.errors import MeshError
from graspdb.geometry.surface_distance import triangle_tree

# ------------------------------------------------------------------ topology helpers


def edge_counts(f: np.ndarray) -> np.ndarray:
    e = np.sort(f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    return np.unique(e, axis=0, return_counts=True)[1]


def is_closed(f: np.ndarray) -> bool:
    """Every edge used once in each direction (closed and consistently wound)."""
    if len(f) == 0:
        return False
    d = f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    fwd = np.unique(d, axis=0)
    if len(fwd) != len(d):
        return False
    rev = np.unique(d[:, ::-1], axis=0)
    return bool(np.array_equal(fwd, rev))


def signed_volume(v: np.ndarray, f: np.ndarray) -> float:
    t = v[f]
    return float(np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6.0)


def weld(v: np.ndarray, f: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray, int]:
    """Merge vertices within r (r = 0: identical ones); each cluster becomes its
    lowest-index vertex. Unused vertices are dropped. Returns (v, f, merged count)."""
    used = np.unique(f)
    if r == 0.0:
        _, first, inv = np.unique(v[used], axis=0, return_index=True, return_inverse=True)
        rep = used[first][inv.reshape(-1)]
    else:
        pairs = cKDTree(v[used]).query_pairs(r, output_type="ndarray")
        n = len(used)
        g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
        _, label = connected_components(g, directed=False)
        lowest = np.full(label.max() + 1, n)
        np.minimum.at(lowest, label, np.arange(n))
        rep = used[lowest[label]]
    remap = np.arange(len(v))
    remap[used] = rep
    merged = len(used) - len(np.unique(rep))
    v2, f2 = compact(v, remap[f])
    return v2, f2, merged


def compact(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    used, inv = np.unique(f, return_inverse=True)
    return v[used].copy(), inv.reshape(-1, 3).astype(np.int64)


def drop_bad_faces(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, int, int]:
    area = trimesh.triangles.area(v[f])
    deg = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 2] == f[:, 0])
    deg |= area <= tol.REPAIR_WELD_TOL**2
    f = f[~deg]
    _, first = np.unique(np.sort(f, axis=1), axis=0, return_index=True)
    keep = np.sort(first)
    return f[keep], int(deg.sum()), len(f) - len(keep)


def close_cracks(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, int]:
    """Split faces whose open edge has another open-edge vertex on it (a T-junction)."""
    n_split = 0
    for _ in range(tol.REPAIR_MAX_ROUNDS * 8):
        d = f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
        key = np.sort(d, axis=1)
        _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
        open_e = np.flatnonzero(cnt[inv.reshape(-1)] == 1)
        if len(open_e) == 0:
            break
        bv = np.unique(d[open_e])
        a, b = v[d[open_e, 0]], v[d[open_e, 1]]
        ab = b - a
        L2 = np.maximum((ab * ab).sum(1), 1e-300)
        tree = cKDTree(v[bv])
        # candidates: open-edge vertices within half an edge length of the edge's midpoint
        hits = tree.query_ball_point((a + b) / 2, np.sqrt(L2) / 2 + tol.REPAIR_WELD_TOL)
        best = {}
        for e, cand in enumerate(hits):
            if not cand:
                continue
            p = v[bv[cand]]
            t = ((p - a[e]) * ab[e]).sum(1) / L2[e]
            dist = np.linalg.norm(a[e] + t[:, None] * ab[e] - p, axis=1)
            ok = (t > 1e-9) & (t < 1 - 1e-9) & (dist <= tol.REPAIR_WELD_TOL)
            ok &= (bv[cand] != d[open_e[e], 0]) & (bv[cand] != d[open_e[e], 1])
            if ok.any():
                c = np.flatnonzero(ok)
                best[open_e[e]] = int(bv[cand][c[np.argmin(t[c])]])  # nearest to a first
        if not best:
            break
        # One split per face per round (a face's other edges are seen next round).
        faces_done, new, drop = set(), [], []
        for de, p in sorted(best.items()):
            fi, k = divmod(de, 3)
            if fi in faces_done:
                continue
            faces_done.add(fi)
            a_, b_, c_ = f[fi, k], f[fi, (k + 1) % 3], f[fi, (k + 2) % 3]
            new += [(a_, p, c_), (p, b_, c_)]
            drop.append(fi)
        keep = np.ones(len(f), bool)
        keep[drop] = False
        f = np.vstack([f[keep], np.asarray(new, dtype=np.int64)])
        n_split += len(drop)
    return f, n_split


def split_sheets(f: np.ndarray) -> list[np.ndarray]:
    """Face index sets connected through edges with exactly two faces."""
    key = np.sort(f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    face = np.repeat(np.arange(len(f)), 3)
    two = np.flatnonzero(cnt[inv] == 2)
    order = two[np.argsort(inv[two], kind="stable")]
    a, b = face[order[0::2]], face[order[1::2]]
    g = coo_matrix((np.ones(len(a)), (a, b)), shape=(len(f), len(f)))
    n, label = connected_components(g, directed=False)
    return [np.flatnonzero(label == k) for k in range(n)]


def fix_winding(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, int]:
    mesh = trimesh.Trimesh(v, f.copy(), process=False, validate=False)
    if mesh.is_winding_consistent:
        return f, 0
    trimesh.repair.fix_winding(mesh)
    g = np.asarray(mesh.faces, dtype=np.int64)
    flipped = int((~(g == f).all(axis=1)).sum())
    if 2 * flipped > len(f):  # keep the majority's orientation: flip the fewest faces
        g, flipped = g[:, ::-1].copy(), len(f) - flipped
    return g, flipped


def boundary_loops(f: np.ndarray) -> list[list[int]]:
    """Boundary loops as vertex lists, in the direction of their faces' edges."""
    d = f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    key = np.sort(d, axis=1)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    open_d = d[cnt[inv.reshape(-1)] == 1]
    nxt: dict[int, list[int]] = {}
    for a, b in sorted(map(tuple, open_d.tolist())):
        nxt.setdefault(a, []).append(b)
    loops = []
    for start in sorted(nxt):
        while nxt.get(start):
            loop, cur = [start], nxt[start].pop(0)
            while cur != start and nxt.get(cur):
                loop.append(cur)
                cur = nxt[cur].pop(0)
            if cur == start and len(loop) >= 3:
                loops.append(loop)
    return loops


def fill_holes(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """Fill every boundary loop; returns (v, f, the edge count of each filled loop)."""
    loops = boundary_loops(f)
    new, sizes = [], []
    for loop in loops:
        if len(loop) > tol.REPAIR_MAX_HOLE_EDGES:
            v = np.vstack([v, v[loop].mean(axis=0)])  # a fan around the loop's centroid
            c = len(v) - 1
            new += [(loop[(i + 1) % len(loop)], loop[i], c) for i in range(len(loop))]
        else:
            new += _min_area(v[loop], loop)
        sizes.append(len(loop))
    if new:
        f = np.vstack([f, np.asarray(new, dtype=np.int64)])
    return v, f, sizes


def _min_area(p: np.ndarray, ids: list[int]) -> list[tuple[int, int, int]]:
    """Minimum-area triangulation of a closed polygon p (n, 3), by dynamic programming over
    (i, j) sub-polygons, vectorised over i and the split vertex k: O(n^3) work in n numpy
    steps. Triangles are wound against the loop, as the faces across the hole are."""
    n = len(p)
    w = np.zeros((n, n))
    split = np.zeros((n, n), dtype=np.int64)
    for g in range(2, n):
        i = np.arange(n - g)
        j = i + g
        k = i[:, None] + np.arange(1, g)[None, :]
        pi, pj = p[i][:, None], p[j][:, None]
        area = 0.5 * np.linalg.norm(np.cross(p[k] - pi, pj - pi), axis=-1)
        cost = w[i[:, None], k] + w[k, j[:, None]] + area
        best = cost.argmin(axis=1)
        w[i, j] = cost[np.arange(len(i)), best]
        split[i, j] = k[np.arange(len(i)), best]
    tris, stack = [], [(0, n - 1)]
    while stack:
        i, j = stack.pop()
        if j - i < 2:
            continue
        k = int(split[i, j])
        tris.append((ids[j], ids[k], ids[i]))
        stack += [(i, k), (k, j)]
    return tris


# ------------------------------------------------------------------ self-intersections


def crossing_faces(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Faces of a mesh whose triangles cross another triangle sharing no vertex with it."""
    tris = v[f]
    lo, hi = tris.min(1), tris.max(1)
    ids, counts = triangle_tree(tris).intersection_v(lo, hi)
    ids, counts = ids.astype(np.int64), counts.astype(np.int64)
    a = np.repeat(np.arange(len(f)), counts)
    sel = a < ids
    a, b = a[sel], ids[sel]
    shared = (f[a][:, :, None] == f[b][:, None, :]).any(axis=(1, 2))
    a, b = a[~shared], b[~shared]
    if len(a) == 0:
        return np.zeros(0, np.int64)
    hit = _edges_cross(tris[a], tris[b]) | _edges_cross(tris[b], tris[a])
    return np.unique(np.concatenate([a[hit], b[hit]]))


def _edges_cross(t1: np.ndarray, t2: np.ndarray) -> np.ndarray:
    """(k,) True where an edge of t1 (k, 3, 3) passes through the interior of t2 (k, 3, 3)
    (Moller-Trumbore, strict: touching at an edge or a vertex does not count)."""
    eps = 1e-9
    out = np.zeros(len(t1), dtype=bool)
    e1, e2 = t2[:, 1] - t2[:, 0], t2[:, 2] - t2[:, 0]
    for k in range(3):
        o, d = t1[:, k], t1[:, (k + 1) % 3] - t1[:, k]
        pv = np.cross(d, e2)
        det = np.einsum("ij,ij->i", e1, pv)
        ok = np.abs(det) > 1e-18
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        tv = o - t2[:, 0]
        u = np.einsum("ij,ij->i", tv, pv) * inv
        qv = np.cross(tv, e1)
        w = np.einsum("ij,ij->i", d, qv) * inv
        t = np.einsum("ij,ij->i", e2, qv) * inv
        out |= ok & (u > eps) & (w > eps) & (u + w < 1 - eps) & (t > eps) & (t < 1 - eps)
    return out


def remove_crossings(v: np.ndarray, f: np.ndarray, where: str):
    """Remove crossing triangles of one closed shell and fill the holes, a few rounds."""
    removed = 0
    for _ in range(tol.REPAIR_MAX_ROUNDS):
        bad = crossing_faces(v, f)
        if len(bad) == 0:
            return v, f, removed
        keep = np.ones(len(f), bool)
        keep[bad] = False
        removed += len(bad)
        v, f = compact(v, f[keep])
        v, f, _ = fill_holes(v, f)
    if len(crossing_faces(v, f)):
        raise MeshError(
            f"{where}: the mesh intersects itself and could not be repaired "
            f"({removed} crossing faces removed in {tol.REPAIR_MAX_ROUNDS} rounds)"
        )
    return v, f, removed


def meshfix_shell(v: np.ndarray, f: np.ndarray, where: str, why: str):
    """Repair one self-intersecting shell with MeshFix (Attene 2010, through pymeshfix),
    where ``remove_crossings`` gave up (``why``). Returns (v, f, operation).

    pymeshfix is GPL-3.0 (its wheels' classifier says AGPL-3.0), so it is an optional
    dependency of this BSD-3-Clause project (``pip install graspdb[meshfix]``), used only
    when installed; without it the shell is refused, naming the install.
    """
    try:
        import pymeshfix  # optional (GPL-3.0): imported only when our own repair gave up
    except ImportError:
        raise MeshError(
            f"{where}: the mesh intersects itself and could not be repaired ({why}); "
            "MeshFix can repair it: pip install pymeshfix"
        ) from None
    mv, mf = pymeshfix.clean_from_arrays(
        np.ascontiguousarray(v, dtype=np.float64), np.ascontiguousarray(f, dtype=np.int32)
    )
    mv, mf = np.asarray(mv, dtype=np.float64), np.asarray(mf, dtype=np.int64).reshape(-1, 3)
    if len(mf) == 0 or not is_closed(mf) or len(crossing_faces(mv, mf)):
        raise MeshError(
            f"{where}: the mesh intersects itself and could not be repaired ({why}; "
            "MeshFix left it open or crossing)"
        )
    if signed_volume(mv, mf) < 0:
        mf = mf[:, ::-1].copy()
    n = len(crossing_faces(v, f))
    return mv, mf, f"MeshFix removed the self-intersections ({n} crossing faces) and refilled"


# ------------------------------------------------------------------ shells


def combine_shells(shells: list[tuple[np.ndarray, np.ndarray]], where: str):
    """Orient the shells and unite them. A shell wound inside out is a cavity if it lies
    inside another shell, else inverted. Returns (v, f, operations)."""
    ops = []
    vols = [signed_volume(sv, sf) for sv, sf in shells]
    meshes = [trimesh.Trimesh(sv, sf, process=False) for sv, sf in shells]
    solids, cavities, inverted = [], [], 0
    for i, (sv, sf) in enumerate(shells):
        if vols[i] > 0:
            solids.append((sv, sf))
            continue
        flipped = sf[:, ::-1].copy()
        host = [
            j
            for j in range(len(shells))
            if j != i and vols[j] > 0 and meshes[j].contains(sv[:16]).all()
        ]
        if host:
            cavities.append((sv, flipped))
        else:
            solids.append((sv, flipped))
            inverted += 1
    if inverted:
        ops.append(
            "inverted inward-facing normals"
            if len(shells) == 1
            else f"inverted {inverted} inward-facing shells"
        )
    if len(solids) == 1 and not cavities:
        return solids[0][0], solids[0][1], ops
    if not solids:
        raise MeshError(f"{where}: the mesh is degenerate (only cavities, no solid)")
    # optional-heavy: manifold3d only when a mesh's solids must be merged
    import manifold3d as m3

    def manifold(sv, sf):
        m = m3.Manifold(m3.Mesh64(np.ascontiguousarray(sv), np.ascontiguousarray(sf, np.uint64)))
        if m.status() != m3.Error.NoError:
            raise MeshError(f"{where}: a shell is not a manifold after repair ({m.status().name})")
        return m

    total = m3.Manifold.batch_boolean([manifold(*s) for s in solids], m3.OpType.Add)
    for c in cavities:
        total = total - manifold(*c)
    out = total.to_mesh64()
    v = np.asarray(out.vert_properties, dtype=np.float64)[:, :3].copy()
    f = np.asarray(out.tri_verts, dtype=np.int64).copy()
    separate = sum(signed_volume(*s) for s in solids) + sum(signed_volume(*c) for c in cavities)
    overlap = separate - total.volume()
    what = f"united {len(solids)} shells with manifold3d"
    if cavities:
        what += f" and kept {len(cavities)} cavities"
    if overlap > tol.MESH_MIN_VOLUME:
        what += f" (overlap {overlap * 1e6:.3g} cm^3)"
    ops.append(what)
    return v, f, ops
