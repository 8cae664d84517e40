"""Summaries of what is stored, as plain dicts (the CLI formats them)."""

from __future__ import annotations

import numpy as np

from graspdb.store import (
    Database,
    get_grasp_set,
    get_part,
    list_parts,
    read_grasps,
    read_pieces,
    read_placements,
)


def parts_summary(db: Database) -> list[dict]:
    """One dict per stored part: name, sha256, counts, build time; ``grippers``: for each
    gripper it has grasps for, their count and build time (in build order)."""
    with db.session() as s:
        return [
            dict(
                name=p.name,
                sha256=p.geometry_sha256,
                placements=p.n_placements,
                build_seconds=round(p.build_seconds, 3),
                grippers=[
                    dict(
                        name=g.gripper_name,
                        grasps=g.n_grasps,
                        build_seconds=round(g.build_seconds, 3),
                    )
                    for g in p.grasp_sets
                ],
            )
            for p in list_parts(s)
        ]


def part_detail(
    db: Database, key: str, include_all: bool = False, gripper: str | None = None
) -> dict:
    """A part's record with its grasps for ``gripper`` (a name; None: the first it was
    built for); with ``include_all`` every grasp and placement too."""
    with db.session() as s:
        p = get_part(s, key)
        pieces = read_pieces(s, p.id)
        gs = get_grasp_set(p, gripper) if (gripper or p.grasp_sets) else None
        grasps = read_grasps(s, gs.id if gs else -1)  # no set: no grasps
        placements = read_placements(s, p.id, grasps)
    out = dict(
        name=p.name,
        sha256=p.geometry_sha256,
        file_sha256=p.file_sha256,
        source=p.source_name,
        scale=p.scale,
        vertices=len(p.vertices),
        faces=len(p.faces),
        extents=(p.vertices.max(0) - p.vertices.min(0)).round(6).tolist(),
        volume=p.volume,
        com=p.com.round(6).tolist(),
        convex_pieces=len(pieces),
        # how far the collision geometry departs from the mesh [m] (None: stored before)
        pieces=dict(method=p.pieces_method, excess=p.pieces_excess, deficit=p.pieces_deficit),
        gripper=gs.gripper_name if gs else None,
        grippers=[dict(name=g.gripper_name, grasps=g.n_grasps) for g in p.grasp_sets],
        params=gs.params if gs else p.params,
        repaired=p.repaired,
        repair=p.repair,  # RepairReport.to_dict(), None if stored before it was kept
        build_seconds=round(p.build_seconds, 3),
        grasps_build_seconds=round(gs.build_seconds, 3) if gs else None,
        grasps=len(grasps),
        quality=dict(
            best=float(grasps.quality.max()) if len(grasps) else None,
            median=float(np.median(grasps.quality)) if len(grasps) else None,
        ),
        placements=[_placement(placements, grasps, k) for k in range(len(placements))],
    )
    if include_all:
        out["all_grasps"] = [
            dict(
                id=int(grasps.ids[i]),
                p0=grasps.p0[i].tolist(),
                p1=grasps.p1[i].tolist(),
                hand_in_part=grasps.hand_in_part[i].tolist(),
                width=float(grasps.width[i]),
                quality=float(grasps.quality[i]),
            )
            for i in range(len(grasps))
        ]
    return out


def _placement(placements, grasps, k: int) -> dict:
    """One placement, the same shape with or without ``--all``: where the part rests
    (part_in_table, 4x4), how stably (margin [m]) and which grasps clear the table there."""
    ids = grasps.ids[placements.grasps[k]].tolist()
    return dict(
        idx=k,
        part_in_table=placements.part_in_table[k].round(9).tolist(),
        margin=float(placements.margin[k]),
        grasps=len(ids),
        grasp_ids=ids,
    )


def pair_detail(db: Database, key: str, gripper: str | None = None) -> dict:
    """A stored pair ``'A+B'``: its candidates (accepted and rejected, with reasons) for
    ``gripper`` (a name; None: the first stored)."""
    from graspdb.errors import NotFoundError
    from graspdb.store import get_assembly, read_candidates

    a, sep, b = key.partition("+")
    if not sep or not a or not b:
        raise NotFoundError(f"a pair is named 'PART_A+PART_B', got {key!r}")
    with db.session() as s:
        pa, pb = get_part(s, a), get_part(s, b)
        asm = get_assembly(s, pa.name, pb.name, gripper)
        cands = read_candidates(s, asm.id)
    names = {"A": pa.name, "B": pb.name}
    rows = []
    for i, c in enumerate(cands):
        rows.append(
            dict(
                idx=i,
                base=names[c.base],
                placement=c.placement_idx,
                status=c.status,
                reason=c.reason,
                direction=np.round(c.direction, 4).tolist(),
                retract_distance=round(float(c.retract_distance), 4),
                score=round(c.score, 3),
                other_grasps=len(c.other_grasps),
                base_grasps=len(c.base_grasps),
            )
        )
    return dict(
        part_a=pa.name,
        part_b=pb.name,
        gripper=asm.gripper_name,
        relative=asm.relative.round(9).tolist(),
        penetration_mm=round(asm.penetration * 1e3, 3),
        build_seconds=round(asm.build_seconds, 3),
        accepted=sum(r["status"] == "ok" for r in rows),
        rejected=sum(r["status"] != "ok" for r in rows),
        candidates=rows,
    )


def pairs_summary(db: Database) -> list[dict]:
    from graspdb.store import list_assemblies

    with db.session() as s:
        return [
            dict(
                pair=f"{r.part_a}+{r.part_b}",
                gripper=r.gripper_name,
                accepted=r.n_accepted,
                rejected=r.n_candidates - r.n_accepted,
                build_seconds=round(r.build_seconds, 3),
            )
            for r in list_assemblies(s)
        ]
