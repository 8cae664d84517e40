"""The store's typed API: write one part's rows in a transaction, read arrays back.

Bulk rows go through SQLAlchemy Core ``insert`` with executemany (stack.md: 5x
faster than ORM bulk, 20x faster than ``add_all``): an insert of the *table*, not of
the mapped class, which would take the ORM's bulk path (measured 1.6x slower here; the
client of a distributed build spends most of its time writing). Readers convert rows to
tuples before building arrays (7x faster than ``np.array(list_of_Row)``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
from sqlalchemy import delete, func, insert, select
from sqlalchemy.orm import Session

from graspdb import tolerances as tol
from graspdb.errors import NotFoundError, choices
from graspdb.store import models as m
from graspdb.store.arrays import pack, unpack, unpack_many
from graspdb.store.records import (
    AssemblyRows,
    CandidateRow,
    CandidateStatus,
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
    had for a gripper of that name and the pairs built on those grasps. Returns the set id.

    ``rows.placement_grasps`` has one index array per stored placement of the part.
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
    grasp_ids = _set_grasp_ids(session, gset.id)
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


def _set_grasp_ids(session: Session, set_id: int) -> np.ndarray:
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
    rows = session.execute(
        select(
            m.ConvexPiece.n_vertices,
            m.ConvexPiece.vertices,
            m.ConvexPiece.n_faces,
            m.ConvexPiece.faces,
        )
        .where(m.ConvexPiece.part_id == part_id)
        .order_by(m.ConvexPiece.idx)
    ).all()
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
    rows = session.execute(
        select(*cols, m.Grasp.hand_in_part)
        .where(m.Grasp.grasp_set_id == grasp_set_id)
        .order_by(m.Grasp.idx)
    ).all()
    num = np.array([tuple(r[:-1]) for r in rows], dtype=np.float64).reshape(-1, len(cols))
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
        links = session.execute(
            select(m.PlacementGrasp.placement_id, m.PlacementGrasp.grasp_id)
            .join(m.Placement)
            .where(m.Placement.part_id == part_id)
        ).all()
        link = np.array([tuple(r) for r in links], dtype=np.int64).reshape(-1, 2)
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


def count_rows(session: Session) -> dict[str, int]:
    """Row counts per table (for summaries and consistency tests)."""
    return {
        t.__tablename__: session.scalar(select(func.count()).select_from(t))
        for t in (
            m.Gripper,
            m.Part,
            m.ConvexPiece,
            m.GraspSet,
            m.Grasp,
            m.Placement,
            m.PlacementGrasp,
            m.Assembly,
            m.AssemblyCandidate,
            m.CandidateGrasp,
        )
    }


# ------------------------------------------------------------------ assemblies


def _part_id(session: Session, name: str) -> int:
    pid = session.scalar(select(m.Part.id).where(m.Part.name == name))
    if pid is None:
        get_part(session, name)  # raises NotFoundError listing the stored parts
    return pid


def write_assembly(session: Session, rows: AssemblyRows) -> int:
    """Insert one pair's rows (inside a transaction), replacing the same key. Returns its id.

    The candidates' grasp positions index the grasps of ``rows.gripper_digest``'s sets.
    """
    from graspdb.errors import BuildError

    old = session.scalar(select(m.Assembly.id).where(m.Assembly.key == rows.key))
    if old is not None:
        session.execute(delete(m.Assembly).where(m.Assembly.id == old))
    ids = {"A": _part_id(session, rows.part_a), "B": _part_id(session, rows.part_b)}
    gid = session.scalar(select(m.Gripper.id).where(m.Gripper.digest == rows.gripper_digest))
    if gid is None:
        raise BuildError(f"no gripper {rows.gripper_digest[:12]!r} stored for this pair's grasps")
    asm = m.Assembly(
        part_a_id=ids["A"],
        part_b_id=ids["B"],
        gripper_id=gid,
        relative=pack(rows.relative, F8),
        key=rows.key,
        params_json=json.dumps(rows.params, sort_keys=True),
        penetration=float(rows.penetration),
        n_candidates=len(rows.candidates),
        n_accepted=sum(c.status is CandidateStatus.OK for c in rows.candidates),
        build_seconds=float(rows.build_seconds),
    )
    session.add(asm)
    session.flush()
    # Positions -> database ids, per part.
    placement_ids, grasp_ids = {}, {}
    for role, pid in ids.items():
        placement_ids[role] = np.array(
            session.scalars(
                select(m.Placement.id).where(m.Placement.part_id == pid).order_by(m.Placement.idx)
            ).all(),
            dtype=np.int64,
        )
        set_id = session.scalar(
            select(m.GraspSet.id).where(m.GraspSet.part_id == pid, m.GraspSet.gripper_id == gid)
        )
        if set_id is None:
            raise BuildError(f"part {rows.part_a if role == 'A' else rows.part_b!r} has no "
                             "grasps for this pair's gripper")  # fmt: skip
        grasp_ids[role] = _set_grasp_ids(session, set_id)
    for k, c in enumerate(rows.candidates):
        other = "B" if c.base == "A" else "A"
        cand = m.AssemblyCandidate(
            assembly_id=asm.id,
            idx=k,
            base=c.base,
            placement_id=int(placement_ids[c.base][c.placement_idx]),
            status=str(c.status),
            reason=c.reason,
            dir_x=float(c.direction[0]),
            dir_y=float(c.direction[1]),
            dir_z=float(c.direction[2]),
            retract_distance=float(c.retract_distance),
            score=float(c.score),
            base_pose=pack(c.base_pose, F8),
            assembled_pose=pack(c.assembled_pose, F8),
            retracted_pose=pack(c.retracted_pose, F8),
            n_other_grasps=len(c.other_grasps),
            n_base_grasps=len(c.base_grasps),
        )
        session.add(cand)
        session.flush()
        links = [
            dict(candidate_id=cand.id, role="other", grasp_id=int(g))
            for g in grasp_ids[other][np.asarray(c.other_grasps, dtype=np.int64)]
        ] + [
            dict(candidate_id=cand.id, role="base", grasp_id=int(g))
            for g in grasp_ids[c.base][np.asarray(c.base_grasps, dtype=np.int64)]
        ]
        if links:
            session.execute(insert(m.CandidateGrasp.__table__), links)
    return asm.id


@dataclass(frozen=True, eq=False)
class AssemblyRecord:
    id: int
    part_a: str
    part_b: str
    relative: np.ndarray
    key: str
    params: dict
    penetration: float
    n_candidates: int
    n_accepted: int
    build_seconds: float
    gripper_name: str = ""
    gripper_digest: str = ""


def _assembly_record(row: m.Assembly, a: str, b: str, g: m.Gripper) -> AssemblyRecord:
    return AssemblyRecord(
        id=row.id,
        part_a=a,
        part_b=b,
        gripper_name=g.name,
        gripper_digest=g.digest,
        relative=unpack(row.relative, F8, (4, 4)),
        key=row.key,
        params=json.loads(row.params_json),
        penetration=row.penetration,
        n_candidates=row.n_candidates,
        n_accepted=row.n_accepted,
        build_seconds=row.build_seconds,
    )


def list_assemblies(session: Session) -> list[AssemblyRecord]:
    pa, pb = m.Part.__table__.alias("pa"), m.Part.__table__.alias("pb")
    rows = session.execute(
        select(m.Assembly, pa.c.name, pb.c.name, m.Gripper)
        .join(pa, pa.c.id == m.Assembly.part_a_id)
        .join(pb, pb.c.id == m.Assembly.part_b_id)
        .join(m.Gripper, m.Gripper.id == m.Assembly.gripper_id)
        .order_by(pa.c.name, pb.c.name, m.Assembly.id)
    ).all()
    return [_assembly_record(r, a, b, g) for r, a, b, g in rows]


def find_assembly(
    session: Session,
    part_a: str,
    part_b: str,
    relative: np.ndarray | None = None,
    gripper: str | None = None,
    pos_tol: float = 1e-6,
    rot_tol: float = 1e-6,
) -> AssemblyRecord | None:
    """The stored assembly of (part_a, part_b) whose relative pose matches (the first if
    None) and whose candidates are for ``gripper`` (a name or digest; None: any)."""
    for rec in list_assemblies(session):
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


def get_assembly(
    session: Session, part_a: str, part_b: str, gripper: str | None = None
) -> AssemblyRecord:
    rec = find_assembly(session, part_a, part_b, gripper=gripper)
    if rec is None:
        pairs = [f"{r.part_a}+{r.part_b} ({r.gripper_name})" for r in list_assemblies(session)]
        who = "" if gripper is None else f" for gripper {gripper!r}"
        raise NotFoundError(
            f"no assembly of {part_a!r} and {part_b!r}{who} in the database; stored pairs: "
            f"{choices(pairs)}"
        )
    return rec


def read_candidates(session: Session, assembly_id: int) -> list[CandidateRow]:
    """The candidates in their stored order; grasp arrays are positions (Grasp.idx)."""
    c = m.AssemblyCandidate
    rows = session.execute(
        select(
            c.id,
            c.base,
            m.Placement.idx,
            c.status,
            c.reason,
            c.dir_x,
            c.dir_y,
            c.dir_z,
            c.retract_distance,
            c.score,
            c.base_pose,
            c.assembled_pose,
            c.retracted_pose,
        )
        .join(m.Placement, m.Placement.id == c.placement_id)
        .where(c.assembly_id == assembly_id)
        .order_by(c.idx)
    ).all()
    links = session.execute(
        select(m.CandidateGrasp.candidate_id, m.CandidateGrasp.role, m.Grasp.idx)
        .join(m.Grasp, m.Grasp.id == m.CandidateGrasp.grasp_id)
        .join(c, c.id == m.CandidateGrasp.candidate_id)
        .where(c.assembly_id == assembly_id)
    ).all()
    per: dict[tuple[int, str], list[int]] = {}
    for cid, role, idx in links:
        per.setdefault((cid, role), []).append(idx)
    out = []
    for cid, base, pidx, status, reason, dx, dy, dz, dist, score, bp, ap, rp in rows:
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
                other_grasps=np.sort(np.array(per.get((cid, "other"), []), dtype=np.int64)),
                base_grasps=np.sort(np.array(per.get((cid, "base"), []), dtype=np.int64)),
                score=score,
            )
        )
    return out


def delete_assembly(session: Session, assembly_id: int) -> None:
    session.execute(delete(m.Assembly).where(m.Assembly.id == assembly_id))
