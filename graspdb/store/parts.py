"""The store's typed API for parts: a part's rows (mesh, pieces, placements), with its
grasp sets (``graspdb.store.grasp_sets``), written in a transaction; records and arrays
read back.

Bulk rows go through SQLAlchemy Core ``insert`` with executemany (stack.md: 5x
faster than ORM bulk, 20x faster than ``add_all``): an insert of the *table*, not of
the mapped class, which would take the ORM's bulk path (measured 1.6x slower here; the
client of a distributed build spends most of its time writing). Readers convert rows to
tuples before building arrays (7x faster than ``np.array(list_of_Row)``). A placement's
grasps are one packed list per grasp set (``arrays.pack_positions``, migration 0008).
"""

from __future__ import annotations

import json

import numpy as np
from sqlalchemy import delete, insert, select
from sqlalchemy.orm import Session

from graspdb.errors import NotFoundError, SchemaError, choices
from graspdb.store import models as m
from graspdb.store.arrays import pack, unpack, unpack_many, unpack_positions
from graspdb.store.db import fetch_rows
from graspdb.store.grasp_sets import write_grasp_set
from graspdb.store.records import (
    GraspArrays,
    GraspSetRecord,
    PartRecord,
    PartRows,
    PlacementArrays,
)

F8, I4 = "<f8", "<i4"


def delete_part(session: Session, name: str) -> bool:
    """Delete a part and everything that depends on it (cascades). True if it existed."""
    pid = session.scalar(select(m.Part.id).where(m.Part.name == name))
    if pid is None:
        return False
    session.execute(delete(m.Part).where(m.Part.id == pid))
    return True


def write_part(session: Session, rows: PartRows) -> int:
    """Insert one part's rows and its grasp sets (call inside a transaction). Returns the
    part id.

    Replaces a stored part of the same name (with every grasp set and pair it had); a
    different name with the same geometry is refused by the unique constraint (checked
    first for a clear message).

    Long on purpose: one bulk insert per table (part, pieces, placements, then each
    grasp set), each needing the ids of the one before, in the caller's transaction.
    """
    other = session.scalar(
        select(m.Part.name).where(
            m.Part.geometry_sha256 == rows.geometry_sha256, m.Part.name != rows.name
        )
    )
    if other is not None:
        from graspdb.errors import BuildError

        raise BuildError(
            f"{rows.source_name}: the same geometry is already stored as part {other!r}; "
            f"use that name or remove it first"
        )
    delete_part(session, rows.name)
    part = m.Part(
        name=rows.name,
        geometry_sha256=rows.geometry_sha256,
        file_sha256=rows.file_sha256,
        source_name=rows.source_name,
        source_bytes=rows.source_bytes or None,
        scale=rows.scale,
        n_vertices=len(rows.vertices),
        vertices=pack(rows.vertices, F8),
        n_faces=len(rows.faces),
        faces=pack(rows.faces, I4),
        volume=float(rows.volume),
        com_x=float(rows.com[0]),
        com_y=float(rows.com[1]),
        com_z=float(rows.com[2]),
        inertia=pack(rows.inertia, F8),
        params_json=json.dumps(rows.params, sort_keys=True),
        build_key=rows.build_key,
        repaired=rows.repaired,
        repair_json=rows.repair_json,
        pieces_method=rows.pieces_method,
        pieces_excess=rows.pieces_excess,
        pieces_deficit=rows.pieces_deficit,
        n_placements=len(rows.placement_margin),
        build_seconds=float(rows.build_seconds),
    )
    session.add(part)
    session.flush()
    pid = part.id
    if rows.pieces:
        session.execute(
            insert(m.ConvexPiece.__table__),
            [
                dict(
                    part_id=pid,
                    idx=i,
                    n_vertices=len(v),
                    vertices=pack(v, F8),
                    n_faces=len(f),
                    faces=pack(f, I4),
                )
                for i, (v, f) in enumerate(rows.pieces)
            ],
        )
    if len(rows.placement_margin):
        session.execute(
            insert(m.Placement.__table__),
            [
                dict(
                    part_id=pid,
                    idx=k,
                    part_in_table=pack(rows.placement_part_in_table[k], F8),
                    margin=float(rows.placement_margin[k]),
                )
                for k in range(len(rows.placement_margin))
            ],
        )
    for gs in rows.grasp_sets:
        write_grasp_set(session, pid, gs)
    return pid


