"""Parts: loading and validating meshes, hashing, mass properties, convex pieces.

A part is identified by the sha256 of its geometry (the float64 vertices and
int64 faces after scaling and repair), so the same shape found through another
file name or format is the same part. The sha256 of the file's bytes is kept too:
plans report it (``../shared/formats/README.md``).
"""

from __future__ import annotations

import hashlib
import io
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from graspdb import tolerances as tol
from graspdb.errors import MeshError
from graspdb.geometry.decompose import decompose
from graspdb.geometry.piece_error import piece_error
from graspdb.parts.inputs import read_capped
from graspdb.parts.mesh_header import check_declared_size
from graspdb.parts.repair import RepairReport, repair_mesh

MESH_SUFFIXES = (".stl", ".obj", ".ply", ".off", ".glb", ".gltf", ".3mf")


@dataclass(frozen=True, eq=False)
class Part:
    """A validated rigid part.

    vertices : (n, 3) float64, part frame [m]
    faces : (m, 3) int64, outward-wound triangles
    com : (3,) float64, centre of mass (uniform density) [m]
    inertia : (3, 3) float64, inertia about the com per unit density [m^5]
    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    file_sha256: str
    source_name: str
    scale: float = 1.0
    repaired: tuple[str, ...] = ()  # the repair's operations (see ``repair``)
    repair: RepairReport = field(default_factory=RepairReport)
    repair_seconds: float = 0.0
    source_bytes: bytes = field(default=b"", repr=False)  # the file as given
    _mesh: trimesh.Trimesh | None = field(default=None, repr=False)

    @property
    def mesh(self) -> trimesh.Trimesh:
        if self._mesh is None:
            object.__setattr__(self, "_mesh", _trimesh(self.vertices, self.faces))
        return self._mesh

    @property
    def geometry_sha256(self) -> str:
        return geometry_sha256(self.vertices, self.faces)

    @property
    def volume(self) -> float:
        return float(self.mesh.volume)

    @property
    def com(self) -> np.ndarray:
        return np.asarray(self.mesh.center_mass, dtype=np.float64)

    @property
    def inertia(self) -> np.ndarray:
        return np.asarray(self.mesh.moment_inertia, dtype=np.float64)

    @property
    def extents(self) -> np.ndarray:
        return self.vertices.max(axis=0) - self.vertices.min(axis=0)


def _trimesh(vertices: np.ndarray, faces: np.ndarray) -> trimesh.Trimesh:
    return trimesh.Trimesh(vertices, faces, process=False, validate=False)


def geometry_sha256(vertices: np.ndarray, faces: np.ndarray) -> str:
    """sha256 of the canonical geometry, independent of file format and element order.

    Vertices are rounded to GEOMETRY_HASH_QUANTUM (float32 STL and decimal OBJ
    of the same mesh agree), sorted, and the faces remapped, each rotated so
    its smallest vertex comes first (winding kept) and the faces sorted.
    """
    q = np.round(np.asarray(vertices, dtype=np.float64) / tol.GEOMETRY_HASH_QUANTUM).astype("<i8")
    order = np.lexsort(q.T[::-1])
    rank = np.empty(len(order), dtype=np.int64)
    rank[order] = np.arange(len(order))
    f = rank[np.asarray(faces, dtype=np.int64)].reshape(-1, 3)
    rows = np.arange(len(f))[:, None]
    f = f[rows, (f.argmin(axis=1)[:, None] + np.arange(3)) % 3]
    f = f[np.lexsort(f.T[::-1])]
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(q[order]).tobytes())
    h.update(np.ascontiguousarray(f, dtype="<i8").tobytes())
    return h.hexdigest()


def file_sha256(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def default_name(path: str | Path) -> str:
    """The part name for a mesh file: its stem (``parts/l_block.stl`` -> ``l_block``)."""
    return Path(path).stem


def load_part(
    path: str | Path,
    name: str | None = None,
    scale: float = 1.0,
    max_repair: float | None = None,
) -> Part:
    """Load, validate and repair a mesh file (``graspdb.parts.repair``).

    max_repair : [m] the largest Hausdorff distance a repair may move the surface
        (None: ``tolerances.REPAIR_MAX_DISTANCE_REL`` of the bounding-box diagonal).

    Raises MeshError, with one line naming the file and the problem, for a file
    that cannot be read or is not a mesh, an empty or degenerate mesh, NaN or
    infinite vertices, a mesh that cannot be repaired or whose repair moves the
    surface by more than the bound (naming the distance and ``--max-repair``), and
    one whose size suggests the wrong unit (suggesting ``--scale``).
    """
    path = Path(path)
    data = read_capped(path, tol.MESH_MAX_BYTES, "the file", MeshError)
    return parse_part(data, path.name, name or default_name(path), scale, max_repair)


def parse_part(
    data: bytes,
    source_name: str,
    name: str,
    scale: float = 1.0,
    max_repair: float | None = None,
) -> Part:
    """Like :func:`load_part` for a mesh file's bytes (``source_name`` gives its format)."""
    where = source_name
    if not np.isfinite(scale) or scale <= 0:
        raise MeshError(f"{where}: --scale must be a positive number, got {scale}")
    if max_repair is not None and not max_repair >= 0:
        raise MeshError(f"{where}: --max-repair must be a distance >= 0, got {max_repair}")
    suffix = Path(source_name).suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise MeshError(
            f"{where}: not a mesh file (suffix {suffix or 'none'!r}; "
            f"expected one of {', '.join(MESH_SUFFIXES)})"
        )
    if not data:
        raise MeshError(f"{where}: the file is empty")
    check_declared_size(data, suffix, where)
    try:
        loaded = trimesh.load(io.BytesIO(data), file_type=suffix[1:], force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise MeshError(f"{where}: not a readable {suffix[1:]} mesh ({_short(exc)})") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise MeshError(f"{where}: the mesh has no triangles")
    if len(loaded.faces) > tol.MESH_MAX_FACES:
        raise MeshError(
            f"{where}: {len(loaded.faces)} triangles, over the cap of {tol.MESH_MAX_FACES} "
            "(simplify the mesh first)"
        )
    vertices = np.asarray(loaded.vertices, dtype=np.float64)
    if not np.isfinite(vertices).all():
        bad = int((~np.isfinite(vertices)).any(axis=1).sum())
        raise MeshError(f"{where}: {bad} vertices are NaN or infinite")
    vertices = vertices * scale
    faces = np.asarray(loaded.faces, dtype=np.int64)
    used = vertices[np.unique(faces)] if len(faces) else vertices
    extent = float((used.max(axis=0) - used.min(axis=0)).max())
    if extent > tol.MESH_MAX_EXTENT:
        raise MeshError(
            f"{where}: largest extent {extent:.4g} m is over {tol.MESH_MAX_EXTENT:g} m; the mesh "
            "looks like millimetres: rebuild with --scale 0.001"
        )
    if extent < tol.MESH_MIN_EXTENT:
        raise MeshError(
            f"{where}: largest extent {extent * 1e3:.3g} mm is under "
            f"{tol.MESH_MIN_EXTENT * 1e3:g} mm; is it in another unit? set --scale"
        )
    v, f, report, seconds = repair_mesh(
        vertices, faces, where, max_distance=max_repair, soup=suffix == ".stl"
    )
    mesh = _trimesh(v, f)
    if mesh.volume < tol.MESH_MIN_VOLUME:
        raise MeshError(f"{where}: the mesh is degenerate (volume {mesh.volume:.3g} m^3)")
    extents = mesh.extents
    if extents.min() < 1e-4:
        raise MeshError(f"{where}: the mesh is degenerate (flat: extents {extents.round(5)} m)")
    return Part(
        name=name,
        vertices=np.ascontiguousarray(mesh.vertices, dtype=np.float64),
        faces=np.ascontiguousarray(mesh.faces, dtype=np.int64),
        file_sha256=hashlib.sha256(data).hexdigest(),
        source_bytes=data,
        source_name=source_name,
        scale=float(scale),
        repaired=report.operations,
        repair=report,
        repair_seconds=seconds,
    )


def _short(exc: Exception) -> str:
    msg = str(exc).strip().splitlines()
    return (msg[0] if msg else type(exc).__name__)[:160]


def decomposition(part: Part, seed: int = 0, threshold: float = tol.COACD_THRESHOLD):
    """The part's convex pieces and how far they depart from its mesh
    (:class:`graspdb.geometry.decompose.Decomposition`: exact pieces for a polyhedral part, coacd
    with a measured threshold otherwise)."""
    return decompose(part.mesh, seed=seed, threshold=threshold)


def convex_pieces(
    part: Part, seed: int = 0, threshold: float = tol.COACD_THRESHOLD
) -> list[tuple[np.ndarray, np.ndarray]]:
    """The part's collision geometry as convex pieces [(vertices (k, 3) f8, faces (l, 3) i8)]
    (see :func:`decomposition`; deterministic for a seed)."""
    return decomposition(part, seed, threshold).pieces


def pieces_excess(part: Part, pieces: list[tuple[np.ndarray, np.ndarray]]) -> float:
    """Largest distance [m] by which the convex pieces stick out of the part's mesh."""
    return piece_error(part.mesh, pieces)[0]
