"""The store's typed API for pairs: a pair's assembly candidates written in a
transaction (replacing the same key), records and candidates read back, and the row
counts of every table. Bulk rows as in ``graspdb.store.parts``."""

from __future__ import annotations

import json

import numpy as np
from sqlalchemy import delete, func, select
from sqlalchemy.orm import Session

from graspdb.errors import BuildError
from graspdb.store import models as m
from graspdb.store import reads
from graspdb.store.arrays import pack, pack_positions
from graspdb.store.db import driver, insert_rows
from graspdb.store.parts import get_part
from graspdb.store.records import AssemblyRecord, CandidateRow, CandidateStatus
from graspdb.store.rows import AssemblyRows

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


def list_assemblies(session: Session) -> list[AssemblyRecord]:
    return reads.list_assemblies(driver(session))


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
    return reads.find_assembly(driver(session), part_a, part_b, relative, gripper, pos_tol, rot_tol)


def get_assembly(
    session: Session, part_a: str, part_b: str, gripper: str | None = None
) -> AssemblyRecord:
    return reads.get_assembly(driver(session), part_a, part_b, gripper)


def read_candidates(session: Session, assembly_id: int) -> list[CandidateRow]:
    """The candidates in their stored order; grasp arrays are positions (Grasp.idx) in
    the sets of the assembly's gripper (SchemaError if one is outside its set)."""
    return reads.read_candidates(driver(session), assembly_id)


def delete_assembly(session: Session, assembly_id: int) -> None:
    session.execute(delete(m.Assembly).where(m.Assembly.id == assembly_id))
