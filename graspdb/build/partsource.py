"""Where a build's parts come from: mesh files (``load_parts``) or the store (``stored_part``,
``stored_parts``), and the one check that two different meshes are never stored as one part
(``check_one_mesh_per_name``), which every way into a build runs before anything is
computed or written.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from pathlib import Path

from graspdb.errors import BuildError
from graspdb.parts.part import Part, load_part
from graspdb.parts.repair import RepairReport
from graspdb.store import Database, get_part, read_source


def check_one_mesh_per_name(parts: Iterable[Part], hint: str) -> None:
    """BuildError when two parts of different geometry would be stored under one name.

    hint : how the caller's input gives the parts other names (e.g. "rename one file"),
    the end of the message."""
    seen: dict[str, Part] = {}
    for p in parts:
        q = seen.setdefault(p.name, p)
        if q is not p and q.geometry_sha256 != p.geometry_sha256:
            raise BuildError(
                f"two different meshes would both be stored as part {p.name!r} "
                f"({q.source_name} and {p.source_name}): {hint}"
            )


def load_parts(
    meshes: Sequence[str | Path],
    names: Sequence[str] | None = None,
    scale: float = 1.0,
    max_repair: float | None = None,
) -> list[Part]:
    """Load, validate and repair every mesh before anything is written (MeshError on the
    first bad one; BuildError for two meshes under one name). max_repair : [m] accepted
    repair distance (see ``parts.load_part``)."""
    if names is not None and len(names) != len(meshes):
        raise BuildError(f"got {len(names)} --name values for {len(meshes)} meshes")
    parts = [
        load_part(p, name=None if names is None else names[i], scale=scale, max_repair=max_repair)
        for i, p in enumerate(meshes)
    ]
    check_one_mesh_per_name(parts, "give them names with --name")
    seen: set[str] = set()
    for p in parts:  # one geometry under one name twice: one part given twice
        if p.name in seen:
            raise BuildError(f"part {p.name!r} is given twice ({p.source_name})")
        seen.add(p.name)
    return parts


def stored_parts(db: Database, names: Sequence[str]) -> list[Part]:
    """Stored parts as :class:`Part` (their stored mesh, already repaired), to build them
    for another gripper without their files. NotFoundError names the stored parts."""
    with db.session() as s:
        return [stored_part(s, get_part(s, name)) for name in names]


def stored_part(session, rec) -> Part:
    """A stored part (its ``PartRecord``) as :class:`Part`: its stored mesh and bytes."""
    rep = RepairReport.from_json(json.dumps(rec.repair)) if rec.repair else RepairReport()
    return Part(
        name=rec.name,
        vertices=rec.vertices,
        faces=rec.faces,
        file_sha256=rec.file_sha256,
        source_name=rec.source_name,
        scale=rec.scale,
        repaired=tuple(rep.operations),
        repair=rep,
        source_bytes=read_source(session, rec.id) or b"",
    )
