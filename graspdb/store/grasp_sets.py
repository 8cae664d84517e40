"""The store's typed API for a part's grasp sets, one per gripper: the grippers' rows, a
set's grasps and their placement lists written in a transaction (replacing the set of
a gripper of that name, and what was built on it), a set and its grasps read back.

Bulk rows as in ``graspdb.store.parts`` (SQLAlchemy Core ``insert`` of the table with
executemany; rows converted to tuples before building arrays).
"""

from __future__ import annotations

import json

import numpy as np
from sqlalchemy import delete, func, select
from sqlalchemy.orm import Session

from graspdb.errors import BuildError, NotFoundError, choices
from graspdb.store import models as m
from graspdb.store import reads
from graspdb.store.arrays import pack_each, pack_positions
from graspdb.store.db import driver, insert_rows
from graspdb.store.records import GraspArrays, GraspSetRecord, PartRecord
from graspdb.store.rows import GraspSetRows, GripperRow

F8 = "<f8"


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


GRASP_COLUMNS = (
    "part_id",
    "grasp_set_id",
    "idx",
    "p0_x",
    "p0_y",
    "p0_z",
    "p1_x",
    "p1_y",
    "p1_z",
    "width",
    "quality",
    "clearance",
    "hand_in_part",
)


def write_grasp_set(session: Session, part_id: int, rows: GraspSetRows) -> int:
    """Insert a part's grasps for one gripper (inside a transaction), replacing the set it
    had for a gripper of that name and the pairs and disassembly graphs built on those
    grasps. Returns the set id.

    ``rows.placement_grasps`` has one array of positions in the set per stored placement
    of the part; each is stored packed (``arrays.pack_positions``).

    Long on purpose: replacing a set deletes what was built on its grasps (pairs,
    disassembly graphs) before the bulk inserts of the grasps and their placement
    lists, all in the caller's transaction.
    """
    gid = _gripper_id(session, rows.gripper)
    n_places = session.scalar(select(func.count()).where(m.Placement.part_id == part_id))
    if len(rows.placement_grasps) != n_places:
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
        # One tolist and one buffer for all grasps: the client of a distributed build
        # writes every part's thousands of rows.
        num = np.column_stack([rows.p0, rows.p1, rows.width, rows.quality, rows.clearance]).tolist()
        hand = pack_each(rows.hand_in_part, F8)
        insert_rows(
            session,
            m.Grasp.__table__,
            GRASP_COLUMNS,
            [(part_id, gset.id, i, *r, h) for i, (r, h) in enumerate(zip(num, hand, strict=True))],
        )
    place_ids = session.scalars(
        select(m.Placement.id).where(m.Placement.part_id == part_id).order_by(m.Placement.idx)
    ).all()
    lists = [pack_positions(idx, n, "a placement's grasp list") for idx in rows.placement_grasps]
    insert_rows(
        session,
        m.PlacementGrasp.__table__,
        ("placement_id", "grasp_set_id", "n_grasps", "grasps"),
        [(pid, gset.id, k, blob) for pid, (k, blob) in zip(place_ids, lists, strict=True)],
    )
    return gset.id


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


def read_gripper(session: Session, digest: str) -> dict:
    """The stored gripper record (``Gripper.to_dict``) with this digest; NotFoundError."""
    return reads.read_gripper(driver(session), digest)


def read_grasps(session: Session, grasp_set_id: int) -> GraspArrays:
    """The grasps of one set (``PartRecord.grasp_sets[k].id``), ordered by idx."""
    return reads.read_grasps(driver(session), grasp_set_id)
