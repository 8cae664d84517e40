"""The store's typed API for pairs: a pair's assembly candidates written in a
transaction (replacing the same key), records and candidates read back, and the row
counts of every table. Bulk rows as in ``graspdb.store.parts``."""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
from sqlalchemy import delete, func, select
from sqlalchemy.orm import Session

from graspdb.errors import NotFoundError, choices
from graspdb.store import models as m
from graspdb.store.arrays import pack, pack_positions, unpack, unpack_positions
from graspdb.store.db import fetch_rows, insert_rows
from graspdb.store.parts import get_part
from graspdb.store.records import (
    AssemblyRows,
    CandidateRow,
    CandidateStatus,
)

F8, I4 = "<f8", "<i4"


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
            m.Disassembly,
            m.DisassemblyPart,
            m.DisassemblyStance,
            m.DisassemblyNode,
            m.DisassemblyEdge,
            m.DisassemblyRemoval,
        )
    }


def _part_id(session: Session, name: str) -> int:
    pid = session.scalar(select(m.Part.id).where(m.Part.name == name))
    if pid is None:
        get_part(session, name)  # raises NotFoundError listing the stored parts
    return pid


CANDIDATE_COLUMNS = (
    "assembly_id",
    "idx",
    "base",
    "placement_id",
    "status",
    "reason",
    "dir_x",
    "dir_y",
    "dir_z",
    "retract_distance",
    "score",
    "base_pose",
    "assembled_pose",
    "retracted_pose",
    "n_other_grasps",
    "n_base_grasps",
    "other_grasps",
    "base_grasps",
)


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
    # Placement positions -> database ids; grasp positions stay positions, checked
    # against the size of the part's set for this gripper.
    placement_ids, n_grasps = {}, {}
    for role, pid in ids.items():
        placement_ids[role] = session.scalars(
            select(m.Placement.id).where(m.Placement.part_id == pid).order_by(m.Placement.idx)
        ).all()
        n_grasps[role] = session.scalar(
            select(m.GraspSet.n_grasps).where(
                m.GraspSet.part_id == pid, m.GraspSet.gripper_id == gid
            )
        )
        if n_grasps[role] is None:
            raise BuildError(f"part {rows.part_a if role == 'A' else rows.part_b!r} has no "
                             "grasps for this pair's gripper")  # fmt: skip
    out = []
    for k, c in enumerate(rows.candidates):
        other = "B" if c.base == "A" else "A"
        n_other, other_blob = pack_positions(c.other_grasps, n_grasps[other], f"candidate {k}")
        n_base, base_blob = pack_positions(c.base_grasps, n_grasps[c.base], f"candidate {k}")
        out.append(
            (
                asm.id,
                k,
                c.base,
                int(placement_ids[c.base][c.placement_idx]),
                str(c.status),
                c.reason,
                float(c.direction[0]),
                float(c.direction[1]),
                float(c.direction[2]),
                float(c.retract_distance),
                float(c.score),
                pack(c.base_pose, F8),
                pack(c.assembled_pose, F8),
                pack(c.retracted_pose, F8),
                n_other,
                n_base,
                other_blob,
                base_blob,
            )
        )
    insert_rows(session, m.AssemblyCandidate.__table__, CANDIDATE_COLUMNS, out)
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
    """The candidates in their stored order; grasp arrays are positions (Grasp.idx) in
    the sets of the assembly's gripper (SchemaError if one is outside its set)."""
    a, c, gs = m.Assembly, m.AssemblyCandidate, m.GraspSet
    head = session.execute(
        select(a.part_a_id, a.part_b_id, a.gripper_id).where(a.id == assembly_id)
    ).first()
    if head is None:
        return []
    pa, pb, gid = head
    sizes = dict(
        session.execute(
            select(gs.part_id, gs.n_grasps).where(gs.gripper_id == gid, gs.part_id.in_((pa, pb)))
        ).all()
    )
    size = {"A": sizes.get(pa, 0), "B": sizes.get(pb, 0)}  # no set: no position is valid
    rows = fetch_rows(
        session,
        select(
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
            c.n_other_grasps,
            c.other_grasps,
            c.n_base_grasps,
            c.base_grasps,
        )
        .join(m.Placement, m.Placement.id == c.placement_id)
        .where(c.assembly_id == assembly_id)
        .order_by(c.idx),
    )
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


def delete_assembly(session: Session, assembly_id: int) -> None:
    session.execute(delete(m.Assembly).where(m.Assembly.id == assembly_id))
