"""What a ``graspdb-task/2`` task needs: its parts and its disassembly graph.

Like the tasks of a pair (``graspdb.build.taskbuild``): every mesh is loaded and validated,
and the assembled poses checked (no interpenetration, every part touching another),
before anything is written (:func:`sequence_request`). Its parts are then built with
the other items of the build (``graspdb.build.builder.build``: for one gripper, missing or
changed ones only), and after them each assembly's stances and disassembly graph
(:mod:`graspdb.sequences.disassembly`) in one transaction (:func:`build_disassemblies`), from
the parts' stored rows and their grasps for the build's gripper, unless the same key
is stored. The key covers the grasps' build keys and the gripper: a graph is per
gripper, like a pair.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from sqlalchemy import select

from graspdb import tolerances as tol
from graspdb.build.pairside import grasp_set_for
from graspdb.build.partrows import BuildParams, pieces_current
from graspdb.build.partsource import check_one_mesh_per_name, stored_part
from graspdb.errors import NotFoundError
from graspdb.geometry.decompose import Decomposition
from graspdb.grippers.gripper import DEFAULT_GRIPPER, Gripper
from graspdb.parts.part import Part, decomposition, load_part
from graspdb.parts.task import Task
from graspdb.sequences.assembled import DisassemblyParams, check_assembly, content_key
from graspdb.sequences.disassembly import disassembly_key, disassembly_rows
from graspdb.sequences.removal import SeqPart
from graspdb.sequences.standing import fill
from graspdb.store import (
    Database,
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
from graspdb.store.records import CandidateStatus
from graspdb.store.rows import DisassemblyRows


@dataclass(frozen=True)
class DisassemblyReport:
    """What happened to an assembly's graph: status 'built', 'rebuilt' or 'unchanged'.

    stances : usable stances (of all found);  searched : stances whose graph was built
    nodes, edges : sub-assemblies reached, removals checked (rejected: how many of them)
    sequences : stances in which some disassembly sequence was found
    why : when there is none, why (the first usable stance's first rejection)
    gripper : whose grasps the graph's removals use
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
    gripper: str = ""
    # what was taken as contact (CAD_CONTACT_TOL), one line each, as a pair's report
    contacts: tuple[str, ...] = ()


@dataclass(frozen=True)
class SequenceBuildReport:
    parts: list
    disassembly: DisassemblyReport


def table_contacts(rows: DisassemblyRows, vertices: Sequence[np.ndarray]) -> list[str]:
    """What the usable stances take as contact with the table: per part whose lowest
    point is below the table top in some (by more than CAD_CONTACT_RESOLUTION; the stances
    allow ASSEMBLY_TABLE_TOL), the deepest, one line each. vertices : (n, 3) per part of
    ``rows`` (its canonical order), part frame [m]."""
    deepest: dict[int, tuple[float, int]] = {}
    for st in rows.stances:
        if st.status is not CandidateStatus.OK:
            continue
        for i, (T, V) in enumerate(zip(rows.poses, vertices, strict=True)):
            W = np.asarray(st.frame, dtype=np.float64) @ np.asarray(T, dtype=np.float64)
            below = -float((np.asarray(V, dtype=np.float64) @ W[2, :3]).min() + W[2, 3])
            if below > tol.CAD_CONTACT_RESOLUTION and below > deepest.get(i, (0.0, 0))[0]:
                deepest[i] = (below, st.idx)
    return [
        f"{rows.part_names[i]}#{i}: {d * 1e3:.2f} mm below the table taken as contact "
        f"(in stance {k}; planned at the pose as given)"
        for i, (d, k) in sorted(deepest.items())
    ]


def _report(
    rows: DisassemblyRows,
    status: str,
    seconds: float,
    gripper: str,
    contacts: Sequence[str] = (),
) -> DisassemblyReport:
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
        gripper=gripper,
        contacts=tuple(contacts),
    )


@dataclass
class SequenceRequest:
    """The assemblies of format-2 tasks to build once their parts are: per task, the
    geometry of each of its parts (task order) and their assembled poses; ``names``: the
    stored name of each geometry."""

    tasks: list[Task] = field(default_factory=list)
    geometry: list[list[str]] = field(default_factory=list)
    poses: list[list[np.ndarray]] = field(default_factory=list)
    names: dict[str, str] = field(default_factory=dict)
    contacts: list[list[str]] = field(default_factory=list)  # per task: parts in contact
    screws: list[list] = field(default_factory=list)  # per task: each part's Screw or None