def _record(session: Session, row: m.Part) -> PartRecord:
    sets = session.execute(
        select(m.GraspSet, m.Gripper)
        .join(m.Gripper)
        .where(m.GraspSet.part_id == row.id)
        .order_by(m.GraspSet.id)
    ).all()
    return PartRecord(
        id=row.id,
        name=row.name,
        geometry_sha256=row.geometry_sha256,
        file_sha256=row.file_sha256,
        source_name=row.source_name,
        scale=row.scale,
        vertices=unpack(row.vertices, F8, (row.n_vertices, 3)),
        faces=unpack(row.faces, I4, (row.n_faces, 3)).astype(np.int64),
        volume=row.volume,
        com=np.array([row.com_x, row.com_y, row.com_z]),
        inertia=unpack(row.inertia, F8, (3, 3)),
        params=json.loads(row.params_json),
        build_key=row.build_key,
        repaired=row.repaired,
        n_placements=row.n_placements,
        build_seconds=row.build_seconds,
        grasp_sets=tuple(
            GraspSetRecord(
                id=gs.id,
                gripper_name=g.name,
                gripper_digest=g.digest,
                build_key=gs.build_key,
                params=json.loads(gs.params_json),
                n_grasps=gs.n_grasps,
                build_seconds=gs.build_seconds,
            )
            for gs, g in sets
        ),
        repair=None if row.repair_json is None else json.loads(row.repair_json),
        pieces_method=row.pieces_method,
        pieces_excess=row.pieces_excess,
        pieces_deficit=row.pieces_deficit,
    )


def part_names(session: Session) -> list[str]:
    return list(session.scalars(select(m.Part.name).order_by(m.Part.name)).all())


def list_parts(session: Session) -> list[PartRecord]:
    rows = session.scalars(select(m.Part).order_by(m.Part.name)).all()
    return [_record(session, p) for p in rows]


def find_part(session: Session, name: str | None = None, sha256: str | None = None):
    """A part by name or by geometry sha256 (a unique prefix of 8+ hex digits works)."""
    q = select(m.Part)
    if name is not None:
        row = session.scalars(q.where(m.Part.name == name)).first()
    elif sha256 is not None:
        rows = session.scalars(q.where(m.Part.geometry_sha256.startswith(sha256.lower()))).all()
        row = rows[0] if len(rows) == 1 and len(sha256) >= 8 else None
    else:
        raise ValueError("find_part needs a name or a sha256")
    return None if row is None else _record(session, row)


def get_part(session: Session, key: str) -> PartRecord:
    """A part by name, else by geometry sha256 (prefix); NotFoundError lists the stored ones."""
    rec = find_part(session, name=key)
    if rec is None and len(key) >= 8 and all(c in "0123456789abcdef" for c in key.lower()):
        rec = find_part(session, sha256=key)
    if rec is None:
        names = part_names(session)
        raise NotFoundError(
            f"no part {key!r} in the database; stored parts: {choices(names)}"
            if names
            else f"no part {key!r}: the database has no parts (graspdb build MESH...)"
        )
    return rec


def read_source(session: Session, part_id: int) -> bytes | None:
    """The stored mesh file's bytes as given (None for parts stored before they were kept)."""
    return session.scalar(select(m.Part.source_bytes).where(m.Part.id == part_id))


def part_by_geometry(session: Session, geometry_sha256: str) -> PartRecord | None:
    return find_part(session, sha256=geometry_sha256) if geometry_sha256 else None


def part_by_file(session: Session, file_sha256: str) -> PartRecord | None:
    """The part built, at scale 1, from a mesh file with these bytes (sha256), or None."""
    row = session.scalars(
        select(m.Part)
        .where(m.Part.file_sha256 == file_sha256, m.Part.scale == 1.0)
        .order_by(m.Part.id)
    ).first()
    return None if row is None else _record(session, row)


def read_pieces(session: Session, part_id: int) -> list[tuple[np.ndarray, np.ndarray]]:
    rows = fetch_rows(
        session,
        select(
            m.ConvexPiece.n_vertices,
            m.ConvexPiece.vertices,
            m.ConvexPiece.n_faces,
            m.ConvexPiece.faces,
        )
        .where(m.ConvexPiece.part_id == part_id)
        .order_by(m.ConvexPiece.idx),
    )
    return [
        (unpack(v, F8, (nv, 3)), unpack(f, I4, (nf, 3)).astype(np.int64)) for nv, v, nf, f in rows
    ]


def read_placements(session: Session, part_id: int, grasps: GraspArrays | None = None):
    """A part's placements; with ``grasps`` (one gripper's set, see
    ``grasp_sets.read_grasps``) each one's grasps that clear the table, as positions in
    them (without: no grasp lists)."""
    rows = session.execute(
        select(m.Placement.id, m.Placement.margin, m.Placement.part_in_table)
        .where(m.Placement.part_id == part_id)
        .order_by(m.Placement.idx)
    ).all()
    ids = np.array([r[0] for r in rows], dtype=np.int64)
    per = [np.zeros(0, np.int64) for _ in ids]
    if grasps is not None and len(grasps):
        lists = dict(
            (pid, (n, blob))
            for pid, n, blob in fetch_rows(
                session,
                select(
                    m.PlacementGrasp.placement_id,
                    m.PlacementGrasp.n_grasps,
                    m.PlacementGrasp.grasps,
                )
                .join(m.Placement)
                .where(
                    m.Placement.part_id == part_id, m.PlacementGrasp.grasp_set_id == grasps.set_id
                ),
            )
        )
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
