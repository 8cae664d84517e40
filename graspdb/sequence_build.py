"""What a ``graspdb-task/2`` task needs: its parts and its disassembly graph.

Like ``build.build_task`` for a pair: every mesh is loaded and validated, and the
assembled poses checked (no interpenetration, every part touching another), before
anything is written; then the parts that are missing or changed are built (one
transaction each), then the assembly's stances and disassembly graph
(:mod:`graspdb.disassembly`) in one transaction, unless the same key is stored.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from sqlalchemy import select

from graspdb.assembled import check_assembly, content_key
from graspdb.build import BuildParams, BuildReport, Progress, build_key, build_parts
from graspdb.disassembly import DisassemblyParams, disassembly_key, disassembly_rows
from graspdb.errors import BuildError
from graspdb.gripper import Gripper, panda_hand
from graspdb.parts import Part, decomposition, load_part
from graspdb.removal import SeqPart
from graspdb.standing import fill
from graspdb.store import Database
from graspdb.store.records import CandidateStatus, DisassemblyRows


@dataclass(frozen=True)
class DisassemblyReport:
    """What happened to an assembly's graph: status 'built', 'rebuilt' or 'unchanged'.

    stances : usable stances (of all found);  searched : stances whose graph was built
    nodes, edges : sub-assemblies reached, removals checked (rejected: how many of them)
    sequences : stances in which some disassembly sequence was found
    why : when there is none, why (the first usable stance's first rejection)
    """

    parts: list[str]
    status: str
    stances: int
    all_stances: int
    searched: int
    nodes: int
    edges: int
    rejected: int
    sequences: int
    seconds: float
    why: str = ""


@dataclass(frozen=True)
class SequenceBuildReport:
    parts: list[BuildReport]
    disassembly: DisassemblyReport


def _report(rows: DisassemblyRows, status: str, seconds: float) -> DisassemblyReport:
    labels = [f"{n}#{k}" for k, n in enumerate(rows.part_names)]
    full = (1 << len(rows.part_names)) - 1
    roots = {n.stance: n for n in rows.nodes if n.mask == full}
    seqs = sum(1 for n in roots.values() if n.complete)
    why = ""
    if not seqs:
        usable = [s for s in rows.stances if s.status is CandidateStatus.OK]
        if not usable:
            why = fill(rows.stances[0].reason, labels) if rows.stances else "no stance"
        else:
            bad = [e for e in rows.edges if e.stance == usable[0].idx and e.reason]
            why = fill(bad[0].reason, labels) if bad else "the search's budget ran out"
    return DisassemblyReport(
        parts=list(rows.part_names),
        status=status,
        stances=sum(s.status is CandidateStatus.OK for s in rows.stances),
        all_stances=len(rows.stances),
        searched=sum(s.searched for s in rows.stances),
        nodes=len(rows.nodes),
        edges=len(rows.edges),
        rejected=sum(e.status is not CandidateStatus.OK for e in rows.edges),
        sequences=seqs,
        seconds=seconds,
        why=why,
    )


def build_sequence_task(
    db: Database,
    task,
    params: BuildParams | None = None,
    *,
    force: bool = False,
    progress: Progress | None = None,
    on_report: Callable[[BuildReport], None] | None = None,
    max_repair: float | None = None,
    dis_params: DisassemblyParams | None = None,
    gripper: Gripper | None = None,
) -> SequenceBuildReport:
    """Build the parts of a format-2 task (named by their mesh file stems, or reusing a
    stored part with the same geometry) and its disassembly graph (module doc)."""
    from graspdb.store import (
        find_disassembly,
        get_part,
        part_by_geometry,
        read_disassembly,
        read_grasps,
        read_pieces,
        read_placements,
        write_disassembly,
    )
    from graspdb.store import models as m

    params = params or BuildParams()
    dis_params = dis_params or DisassemblyParams()
    gripper = gripper or panda_hand()
    loaded: dict[Path, Part] = {}
    for tp in task.parts:
        if tp.mesh not in loaded:
            loaded[tp.mesh] = load_part(tp.mesh, max_repair=max_repair)
    # one stored part per distinct geometry
    names: dict[str, str] = {}  # geometry -> stored name
    todo, fresh, pieces, excess = [], {}, {}, {}
    for path, part in loaded.items():
        sha = part.geometry_sha256
        if sha in names:
            continue
        with db.session() as s:
            stored = part_by_geometry(s, sha)
            kept = stored is not None and (
                stored.name != part.name
                or (stored.build_key == build_key(part, gripper, params) and not force)
            )
            if kept:
                pieces[sha] = read_pieces(s, stored.id)
                excess[sha] = stored.pieces_excess or 0.0
        name = stored.name if stored is not None and stored.name != part.name else part.name
        if name in names.values():
            other = next(p for p in loaded.values() if names.get(p.geometry_sha256) == name)
            raise BuildError(
                f"two different meshes would both be stored as part {name!r} "
                f"({other.source_name} and {path.name}): rename one of the files"
            )
        names[sha] = name
        if stored is not None and stored.name != part.name:
            continue  # the same shape under another name: reuse it
        todo.append(part)
        if not kept:
            fresh[part.name] = decomposition(
                part, seed=params.seed, threshold=params.coacd_threshold
            )
            pieces[sha] = fresh[part.name].pieces
            excess[sha] = fresh[part.name].excess
    shas = [loaded[tp.mesh].geometry_sha256 for tp in task.parts]
    poses = [task.assembled[tp.name] for tp in task.parts]
    # Refuse interpenetrating or floating parts before anything is written.
    check_assembly(
        [tp.name for tp in task.parts],
        [pieces[s] for s in shas],
        poses,
        [excess[s] for s in shas],
        dis_params,
    )
    reports = build_parts(
        db,
        todo,
        params,
        gripper=gripper,
        force=force,
        progress=progress,
        on_report=on_report,
        pieces=fresh,
    )
    seq = []
    with db.session() as s:
        cache: dict[str, SeqPart] = {}
        for sha in shas:
            if sha not in cache:
                rec = get_part(s, names[sha])
                g = read_grasps(s, rec.id)
                cache[sha] = SeqPart(rec, g, read_placements(s, rec.id, g), read_pieces(s, rec.id))
            seq.append(cache[sha])
        key = disassembly_key(
            shas, [p.record.build_key for p in seq], poses, gripper.digest(), dis_params
        )
        old = find_disassembly(s, key)
        if old is not None and not force:
            rows = read_disassembly(s, old)
            return SequenceBuildReport(reports, _report(rows, "unchanged", 0.0))
        content = content_key(shas, poses)
        had = s.scalar(select(m.Disassembly.id).where(m.Disassembly.content == content))
        gid = s.scalar(select(m.Gripper.id).where(m.Gripper.digest == gripper.digest()))
    rows = disassembly_rows(seq, poses, gripper, dis_params)
    with db.transaction() as s:
        write_disassembly(s, rows, gid)
    status = "rebuilt" if had is not None else "built"
    return SequenceBuildReport(reports, _report(rows, status, rows.build_seconds))


def stored_parts(db: Database, task) -> tuple[list[SeqPart], list]:
    """The stored parts of a format-2 task as the builder sees them (found by the
    geometry of their meshes), in the task's order, with their assembled poses."""
    from graspdb.errors import NotFoundError
    from graspdb.store import part_by_geometry, read_grasps, read_pieces, read_placements

    out, cache = [], {}
    with db.session() as s:
        for tp in task.parts:
            if tp.mesh not in cache:
                rec = part_by_geometry(s, load_part(tp.mesh).geometry_sha256)
                if rec is None:
                    raise NotFoundError(
                        f"part {tp.name} ({tp.mesh.name}) is not in the database",
                        command=["build", "--task", task.source],
                    )
                g = read_grasps(s, rec.id)
                cache[tp.mesh] = SeqPart(
                    rec, g, read_placements(s, rec.id, g), read_pieces(s, rec.id)
                )
            out.append(cache[tp.mesh])
    return out, [task.assembled[tp.name] for tp in task.parts]
