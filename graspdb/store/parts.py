"""The store's typed API for parts: a part's rows (mesh, pieces, placements) and its
grasp sets (one per gripper) written in a transaction, records and arrays read back.

Bulk rows go through SQLAlchemy Core ``insert`` with executemany (stack.md: 5x
faster than ORM bulk, 20x faster than ``add_all``): an insert of the *table*, not of
the mapped class, which would take the ORM's bulk path (measured 1.6x slower here; the
client of a distributed build spends most of its time writing). Readers convert rows to
tuples before building arrays (7x faster than ``np.array(list_of_Row)``).
"""

from __future__ import annotations

import json

import numpy as np
from sqlalchemy import delete, func, insert, select
from sqlalchemy.orm import Session

from graspdb import tolerances as tol
from graspdb.errors import NotFoundError, choices
from graspdb.store import models as m
from graspdb.store.arrays import pack, unpack, unpack_many
from graspdb.store.db import fetch_rows
from graspdb.store.records import (
    GraspArrays,
    GraspSetRecord,
    GraspSetRows,
    GripperRow,
    PartRecord,
    PartRows,
    PlacementArrays,
)

F8, I4 = "<f8", "<i4"


def _gripper_id(session: Session, gripper: GripperRow) -> int:
    gid = session.scalar(select(m.Gripper.id).where(m.Gripper.digest == gripper.digest))
    if gid is None:
        row = m.Gripper(
            name=gripper.name, digest=gripper.digest, spec_json=json.dumps(gripper.spec)
        )
        session.add(row)
        session.flush()
        gid = row.id
    return gid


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


def write_grasp_set(session: Session, part_id: int, rows: GraspSetRows) -> int:
    """Insert a part's grasps for one gripper (inside a transaction), replacing the set it
    had for a gripper of that name and the pairs and disassembly graphs built on those
    grasps. Returns the set id.

    ``rows.placement_grasps`` has one index array per stored placement of the part.

    Long on purpose: replacing a set deletes what was built on its grasps (pairs,
    disassembly graphs) before the bulk inserts of the grasps and their placement
    lists, all in the caller's transaction.
    """
    gid = _gripper_id(session, rows.gripper)
    n_places = session.scalar(select(func.count()).where(m.Placement.part_id == part_id))
    if len(rows.placement_grasps) != n_places:
        from graspdb.errors import BuildError

        raise BuildError(
            f"{len(rows.placement_grasps)} placement grasp lists for a part with "
            f"{n_places} placements"
        )
    old = session.execute(
        select(m.GraspSet.id, m.GraspSet.gripper_id)
        .join(m.Gripper)
        .where(m.GraspSet.part_id == part_id, m.Gripper.name == rows.gripper.name)
    ).all()
    for set_id, old_gid in old:
        session.execute(
            delete(m.Assembly).where(
                m.Assembly.gripper_id == old_gid,
                (m.Assembly.part_a_id == part_id) | (m.Assembly.part_b_id == part_id),
            )
        )
        # The disassembly graphs built on those grasps (their removals name grasps by
        # index in the set) go too.
        used = select(m.DisassemblyPart.disassembly_id).where(m.DisassemblyPart.part_id == part_id)
        session.execute(
            delete(m.Disassembly).where(
                m.Disassembly.gripper_id == old_gid, m.Disassembly.id.in_(used)
            )
        )
        session.execute(delete(m.GraspSet).where(m.GraspSet.id == set_id))
    gset = m.GraspSet(
        part_id=part_id,
        gripper_id=gid,
        build_key=rows.build_key,
        params_json=json.dumps(rows.params, sort_keys=True),
        n_grasps=len(rows),
        build_seconds=float(rows.build_seconds),
    )
    session.add(gset)
    session.flush()
    n = len(rows)
    if n:
        p0, p1 = rows.p0.tolist(), rows.p1.tolist()
        width, quality = rows.width.tolist(), rows.quality.tolist()
        clearance = rows.clearance.tolist()
        session.execute(
            insert(m.Grasp.__table__),
            [
                dict(
                    part_id=part_id,
                    grasp_set_id=gset.id,
                    idx=i,
                    p0_x=p0[i][0],
                    p0_y=p0[i][1],
                    p0_z=p0[i][2],
                    p1_x=p1[i][0],
                    p1_y=p1[i][1],
                    p1_z=p1[i][2],
                    width=width[i],
                    quality=quality[i],
                    clearance=clearance[i],
                    hand_in_part=pack(rows.hand_in_part[i], F8),
                )
                for i in range(n)
            ],
        )
    grasp_ids = grasp_row_ids(session, gset.id)
    place_ids = session.scalars(
        select(m.Placement.id).where(m.Placement.part_id == part_id).order_by(m.Placement.idx)
    ).all()
    links = [
        dict(placement_id=pl, grasp_id=int(g))
        for pl, idx in zip(place_ids, rows.placement_grasps, strict=True)
        for g in grasp_ids[np.asarray(idx, dtype=np.int64)]
    ]
    if links:
        session.execute(insert(m.PlacementGrasp.__table__), links)
    return gset.id


