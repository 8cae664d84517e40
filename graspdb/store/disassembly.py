"""The store's API for disassemblies (graspdb.sequences.disassembly): write one assembly's rows in
a transaction, find it by key, read its graph back as records.

Bulk rows go through Core ``insert`` with executemany (stack.md); arrays are raw
little-endian bytes with their shape in sibling columns (``arrays.py``). Masks (bit i:
canonical part i) are stored as hex strings: SQL integers are signed 64-bit and the
format allows 64 parts.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
from sqlalchemy import delete, insert, select
from sqlalchemy.orm import Session

from graspdb.errors import NotFoundError
from graspdb.store import models as m
from graspdb.store.arrays import pack, unpack
from graspdb.store.records import CandidateStatus
from graspdb.store.rows import DisassemblyRows, EdgeRow, NodeRow, RemovalRow, StanceRow

F8, I4 = "<f8", "<i4"


@dataclass(frozen=True, eq=False)
class DisassemblyRecord:
    """A stored disassembly (without its graph: ``read_disassembly`` reads that).

    part_names : stored part names, canonical order (None where a part was deleted);
    poses : (4, 4) each, assembly frame
    """

    id: int
    key: str
    content: str
    part_names: list[str | None]
    poses: list[np.ndarray]
    params: dict
    stats: dict
    n_stances: int
    n_nodes: int
    n_edges: int
    build_seconds: float
    gripper_name: str = ""  # the gripper whose grasps its removals use
    gripper_digest: str = ""

    @property
    def whole(self) -> bool:
        """Every part it was built for is still stored (a rebuilt part removes its rows)."""
        return all(n is not None for n in self.part_names)


def write_disassembly(session: Session, rows: DisassemblyRows, gripper_id: int) -> int:
    """Insert one assembly's rows (inside a transaction), replacing any with the same
    content for the same gripper (an older build of the same assembly; another
    gripper's graph stays). Returns its id.

    Long on purpose: one bulk insert per table (parts, stances, nodes, edges, removals),
    each needing the ids of the one before, inside the caller's transaction."""
    for old in session.scalars(
        select(m.Disassembly.id).where(
            ((m.Disassembly.content == rows.content) & (m.Disassembly.gripper_id == gripper_id))
            | (m.Disassembly.key == rows.key)
        )
    ).all():
        delete_disassembly(session, old)
    ids = {}
    for name in set(rows.part_names):
        pid = session.scalar(select(m.Part.id).where(m.Part.name == name))
        if pid is None:
            raise NotFoundError(f"no part {name!r} in the database for the disassembly")
        ids[name] = pid
    dis = m.Disassembly(
        key=rows.key,
        content=rows.content,
        gripper_id=gripper_id,
        n_parts=len(rows.part_names),
        params_json=json.dumps(rows.params, sort_keys=True),
        stats_json=json.dumps(rows.stats, sort_keys=True),
        n_stances=len(rows.stances),
        n_nodes=len(rows.nodes),
        n_edges=len(rows.edges),
        build_seconds=float(rows.build_seconds),
    )
    session.add(dis)
    session.flush()
    did = dis.id
    session.execute(
        insert(m.DisassemblyPart),
        [
            dict(disassembly_id=did, idx=i, part_id=ids[n], assembled=pack(T, F8))
            for i, (n, T) in enumerate(zip(rows.part_names, rows.poses, strict=True))
        ],
    )
    stance_id = {}
    for k, st in enumerate(rows.stances):
        row = m.DisassemblyStance(
            disassembly_id=did,
            idx=k,
            number=st.idx,
            part_idx=st.part,
            placement_idx=st.placement,
            frame=pack(st.frame, F8),
            status=str(st.status),
            reason=st.reason,
            score=float(st.score),
            bases_json=json.dumps([[int(j), int(p)] for j, p in st.bases]),
            rests_json=json.dumps([[int(j) for j in r] for r in st.rests_on]),
            searched=int(st.searched),
        )
        session.add(row)
        session.flush()
        stance_id[st.idx] = row.id
    if rows.nodes:
        session.execute(
            insert(m.DisassemblyNode),
            [
                dict(
                    stance_id=stance_id[n.stance],
                    mask=format(n.mask, "x"),
                    n_parts=bin(n.mask).count("1"),
                    stands=int(n.stands),
                    reason=n.reason,
                    expanded=int(n.expanded),
                    base=int(n.base),
                    complete=int(n.complete),
                )
                for n in rows.nodes
            ],
        )
    node_id = {
        (sid, int(mask, 16)): nid
        for nid, sid, mask in session.execute(
            select(m.DisassemblyNode.id, m.DisassemblyNode.stance_id, m.DisassemblyNode.mask).where(
                m.DisassemblyNode.stance_id.in_(list(stance_id.values()))
            )
        ).all()
    }
    if rows.edges:
        session.execute(
            insert(m.DisassemblyEdge),
            [
                dict(
                    node_id=node_id[(stance_id[e.stance], e.parent)],
                    part_idx=e.part,
                    child_id=node_id[(stance_id[e.stance], e.parent & ~(1 << e.part))],
                    status=str(e.status),
                    kind=e.kind,
                    reason=e.reason,
                    score=float(e.score),
                )
                for e in rows.edges
            ],
        )
        edge_id = {
            (nid, part): eid
            for eid, nid, part in session.execute(
                select(m.DisassemblyEdge.id, m.DisassemblyEdge.node_id, m.DisassemblyEdge.part_idx)
                .join(m.DisassemblyNode, m.DisassemblyNode.id == m.DisassemblyEdge.node_id)
                .where(m.DisassemblyNode.stance_id.in_(list(stance_id.values())))
            ).all()
        }
        removals = [
            dict(
                edge_id=edge_id[(node_id[(stance_id[e.stance], e.parent)], e.part)],
                rank=k,
                dir_x=float(r.direction[0]),
                dir_y=float(r.direction[1]),
                dir_z=float(r.direction[2]),
                retract_distance=float(r.retract_distance),
                n_grasps=len(r.grasps),
                grasps=pack(np.asarray(r.grasps, dtype=np.int64), I4),
            )
            for e in rows.edges
            for k, r in enumerate(e.removals)
        ]
        if removals:
            session.execute(insert(m.DisassemblyRemoval), removals)
    return did


def delete_disassembly(session: Session, disassembly_id: int) -> None:
    session.execute(delete(m.Disassembly).where(m.Disassembly.id == disassembly_id))


def _record(session: Session, row: m.Disassembly) -> DisassemblyRecord:
    parts = session.execute(
        select(m.DisassemblyPart.idx, m.Part.name, m.DisassemblyPart.assembled)
        .join(m.Part, m.Part.id == m.DisassemblyPart.part_id)
        .where(m.DisassemblyPart.disassembly_id == row.id)
        .order_by(m.DisassemblyPart.idx)
    ).all()
    names: list[str | None] = [None] * row.n_parts
    poses = [np.full((4, 4), np.nan) for _ in range(row.n_parts)]
    for idx, name, blob in parts:
        names[idx], poses[idx] = name, unpack(blob, F8, (4, 4))
    gname, gdigest = session.execute(
        select(m.Gripper.name, m.Gripper.digest).where(m.Gripper.id == row.gripper_id)
    ).one()
    return DisassemblyRecord(
        id=row.id,
        key=row.key,
        content=row.content,
        part_names=names,
        poses=poses,
        params=json.loads(row.params_json),
        stats=json.loads(row.stats_json),
        n_stances=row.n_stances,
        n_nodes=row.n_nodes,
        n_edges=row.n_edges,
        build_seconds=row.build_seconds,
        gripper_name=gname,
        gripper_digest=gdigest,
    )


def find_disassembly(session: Session, key: str) -> DisassemblyRecord | None:
    """The stored disassembly with this key whose parts are all still stored, or None."""
    row = session.scalar(select(m.Disassembly).where(m.Disassembly.key == key))
    if row is None:
        return None
    rec = _record(session, row)
    return rec if rec.whole else None


def disassemblies_by_content(session: Session, content: str) -> list[DisassemblyRecord]:
    """The stored disassemblies of an assembly (any build of it), newest first."""
    rows = session.scalars(
        select(m.Disassembly)
        .where(m.Disassembly.content == content)
        .order_by(m.Disassembly.id.desc())
    ).all()
    return [_record(session, r) for r in rows]


def list_disassemblies(session: Session) -> list[DisassemblyRecord]:
    rows = session.scalars(select(m.Disassembly).order_by(m.Disassembly.id)).all()
    return [_record(session, r) for r in rows]


def read_disassembly(session: Session, rec: DisassemblyRecord) -> DisassemblyRows:
    """The stances (in the order to try them), nodes, edges and removals of a record."""
    S = m.DisassemblyStance
    srows = session.execute(
        select(
            S.id, S.number, S.part_idx, S.placement_idx, S.frame, S.status, S.reason, S.score,
            S.bases_json, S.searched, S.rests_json,
        ).where(S.disassembly_id == rec.id).order_by(S.idx)
    ).all()  # fmt: skip
    number = {sid: num for sid, num, *_ in srows}
    stances = [
        StanceRow(
            idx=num,
            part=part,
            placement=pl,
            frame=unpack(frame, F8, (4, 4)),
            status=CandidateStatus(status),
            reason=reason,
            score=score,
            bases=[(int(j), int(p)) for j, p in json.loads(bases)],
            searched=bool(searched),
            rests_on=json.loads(rests),
        )
        for _, num, part, pl, frame, status, reason, score, bases, searched, rests in srows
    ]
    N = m.DisassemblyNode
    nrows = session.execute(
        select(N.id, N.stance_id, N.mask, N.stands, N.reason, N.expanded, N.base, N.complete)
        .where(N.stance_id.in_(list(number)))
        .order_by(N.id)
    ).all()
    masks = {nid: (sid, int(mask, 16)) for nid, sid, mask, *_ in nrows}
    nodes = [
        NodeRow(number[sid], int(mask, 16), bool(st), reason, bool(ex), bool(base), bool(comp))
        for _, sid, mask, st, reason, ex, base, comp in nrows
    ]
    E = m.DisassemblyEdge
    erows = session.execute(
        select(E.id, E.node_id, E.part_idx, E.status, E.kind, E.reason, E.score)
        .join(N, N.id == E.node_id)
        .where(N.stance_id.in_(list(number)))
        .order_by(E.id)
    ).all()
    R = m.DisassemblyRemoval
    rem: dict[int, list[RemovalRow]] = {}
    if erows:
        for eid, _rank, dx, dy, dz, dist, n, blob in session.execute(
            select(R.edge_id, R.rank, R.dir_x, R.dir_y, R.dir_z, R.retract_distance,
                   R.n_grasps, R.grasps)
            .join(E, E.id == R.edge_id)
            .join(N, N.id == E.node_id)
            .where(N.stance_id.in_(list(number)))
            .order_by(R.edge_id, R.rank)
        ).all():  # fmt: skip
            grasps = unpack(blob, I4, (n,)).astype(np.int64)
            rem.setdefault(eid, []).append(RemovalRow(np.array([dx, dy, dz]), dist, grasps))
    edges = []
    for eid, nid, part, status, kind, reason, score in erows:
        sid, mask = masks[nid]
        edges.append(
            EdgeRow(
                number[sid], mask, part, CandidateStatus(status), reason, kind, score,
                rem.get(eid, []),
            )
        )  # fmt: skip
    return DisassemblyRows(
        key=rec.key,
        content=rec.content,
        part_names=[n or "?" for n in rec.part_names],
        poses=rec.poses,
        gripper_digest="",
        params=rec.params,
        stances=stances,
        nodes=nodes,
        edges=edges,
        stats=rec.stats,
        build_seconds=rec.build_seconds,
    )
