"""Mesh repair: make a real-world mesh a closed, consistently wound solid, and say what changed.

What meshes from CAD exports, scans and asset packs have, and what is done:

- vertices closer than ``REPAIR_WELD_TOL`` (1 um) are welded (float32 STL rounding);
- degenerate faces (a repeated vertex or zero area) and duplicate faces are removed;
- cracks (T-junctions: a vertex on the open edge of a neighbour) are closed by
  splitting the neighbour's face there;
- edges with more than two faces split the mesh into sheets (an internal wall
  or two bodies touching along an edge become separate sheets);
- each sheet's winding is made consistent and its holes are filled with the
  minimum-area triangulation of each boundary loop (Liepa 2003, without the
  dihedral term); a sheet that then encloses no volume (a stray face, an
  internal wall) is dropped;
- a shell whose triangles cross each other has the crossing triangles removed
  and the holes filled again (MeshFix's approach, at most a few rounds); where that
  gives up, MeshFix itself (pymeshfix, an optional GPL dependency) repairs the shell;
- a shell wound inside out is inverted, unless it lies inside another shell,
  where the file meant a cavity; several shells are united with manifold3d
  (exact booleans), which resolves the intersections between overlapping bodies.

The repair then measures itself (``RepairReport``): the largest distance from the
repaired surface to the input surface and back (a two-sided Hausdorff distance,
sampled; see :func:`measure`), and the volume change. Input surface that ends up
strictly inside the repaired solid (the internal walls of overlapping bodies)
bounds no material and is left out of the input-to-repaired direction.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass

import numpy as np
import trimesh

from graspdb import tolerances as tol
from graspdb.errors import MeshError
from graspdb.geometry.surface_distance import Surface, grid_samples, sample_count
from graspdb.geometry.surface_distance import inside as inside_solid
from graspdb.parts.mesh_ops import (
    close_cracks,
    combine_shells,
    compact,
    drop_bad_faces,
    edge_counts,
    fill_holes,
    fix_winding,
    is_closed,
    meshfix_shell,
    remove_crossings,
    signed_volume,
    split_sheets,
    weld,
)


@dataclass(frozen=True)
class RepairReport:
    """What the repair did to one mesh. Distances in metres, volumes in m^3.

    hausdorff = max(added, removed): ``added`` is the largest distance from the
    repaired surface to the input's (new surface: filled holes), ``removed`` the
    largest distance from the input surface (not inside the repaired solid) to the
    repaired one (surface moved or dropped). Both are sampled with ``step``: the
    true values lie in [reported, reported + step].
    """

    operations: tuple[str, ...] = ()
    open_edges: int = 0  # before: edges with one face (after merging coincident vertices)
    nonmanifold_edges: int = 0  # before: edges with three or more faces
    hausdorff: float = 0.0
    added: float = 0.0
    removed: float = 0.0
    step: float = 0.0
    volume_before: float = 0.0  # signed volume of the input faces about the part origin
    volume_after: float = 0.0

    @property
    def changed(self) -> bool:
        return bool(self.operations)

    @property
    def volume_change(self) -> float:
        """(after - before) / |after|; for an open input, 'before' depends on the origin."""
        return (self.volume_after - self.volume_before) / max(abs(self.volume_after), 1e-300)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["operations"] = list(self.operations)
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> RepairReport:
        d = json.loads(text)
        d["operations"] = tuple(d.get("operations", ()))
        return cls(**{k: v for k, v in d.items() if k in cls.__dataclass_fields__})

    def summary(self) -> str:
        """One line: the operations, then the measured change."""
        if not self.changed:
            return "none"
        return (
            f"{'; '.join(self.operations)} (Hausdorff {self.hausdorff * 1e3:.3f} mm, "
            f"volume {self.volume_change * 100:+.2f} %)"
        )


def default_bound(vertices: np.ndarray) -> float:
    """The largest Hausdorff distance [m] accepted without --max-repair: a fraction of the
    bounding-box diagonal."""
    diag = float(np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0)))
    return tol.REPAIR_MAX_DISTANCE_REL * diag


def repair_mesh(
    vertices: np.ndarray,
    faces: np.ndarray,
    where: str = "mesh",
    *,
    max_distance: float | None = None,
    soup: bool = False,
) -> tuple[np.ndarray, np.ndarray, RepairReport, float]:
    """Repair a triangle mesh and measure the change.

    vertices : (n, 3) float64 [m];  faces : (m, 3) int
    max_distance : [m] refuse (MeshError) a repair whose Hausdorff distance is larger;
        None: ``default_bound``. soup : the format stores every triangle's corners
        separately (STL), so merging coincident vertices is not reported as a repair.
    Returns (vertices (n', 3) float64, faces (m', 3) int64, report, seconds).

    Long on purpose: it is the repair's recipe, one step after another in the order the
    module doc lists them, each recording what it did; the steps are in ``mesh_ops``.
    """
    t0 = time.perf_counter()
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    ops: list[str] = []

    v, f, n_exact = weld(vertices, faces, 0.0)
    if n_exact and not soup:
        ops.append(f"merged {n_exact} duplicate vertices")
    input_tris = v[f]
    volume_before = signed_volume(v, f)
    # Open edges as a viewer counts them: zero-area slivers that only bridge a crack do
    # not close it.
    counts = edge_counts(f[trimesh.triangles.area(input_tris) > tol.REPAIR_WELD_TOL**2])
    open_before, nonman_before = int((counts == 1).sum()), int((counts > 2).sum())

    v, f, n_weld = weld(v, f, tol.REPAIR_WELD_TOL)
    if n_weld:
        ops.append(f"welded {n_weld} vertices closer than {tol.REPAIR_WELD_TOL * 1e6:g} um")
    f, n_deg, n_dup = drop_bad_faces(v, f)
    if n_deg:
        ops.append(f"removed {n_deg} degenerate faces")
    if n_dup:
        ops.append(f"removed {n_dup} duplicate faces")
    if len(f) == 0:
        raise MeshError(f"{where}: the mesh is degenerate (no triangle has a non-zero area)")
    f, n_split = close_cracks(v, f)
    if n_split:
        ops.append(f"closed cracks (T-junctions) by splitting {n_split} faces")

    sheets = split_sheets(f)
    if len(sheets) > 1 and nonman_before:
        ops.append(f"split {nonman_before} non-manifold edges into {len(sheets)} sheets")
    shells, flipped, filled, dropped = [], 0, [], 0
    for sheet in sheets:
        sv, sf = compact(v, f[sheet])
        sf, k = fix_winding(sv, sf)
        flipped += k
        sv, sf, loops = fill_holes(sv, sf)
        filled += loops
        if abs(signed_volume(sv, sf)) <= tol.MESH_MIN_VOLUME:
            dropped += 1
            continue
        try:
            cv, cf, removed = remove_crossings(sv, sf, where)
            why = "" if is_closed(cf) else "removing the crossing faces left it open"
        except MeshError as exc:
            why = str(exc).split("repaired (", 1)[-1].rstrip(")")
        if why:  # ours gave up: MeshFix, if installed (mesh_ops.meshfix_shell)
            sv, sf, what = meshfix_shell(sv, sf, where, why)
            ops.append(what)
        else:
            sv, sf = cv, cf
            if removed:
                ops.append(f"removed {removed} self-intersecting faces and filled the gap")
        shells.append((sv, sf))
    if flipped:
        ops.append(f"made the winding consistent ({flipped} faces flipped)")
    if filled:
        ops.append(f"filled {len(filled)} holes ({sum(filled)} open edges)")
    if dropped:
        ops.append(f"dropped {dropped} sheets that enclose no volume")
    if not shells:
        raise MeshError(f"{where}: the mesh is degenerate (it encloses no volume)")

    v, f, orient_ops = combine_shells(shells, where)
    ops.extend(orient_ops)
    if not is_closed(f):
        raise MeshError(
            f"{where}: the mesh is not watertight and could not be repaired "
            f"({int((edge_counts(f) != 2).sum())} open or non-manifold edges left)"
        )
    report = measure(input_tris, v, f, ops, open_before, nonman_before, volume_before)
    bound = default_bound(v) if max_distance is None else max_distance
    if report.hausdorff > bound:
        raise MeshError(
            f"{where}: the repair moves the surface by up to {report.hausdorff * 1e3:.3g} mm "
            f"(Hausdorff; bound {bound * 1e3:.3g} mm) after: {'; '.join(ops)}; "
            f"accept it with --max-repair {_ceil_mm(report.hausdorff + report.step)}"
        )
    return v, f, report, time.perf_counter() - t0


def _ceil_mm(d: float) -> str:
    mm = d * 1e3
    digits = max(0, 1 - int(np.floor(np.log10(max(mm, 1e-9)))))
    q = 10.0**-digits
    return f"{np.ceil(mm / q - 1e-9) * q:.{digits}f}"


# ------------------------------------------------------------------ measuring


def measure(
    input_tris: np.ndarray,
    vertices: np.ndarray,
    faces: np.ndarray,
    ops: list[str] | tuple[str, ...] = (),
    open_edges: int = 0,
    nonmanifold_edges: int = 0,
    volume_before: float | None = None,
) -> RepairReport:
    """Two-sided Hausdorff distance between the input triangles (k, 3, 3) and a closed mesh.

    A triangle whose corners all lie within ``REPAIR_WELD_TOL`` of one triangle of the
    other surface lies within it everywhere (convexity): it is not sampled. The others
    are sampled on barycentric grids with spacing ``step`` =
    ``REPAIR_SAMPLE_STEP_REL`` x the bounding-box diagonal (coarsened so that at most
    ``REPAIR_MAX_SAMPLES`` points are used on each side); distance to a surface is
    1-Lipschitz, so the true distance is at most the sampled one plus ``step``.
    Input samples strictly inside the repaired solid are internal and not counted, nor
    are zero-area input faces.

    Long on purpose: the two directions share the exact-triangle test, the step
    coarsening and the batching; split, each half would repeat them.
    """
    eps = tol.REPAIR_WELD_TOL
    tris = vertices[faces]
    volume_after = signed_volume(vertices, faces)
    if volume_before is None:
        volume_before = float(
            np.einsum(
                "ij,ij->i", input_tris[:, 0], np.cross(input_tris[:, 1], input_tris[:, 2])
            ).sum()
            / 6.0
        )
    if not ops:
        return RepairReport(
            (),
            open_edges,
            nonmanifold_edges,
            volume_before=volume_before,
            volume_after=volume_after,
        )
    diag = float(np.linalg.norm(vertices.max(0) - vertices.min(0)))
    # Degenerate input faces have no area and bound nothing: not part of the surface.
    input_tris = input_tris[trimesh.triangles.area(input_tris) > eps**2]
    src, dst = Surface(input_tris), Surface(tris)
    host = src.within(tris, eps)
    new = tris[host < 0]
    # An input triangle is kept if it lies in a repaired one, or if the repaired triangles
    # lying in it cover its area (it was split).
    area_in = np.bincount(
        host[host >= 0], weights=trimesh.triangles.area(tris[host >= 0]), minlength=len(input_tris)
    )
    kept = (dst.within(input_tris, eps) >= 0) | (
        area_in >= trimesh.triangles.area(input_tris) * (1 - 1e-6)
    )
    old = input_tris[~kept]
    step = tol.REPAIR_SAMPLE_STEP_REL * diag
    # (at least a triangle's corners: a fine mesh is sampled at its vertices' spacing)
    floor = 3 * max(len(new), len(old))
    while max(sample_count(new, step), sample_count(old, step)) > max(
        tol.REPAIR_MAX_SAMPLES, floor
    ):
        step *= 1.25
    added = removed = 0.0
    if len(new):
        pts, _ = grid_samples(new, step)
        added = float(src.distance(pts)[0].max())
    if len(old):
        pts, _ = grid_samples(old, step)
        d, _ = dst.distance(pts)
        # The farthest sample that is not inside the solid, testing the farthest first.
        order = np.argsort(-d, kind="stable")
        order = order[d[order] > eps]
        for s in range(0, len(order), 256):
            batch = order[s : s + 256]
            out = ~inside_solid(vertices, faces, pts[batch])
            if out.any():
                removed = float(d[batch[out]].max())
                break
    return RepairReport(
        operations=tuple(ops),
        open_edges=open_edges,
        nonmanifold_edges=nonmanifold_edges,
        hausdorff=max(added, removed),
        added=added,
        removed=removed,
        step=step if (len(new) or len(old)) else 0.0,
        volume_before=float(volume_before),
        volume_after=volume_after,
    )
