"""The store's reads as SQL on a DB-API (sqlite3) connection: parts, grasp sets, grasps,
placements, convex pieces, grippers, pairs and their candidates.

The one implementation of these reads: the session API (``parts``, ``grasp_sets``,
``assemblies``) calls them with its session's connection, and the online planner with
``Database.read()``'s, so that a ``graspdb plan`` process never imports SQLAlchemy
(0.3-0.4 s of a 0.4 s budget; tests/test_online_imports.py checks the import set).
Nothing here builds ORM objects; rows are plain tuples (SQLAlchemy's row processing
cost about three times the query itself on the bulk reads), and arrays are made from
their blobs as ``arrays`` documents. Table and column names are the models'
(``graspdb.store.models``, owned by the migrations).

conn : a ``sqlite3.Connection`` (qmark parameters; nothing is formatted into the SQL).
"""

from __future__ import annotations

import json

import numpy as np

from graspdb import tolerances as tol
from graspdb.errors import NotFoundError, SchemaError, choices
from graspdb.store.arrays import unpack, unpack_many, unpack_positions
from graspdb.store.records import (
    AssemblyRecord,
    CandidateRow,
    CandidateStatus,
    GraspArrays,
    GraspSetRecord,
    PartRecord,
    PlacementArrays,
)

F8, I4 = "<f8", "<i4"

# The parts columns a PartRecord needs (not source_bytes: the mesh file, read on demand).
_PART = (
    "id, name, geometry_sha256, file_sha256, source_name, scale, n_vertices, vertices, "
    "n_faces, faces, volume, com_x, com_y, com_z, inertia, params_json, build_key, "
    "repaired, repair_json, pieces_method, pieces_excess, pieces_deficit, n_placements, "
    "build_seconds"
)


def _record(conn, row: tuple) -> PartRecord:
    (pid, name, geo, file_sha, source, scale, nv, verts, nf, faces, volume, cx, cy, cz,
     inertia, params, build_key, repaired, repair, method, excess, deficit, n_places,
     seconds) = row  # fmt: skip
    sets = conn.execute(
        "SELECT s.id, g.name, g.digest, s.build_key, s.params_json, s.n_grasps, "
        "s.build_seconds FROM grasp_sets s JOIN grippers g ON g.id = s.gripper_id "
        "WHERE s.part_id = ? ORDER BY s.id",
        (pid,),
    ).fetchall()
    return PartRecord(
        id=pid,
        name=name,
        geometry_sha256=geo,
        file_sha256=file_sha,
        source_name=source,
        scale=scale,
        vertices=unpack(verts, F8, (nv, 3)),
        faces=unpack(faces, I4, (nf, 3)).astype(np.int64),
        volume=volume,
        com=np.array([cx, cy, cz]),
        inertia=unpack(inertia, F8, (3, 3)),
        params=json.loads(params),
        build_key=build_key,
        repaired=repaired,
        n_placements=n_places,
        build_seconds=seconds,
        grasp_sets=tuple(
            GraspSetRecord(
                id=sid,
                gripper_name=gname,
                gripper_digest=digest,
                build_key=key,
                params=json.loads(sparams),
                n_grasps=n,
                build_seconds=secs,
            )
            for sid, gname, digest, key, sparams, n, secs in sets
        ),
        repair=None if repair is None else json.loads(repair),
        pieces_method=method,
        pieces_excess=excess,
        pieces_deficit=deficit,
    )


def part_names(conn) -> list[str]:
    return [r[0] for r in conn.execute("SELECT name FROM parts ORDER BY name")]


def list_parts(conn) -> list[PartRecord]:
    rows = conn.execute(f"SELECT {_PART} FROM parts ORDER BY name").fetchall()
    return [_record(conn, r) for r in rows]


def find_part(conn, name: str | None = None, sha256: str | None = None) -> PartRecord | None:
    """A part by name or by geometry sha256 (a unique prefix of 8+ hex digits works)."""
    if name is not None:
        rows = conn.execute(f"SELECT {_PART} FROM parts WHERE name = ?", (name,)).fetchall()
        row = rows[0] if rows else None
    elif sha256 is not None:
        key = sha256.lower()
        rows = conn.execute(
            f"SELECT {_PART} FROM parts WHERE substr(geometry_sha256, 1, ?) = ?",
            (len(key), key),
        ).fetchall()
        row = rows[0] if len(rows) == 1 and len(sha256) >= 8 else None
    else:
        raise ValueError("find_part needs a name or a sha256")
    return None if row is None else _record(conn, row)