def grasp_row_ids(session: Session, set_id: int) -> np.ndarray:
    """(g,) int64 database ids of a grasp set's grasps, by idx."""
    return np.array(
        session.scalars(
            select(m.Grasp.id).where(m.Grasp.grasp_set_id == set_id).order_by(m.Grasp.idx)
        ).all(),
        dtype=np.int64,
    )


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


def get_grasp_set(rec: PartRecord, gripper: str | None = None) -> GraspSetRecord:
    """A stored part's grasp set for a gripper (name or digest; None: its first);
    NotFoundError names the grippers it has grasps for and the build that adds this one."""
    gs = rec.grasp_set(gripper)
    if gs is None:
        has = f"it has grasps for {choices(rec.grippers)}" if rec.grippers else "it has none"
        raise NotFoundError(
            f"part {rec.name!r} has no grasps for gripper {gripper!r}; {has}",
            command=["build", "--gripper", str(gripper), "--part", rec.name],
        )
    return gs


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


def read_gripper(session: Session, digest: str) -> dict:
    """The stored gripper record (``Gripper.to_dict``) with this digest; NotFoundError."""
    spec = session.scalar(select(m.Gripper.spec_json).where(m.Gripper.digest == digest))
    if spec is None:
        raise NotFoundError(f"no gripper with digest {digest[:12]} in the database")
    return json.loads(spec)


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


def read_grasps(session: Session, grasp_set_id: int) -> GraspArrays:
    """The grasps of one set (``PartRecord.grasp_sets[k].id``), ordered by idx."""
    cols = [
        m.Grasp.id,
        m.Grasp.p0_x,
        m.Grasp.p0_y,
        m.Grasp.p0_z,
        m.Grasp.p1_x,
        m.Grasp.p1_y,
        m.Grasp.p1_z,
        m.Grasp.width,
        m.Grasp.quality,
        # grasps stored before migration 0005 opened by the old constant
        func.coalesce(m.Grasp.clearance, tol.JAW_CLEARANCE),
    ]
    rows = fetch_rows(
        session,
        select(*cols, m.Grasp.hand_in_part)
        .where(m.Grasp.grasp_set_id == grasp_set_id)
        .order_by(m.Grasp.idx),
    )
    num = np.array([r[:-1] for r in rows], dtype=np.float64).reshape(-1, len(cols))
    return GraspArrays(
        ids=num[:, 0].astype(np.int64),
        p0=num[:, 1:4].copy(),
        p1=num[:, 4:7].copy(),
        width=num[:, 7].copy(),
        quality=num[:, 8].copy(),
        clearance=num[:, 9].copy(),
        hand_in_part=unpack_many([r[-1] for r in rows], F8, (4, 4)),
    )


def read_placements(session: Session, part_id: int, grasps: GraspArrays | None = None):
    """A part's placements; with ``grasps`` (one gripper's, see read_grasps) each one's
    grasps that clear the table, as positions in them (without: no grasp lists)."""
    rows = session.execute(
        select(m.Placement.id, m.Placement.margin, m.Placement.part_in_table)
        .where(m.Placement.part_id == part_id)
        .order_by(m.Placement.idx)
    ).all()
    ids = np.array([r[0] for r in rows], dtype=np.int64)
    link = np.zeros((0, 2), dtype=np.int64)
    if grasps is not None and len(grasps):
        links = fetch_rows(
            session,
            select(m.PlacementGrasp.placement_id, m.PlacementGrasp.grasp_id)
            .join(m.Placement)
            .where(m.Placement.part_id == part_id),
        )
        link = np.array(links, dtype=np.int64).reshape(-1, 2)
        link = link[np.isin(link[:, 1], grasps.ids)]  # this gripper's grasps only
    per = []
    for pid in ids:
        gids = np.sort(link[link[:, 0] == pid, 1])
        per.append(np.sort(grasps.index_of(gids)) if len(gids) else np.zeros(0, np.int64))
    return PlacementArrays(
        ids=ids,
        part_in_table=unpack_many([r[2] for r in rows], F8, (4, 4)),
        margin=np.array([r[1] for r in rows], dtype=np.float64),
        grasps=per,
    )
