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

from graspdb.errors import BuildError
from graspdb.store import models as m
from graspdb.store import reads
from graspdb.store.arrays import pack
from graspdb.store.db import driver
from graspdb.store.grasp_sets import write_grasp_set
from graspdb.store.records import GraspArrays, PartRecord, PlacementArrays
from graspdb.store.rows import PartRows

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


# The reads are graspdb.store.reads' (one implementation, on the session's connection).


def part_names(session: Session) -> list[str]:
    return reads.part_names(driver(session))


def list_parts(session: Session) -> list[PartRecord]:
    return reads.list_parts(driver(session))


def find_part(session: Session, name: str | None = None, sha256: str | None = None):
    """A part by name or by geometry sha256 (a unique prefix of 8+ hex digits works)."""
    return reads.find_part(driver(session), name=name, sha256=sha256)


def get_part(session: Session, key: str) -> PartRecord:
    """A part by name, else by geometry sha256 (prefix); NotFoundError lists the stored ones."""
    return reads.get_part(driver(session), key)


def read_source(session: Session, part_id: int) -> bytes | None:
    """The stored mesh file's bytes as given (None for parts stored before they were kept)."""
    return reads.read_source(driver(session), part_id)


def part_by_geometry(session: Session, geometry_sha256: str) -> PartRecord | None:
    return reads.part_by_geometry(driver(session), geometry_sha256)


def part_by_file(session: Session, file_sha256: str) -> PartRecord | None:
    """The part built, at scale 1, from a mesh file with these bytes (sha256), or None."""
    return reads.part_by_file(driver(session), file_sha256)


def read_pieces(session: Session, part_id: int) -> list[tuple[np.ndarray, np.ndarray]]:
    return reads.read_pieces(driver(session), part_id)


def read_placements(
    session: Session, part_id: int, grasps: GraspArrays | None = None
) -> PlacementArrays:
    """A part's placements; with ``grasps`` (one gripper's set, see
    ``grasp_sets.read_grasps``) each one's grasps that clear the table, as positions in
    them (without: no grasp lists)."""
    return reads.read_placements(driver(session), part_id, grasps)