def get_part(conn, key: str) -> PartRecord:
    """A part by name, else by geometry sha256 (prefix); NotFoundError lists the stored ones."""
    rec = find_part(conn, name=key)
    if rec is None and len(key) >= 8 and all(c in "0123456789abcdef" for c in key.lower()):
        rec = find_part(conn, sha256=key)
    if rec is None:
        names = part_names(conn)
        raise NotFoundError(
            f"no part {key!r} in the database; stored parts: {choices(names)}"
            if names
            else f"no part {key!r}: the database has no parts (graspdb build MESH...)"
        )
    return rec


def part_by_geometry(conn, geometry_sha256: str) -> PartRecord | None:
    return find_part(conn, sha256=geometry_sha256) if geometry_sha256 else None


def part_by_file(conn, file_sha256: str) -> PartRecord | None:
    """The part built, at scale 1, from a mesh file with these bytes (sha256), or None."""
    row = conn.execute(
        f"SELECT {_PART} FROM parts WHERE file_sha256 = ? AND scale = 1.0 ORDER BY id LIMIT 1",
        (file_sha256,),
    ).fetchone()
    return None if row is None else _record(conn, row)


def read_source(conn, part_id: int) -> bytes | None:
    """The stored mesh file's bytes as given (None for parts stored before they were kept)."""
    row = conn.execute("SELECT source_bytes FROM parts WHERE id = ?", (part_id,)).fetchone()
    return None if row is None else row[0]