def sequence_request(
    db: Database,
    tasks: Sequence[Task],
    params: BuildParams | None = None,
    *,
    force: bool = False,
    max_repair: float | None = None,
    dis_params: DisassemblyParams | None = None,
) -> tuple[list[Part], dict[str, Decomposition], SequenceRequest]:
    """What format-2 tasks need: (parts to build, decompositions computed here, the
    assemblies to build after them). Parts are named by their mesh file stems, or reuse
    a stored part with the same geometry (built as stored, for this build's gripper).
    Raises TaskError, MeshError, PoseError and BuildError (two meshes under one name,
    interpenetrating or floating parts), all before anything is written."""
    params = params or BuildParams()
    dis_params = dis_params or DisassemblyParams()
    loaded: dict[Path, Part] = {}
    parts: list[Part] = []
    fresh: dict[str, Decomposition] = {}
    pieces: dict[str, list] = {}  # geometry -> pieces
    excess: dict[str, float] = {}
    req = SequenceRequest()
    for task in tasks:
        for tp in task.parts:
            if tp.mesh not in loaded:
                loaded[tp.mesh] = load_part(tp.mesh, max_repair=max_repair)
            part = loaded[tp.mesh]
            sha = part.geometry_sha256
            if sha in req.names:
                continue
            with db.session() as s:
                stored = part_by_geometry(s, sha)
                other = stored is not None and stored.name != part.name
                kept = other or pieces_current(stored, part, params, force)
                if kept:
                    pieces[sha] = read_pieces(s, stored.id)
                    excess[sha] = stored.pieces_excess or 0.0
                if other:  # the same shape under another name: reuse it, as stored
                    part = stored_part(s, stored)
            check_one_mesh_per_name([*parts, part], "rename one of the files")
            req.names[sha] = part.name
            parts.append(part)
            if not kept:
                fresh[part.name] = decomposition(
                    part, seed=params.seed, threshold=params.coacd_threshold
                )
                pieces[sha], excess[sha] = fresh[part.name].pieces, fresh[part.name].excess
        shas = [loaded[tp.mesh].geometry_sha256 for tp in task.parts]
        poses = [task.assembled[tp.name] for tp in task.parts]
        screws = [task.screws.get(tp.name) for tp in task.parts]
        # Refuse interpenetrating or floating parts before anything is written.
        notes = check_assembly(
            [tp.name for tp in task.parts],
            [pieces[s] for s in shas],
            poses,
            [excess[s] for s in shas],
            dis_params,
            meshes=[(loaded[tp.mesh].vertices, loaded[tp.mesh].faces) for tp in task.parts],
            screws=screws,
        )
        req.tasks.append(task)
        req.screws.append(screws)
        req.geometry.append(shas)
        req.poses.append(poses)
        req.contacts.append(notes)
    return parts, fresh, req


def _seq_part(s, rec, gripper: Gripper | str) -> SeqPart:
    """A stored part with its grasps for ``gripper`` (a Gripper: its digest must match)."""
    gs = grasp_set_for(rec, gripper)
    g = read_grasps(s, gs.id)
    return SeqPart(rec, g, read_placements(s, rec.id, g), read_pieces(s, rec.id), gs.build_key)


def build_disassemblies(
    db: Database,
    req: SequenceRequest,
    gripper: Gripper,
    *,
    force: bool = False,
    on_report: Callable | None = None,
    dis_params: DisassemblyParams | None = None,
) -> list[DisassemblyReport]:
    """Build and store each requested assembly's stances and disassembly graph for
    ``gripper`` (one transaction each), from its parts' stored rows; an assembly whose
    key is stored is 'unchanged' unless ``force``. on_report(report) once per assembly."""
    dis_params = dis_params or DisassemblyParams()
    out = []
    notes = req.contacts or [[] for _ in req.geometry]
    screws_of = req.screws or [None for _ in req.geometry]
    for shas, poses, pair_notes, screws in zip(
        req.geometry, req.poses, notes, screws_of, strict=True
    ):
        threaded = screws if screws and any(s is not None for s in screws) else None
        with db.session() as s:
            cache: dict[str, SeqPart] = {}
            for sha in shas:
                if sha not in cache:
                    cache[sha] = _seq_part(s, get_part(s, req.names[sha]), gripper)
            seq = [cache[sha] for sha in shas]
            key = disassembly_key(
                shas, [p.build_key for p in seq], poses, gripper.digest(), dis_params, threaded
            )
            old = find_disassembly(s, key)
            if old is not None and not force:
                rows = read_disassembly(s, old)
                rep = _report(
                    rows, "unchanged", 0.0, gripper.name, _contacts(rows, seq, pair_notes)
                )
            else:
                content = content_key(shas, poses, threaded)
                had = s.scalar(
                    select(m.Disassembly.id)
                    .where(m.Disassembly.content == content)
                    .join(m.Gripper)
                    .where(m.Gripper.digest == gripper.digest())
                )
                gid = s.scalar(select(m.Gripper.id).where(m.Gripper.digest == gripper.digest()))
                rep = None
        if rep is None:
            rows = disassembly_rows(seq, poses, gripper, dis_params, threaded)
            with db.transaction() as s:
                write_disassembly(s, rows, gid)
            status = "rebuilt" if had is not None else "built"
            contacts = _contacts(rows, seq, pair_notes)
            rep = _report(rows, status, rows.build_seconds, gripper.name, contacts)
        out.append(rep)
        if on_report is not None:
            on_report(rep)
    return out


def _contacts(rows: DisassemblyRows, seq: Sequence[SeqPart], pair_notes) -> list[str]:
    """The parts' overlaps taken as contact, then the table's (:func:`table_contacts`)."""
    by_name = {p.record.name: p.record.vertices for p in seq}
    return [*pair_notes, *table_contacts(rows, [by_name[n] for n in rows.part_names])]


def stored_parts(
    db: Database, task: Task, gripper: Gripper | str = DEFAULT_GRIPPER
) -> tuple[list[SeqPart], list]:
    """The stored parts of a format-2 task as the builder sees them (found by the
    geometry of their meshes), with their grasps for ``gripper``, in the task's order,
    with their assembled poses."""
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
                cache[tp.mesh] = _seq_part(s, rec, gripper)
            out.append(cache[tp.mesh])
    return out, [task.assembled[tp.name] for tp in task.parts]


__all__ = [
    "DisassemblyReport",
    "SequenceBuildReport",
    "SequenceRequest",
    "build_disassemblies",
    "sequence_request",
    "stored_parts",
]
