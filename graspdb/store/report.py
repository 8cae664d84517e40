"""Summaries of what is stored, as plain dicts (the CLI formats them)."""

from __future__ import annotations

import numpy as np

from graspdb.errors import NotFoundError, choices
from graspdb.parts.task import Task
from graspdb.sequences.assembled import canonical_order, content_key
from graspdb.sequences.standing import fill, members
from graspdb.store import (
    Database,
    disassemblies_by_content,
    get_assembly,
    get_grasp_set,
    get_part,
    list_assemblies,
    list_disassemblies,
    list_parts,
    part_by_file,
    part_by_geometry,
    read_candidates,
    read_disassembly,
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
    a, sep, b = key.partition("+")
    if not sep or not a or not b:
        raise NotFoundError(f"a pair is named 'PART_A+PART_B', got {key!r}")
    with db.session() as s:
        pa, pb = get_part(s, a), get_part(s, b)
        asm = get_assembly(s, pa.name, pb.name, gripper)
        cands = read_candidates(s, asm.id)
    names = {"A": pa.name, "B": pb.name}
    if pa.name == pb.name:  # two copies of one part: say which copy is the base
        names = {r: f"{pa.name} ({r})" for r in names}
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


# ------------------------------------------------------------------ disassemblies


def disassemblies_summary(db: Database) -> list[dict]:
    """One dict per stored disassembly: its parts, counts, whether a sequence exists."""
    with db.session() as s:
        recs = list_disassemblies(s)
    return [
        dict(
            parts="+".join(n or "?" for n in r.part_names),
            key=r.key,
            stances=r.n_stances,
            nodes=r.n_nodes,
            removals=r.n_edges,
            checks=r.stats.get("checks"),
            build_seconds=round(r.build_seconds, 3),
        )
        for r in recs
    ]


def _task_labels(db: Database, task: Task):
    """(content key, labels by canonical index) of a task's assembly."""
    # trimesh-heavy (the mesh reader): only to find a task file's parts by their meshes
    from graspdb.parts.part import file_sha256, load_part

    shas = []
    with db.session() as s:
        for tp in task.parts:
            rec = part_by_file(s, file_sha256(tp.mesh))
            if rec is None:
                rec = part_by_geometry(
                    s, load_part(tp.mesh, max_repair=float("inf")).geometry_sha256
                )
            if rec is None:
                raise NotFoundError(
                    f"part {tp.name} ({tp.mesh.name}) is not in the database",
                    command=["build", "--task", task.source],
                )
            shas.append(rec.geometry_sha256)
    poses = [task.assembled[tp.name] for tp in task.parts]
    order = canonical_order(shas, poses)
    screws = [task.screws.get(tp.name) for tp in task.parts] if task.screws else None
    return content_key(shas, poses, screws), [task.parts[i].name for i in order]


def disassembly_detail(db: Database, key: str | Task, gripper: str | None = None) -> dict:
    """A stored disassembly graph, named by its graspdb-task/2 task (read by the caller: its
    parts are named as in the task) or by its parts' stored names joined by '+' in any
    order (then part i of the canonical order is 'name#i'), for ``gripper`` (a name or
    digest; None: the one built last): every stance, sub-assembly and removal, with the
    reasons.

    Long on purpose: one document, its sections built in the order they are shown;
    the rows of each come from the store's records as they are."""
    labels = None
    with db.session() as s:
        if isinstance(key, Task):
            content, labels = _task_labels(db, key)
            recs = disassemblies_by_content(s, content)
            what = f"the assembly of {key.source}"
            key = key.source
        else:
            names = sorted(key.split("+"))
            recs = [
                r
                for r in reversed(list_disassemblies(s))  # built last first
                if sorted(n or "?" for n in r.part_names) == names
            ]
            what = f"{key!r}"
        if not recs:
            stored = ["+".join(n or "?" for n in r.part_names) for r in list_disassemblies(s)]
            raise NotFoundError(
                f"no disassembly of {what} in the database; stored: {choices(stored)}"
            )
        grippers = sorted({r.gripper_name for r in recs})
        if gripper is not None:
            recs = [r for r in recs if gripper in (r.gripper_name, r.gripper_digest)]
            if not recs:
                raise NotFoundError(
                    f"no disassembly of {what} for gripper {gripper!r}; stored for "
                    f"{choices(grippers)} (a task's graph is built for its robot's gripper: "
                    "graspdb build --task TASK.toml)"
                )
        else:
            recs = [r for r in recs if r.gripper_name == recs[0].gripper_name]
        if len({r.content for r in recs}) > 1:
            raise NotFoundError(
                f"{len(recs)} stored disassemblies of {key!r} (the same parts at other "
                "assembled poses): name it by its task file instead (graspdb show TASK.toml)"
            )
        rec = recs[0]
        rows = read_disassembly(s, rec)
    if labels is None:
        labels = [f"{n}#{k}" for k, n in enumerate(rows.part_names)]
    full = (1 << len(labels)) - 1
    nodes = {(n.stance, n.mask): n for n in rows.nodes}
    out_edges: dict[tuple[int, int], list] = {}
    for e in rows.edges:
        out_edges.setdefault((e.stance, e.parent), []).append(e)
    per = {st["stance"]: st for st in rec.stats.get("stances", [])}

    def names(mask: int) -> list[str]:
        return [labels[i] for i in members(mask)]

    stances = []
    for st in rows.stances:
        ns = sorted(
            (n for n in rows.nodes if n.stance == st.idx),
            key=lambda n: (-bin(n.mask).count("1"), n.mask),
        )
        stances.append(
            dict(
                stance=st.idx,
                up=np.round(st.frame[2, :3], 4).tolist(),
                status=str(st.status),
                reason=fill(st.reason, labels),
                searched=st.searched,
                bases=[labels[j] for j, _ in st.bases],
                rests_on={
                    labels[i]: [labels[j] if j >= 0 else "the table" for j in r]
                    for i, r in enumerate(st.rests_on)
                },
                sequence=bool(nodes.get((st.idx, full)) and nodes[(st.idx, full)].complete),
                search=per.get(st.idx),
                nodes=[
                    dict(
                        parts=names(n.mask),
                        mask=format(n.mask, "x"),
                        stands=n.stands,
                        reason=fill(n.reason, labels),
                        expanded=n.expanded,
                        base=n.base,
                        complete=n.complete,
                        removals=[
                            dict(
                                part=labels[e.part],
                                status=str(e.status),
                                kind=e.kind,
                                reason=fill(e.reason, labels),
                                score=round(e.score, 3),
                                leaves=names(e.parent & ~(1 << e.part)),
                                directions=[
                                    dict(
                                        direction=np.round(r.direction, 3).tolist(),
                                        retract_distance=round(float(r.retract_distance), 4),
                                        grasps=len(r.grasps),
                                    )
                                    for r in e.removals
                                ],
                            )
                            for e in out_edges.get((st.idx, n.mask), [])
                        ],
                    )
                    for n in ns
                ],
            )
        )
    return dict(
        parts=labels,
        stored=list(rows.part_names),
        gripper=rec.gripper_name,
        grippers=grippers,
        key=rec.key,
        build_seconds=round(rec.build_seconds, 3),
        checks=rec.stats.get("checks"),
        nodes=rec.n_nodes,
        removals=rec.n_edges,
        rejected=sum(str(e.status) != "ok" for e in rows.edges),
        stances=stances,
    )
