"""Summaries of what is stored, as plain dicts (the CLI formats them)."""

from __future__ import annotations

import numpy as np

from graspdb.store import Database, get_part, list_parts, read_grasps, read_pieces, read_placements


def parts_summary(db: Database) -> list[dict]:
    """One dict per stored part: name, sha256, counts, build time."""
    with db.session() as s:
        return [
            dict(
                name=p.name,
                sha256=p.geometry_sha256,
                grasps=p.n_grasps,
                placements=p.n_placements,
                build_seconds=round(p.build_seconds, 3),
                gripper=p.gripper_name,
            )
            for p in list_parts(s)
        ]


def part_detail(db: Database, key: str, include_all: bool = False) -> dict:
    """A part's record; with ``include_all`` every grasp and placement too."""
    with db.session() as s:
        p = get_part(s, key)
        pieces = read_pieces(s, p.id)
        grasps = read_grasps(s, p.id)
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
        gripper=p.gripper_name,
        params=p.params,
        repaired=p.repaired,
        build_seconds=round(p.build_seconds, 3),
        grasps=len(grasps),
        quality=dict(
            best=float(grasps.quality.max()) if len(grasps) else None,
            median=float(np.median(grasps.quality)) if len(grasps) else None,
        ),
        placements=[
            dict(idx=k, margin=float(placements.margin[k]), grasps=len(placements.grasps[k]))
            for k in range(len(placements))
        ],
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
        out["placements"] = [
            dict(
                idx=k,
                part_in_table=placements.part_in_table[k].tolist(),
                margin=float(placements.margin[k]),
                grasp_ids=grasps.ids[placements.grasps[k]].tolist(),
            )
            for k in range(len(placements))
        ]
    return out