def read_pieces(conn, part_id: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """A part's convex pieces in order: [(vertices (k, 3) float64 [m], faces (l, 3) int64)]."""
    rows = conn.execute(
        "SELECT n_vertices, vertices, n_faces, faces FROM convex_pieces WHERE part_id = ? "
        "ORDER BY idx",
        (part_id,),
    ).fetchall()
    return [
        (unpack(v, F8, (nv, 3)), unpack(f, I4, (nf, 3)).astype(np.int64)) for nv, v, nf, f in rows
    ]


def read_placements(conn, part_id: int, grasps: GraspArrays | None = None) -> PlacementArrays:
    """A part's placements; with ``grasps`` (one gripper's set, see ``read_grasps``) each
    one's grasps that clear the table, as positions in them (without: no grasp lists)."""
    rows = conn.execute(
        "SELECT id, margin, part_in_table FROM placements WHERE part_id = ? ORDER BY idx",
        (part_id,),
    ).fetchall()
    ids = np.array([r[0] for r in rows], dtype=np.int64)
    per = [np.zeros(0, np.int64) for _ in ids]
    if grasps is not None and len(grasps):
        lists = {
            pid: (n, blob)
            for pid, n, blob in conn.execute(
                "SELECT g.placement_id, g.n_grasps, g.grasps FROM placement_grasps g "
                "JOIN placements p ON p.id = g.placement_id "
                "WHERE p.part_id = ? AND g.grasp_set_id = ?",
                (part_id, grasps.set_id),
            )
        }
        if len(lists) != len(ids):
            raise SchemaError(
                f"corrupt database: {len(lists)} placement grasp lists of grasp set "
                f"{grasps.set_id} for a part with {len(ids)} placements"
            )
        per = [unpack_positions(lists[pid][1], lists[pid][0], len(grasps)) for pid in ids.tolist()]
    return PlacementArrays(
        ids=ids,
        part_in_table=unpack_many([r[2] for r in rows], F8, (4, 4)),
        margin=np.array([r[1] for r in rows], dtype=np.float64),
        grasps=per,
    )


def read_grasps(conn, grasp_set_id: int) -> GraspArrays:
    """The grasps of one set (``PartRecord.grasp_sets[k].id``), ordered by idx."""
    # grasps stored before migration 0005 open by the old constant (clearance NULL)
    rows = conn.execute(
        "SELECT id, p0_x, p0_y, p0_z, p1_x, p1_y, p1_z, width, quality, "
        "coalesce(clearance, ?), hand_in_part FROM grasps WHERE grasp_set_id = ? ORDER BY idx",
        (tol.JAW_CLEARANCE, grasp_set_id),
    ).fetchall()
    num = np.array([r[:-1] for r in rows], dtype=np.float64).reshape(-1, 10)
    return GraspArrays(
        ids=num[:, 0].astype(np.int64),
        p0=num[:, 1:4].copy(),
        p1=num[:, 4:7].copy(),
        width=num[:, 7].copy(),
        quality=num[:, 8].copy(),
        clearance=num[:, 9].copy(),
        hand_in_part=unpack_many([r[-1] for r in rows], F8, (4, 4)),
        set_id=grasp_set_id,
    )


def read_gripper(conn, digest: str) -> dict:
    """The stored gripper record (``Gripper.to_dict``) with this digest; NotFoundError."""
    row = conn.execute("SELECT spec_json FROM grippers WHERE digest = ?", (digest,)).fetchone()
    if row is None:
        raise NotFoundError(f"no gripper with digest {digest[:12]} in the database")
    return json.loads(row[0])


def list_assemblies(conn) -> list[AssemblyRecord]:
    """Every stored pair, by its parts' names."""
    rows = conn.execute(
        "SELECT a.id, pa.name, pb.name, g.name, g.digest, a.relative, a.key, a.params_json, "
        "a.penetration, a.n_candidates, a.n_accepted, a.build_seconds FROM assemblies a "
        "JOIN parts pa ON pa.id = a.part_a_id JOIN parts pb ON pb.id = a.part_b_id "
        "JOIN grippers g ON g.id = a.gripper_id ORDER BY pa.name, pb.name, a.id"
    ).fetchall()
    return [
        AssemblyRecord(
            id=aid,
            part_a=a,
            part_b=b,
            gripper_name=gname,
            gripper_digest=digest,
            relative=unpack(rel, F8, (4, 4)),
            key=key,
            params=json.loads(params),
            penetration=pen,
            n_candidates=n,
            n_accepted=n_ok,
            build_seconds=secs,
        )
        for aid, a, b, gname, digest, rel, key, params, pen, n, n_ok, secs in rows
    ]


def find_assembly(
    conn,
    part_a: str,
    part_b: str,
    relative: np.ndarray | None = None,
    gripper: str | None = None,
    pos_tol: float = 1e-6,
    rot_tol: float = 1e-6,
) -> AssemblyRecord | None:
    """The stored assembly of (part_a, part_b) whose relative pose matches (the first if
    None) and whose candidates are for ``gripper`` (a name or digest; None: any)."""
    for rec in list_assemblies(conn):
        if rec.part_a != part_a or rec.part_b != part_b:
            continue
        if gripper is not None and gripper not in (rec.gripper_name, rec.gripper_digest):
            continue
        if relative is None:
            return rec
        d = np.abs(rec.relative - relative)
        if d[:3, 3].max() <= pos_tol and d[:3, :3].max() <= rot_tol:
            return rec
    return None


def get_assembly(conn, part_a: str, part_b: str, gripper: str | None = None) -> AssemblyRecord:
    """``find_assembly`` or NotFoundError listing the stored pairs."""
    rec = find_assembly(conn, part_a, part_b, gripper=gripper)
    if rec is None:
        pairs = [f"{r.part_a}+{r.part_b} ({r.gripper_name})" for r in list_assemblies(conn)]
        who = "" if gripper is None else f" for gripper {gripper!r}"
        raise NotFoundError(
            f"no assembly of {part_a!r} and {part_b!r}{who} in the database; stored pairs: "
            f"{choices(pairs)}"
        )
    return rec


def read_candidates(conn, assembly_id: int) -> list[CandidateRow]:
    """The candidates in their stored order; grasp arrays are positions (Grasp.idx) in
    the sets of the assembly's gripper (SchemaError if one is outside its set)."""
    head = conn.execute(
        "SELECT part_a_id, part_b_id, gripper_id FROM assemblies WHERE id = ?", (assembly_id,)
    ).fetchone()
    if head is None:
        return []
    pa, pb, gid = head
    sizes = dict(
        conn.execute(
            "SELECT part_id, n_grasps FROM grasp_sets WHERE gripper_id = ? AND part_id IN (?, ?)",
            (gid, pa, pb),
        ).fetchall()
    )
    size = {"A": sizes.get(pa, 0), "B": sizes.get(pb, 0)}  # no set: no position is valid
    rows = conn.execute(
        "SELECT c.base, p.idx, c.status, c.reason, c.dir_x, c.dir_y, c.dir_z, "
        "c.retract_distance, c.score, c.base_pose, c.assembled_pose, c.retracted_pose, "
        "c.n_other_grasps, c.other_grasps, c.n_base_grasps, c.base_grasps "
        "FROM assembly_candidates c JOIN placements p ON p.id = c.placement_id "
        "WHERE c.assembly_id = ? ORDER BY c.idx",
        (assembly_id,),
    ).fetchall()
    out = []
    for base, pidx, status, reason, dx, dy, dz, dist, score, bp, ap, rp, no, og, nb, bg in rows:
        other = "B" if base == "A" else "A"
        out.append(
            CandidateRow(
                base=base,
                placement_idx=pidx,
                status=CandidateStatus(status),
                reason=reason,
                direction=np.array([dx, dy, dz]),
                retract_distance=dist,
                base_pose=unpack(bp, F8, (4, 4)),
                assembled_pose=unpack(ap, F8, (4, 4)),
                retracted_pose=unpack(rp, F8, (4, 4)),
                other_grasps=unpack_positions(og, no, size[other]),
                base_grasps=unpack_positions(bg, nb, size[base]),
                score=score,
            )
        )
    return out
