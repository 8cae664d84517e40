"""Planning a build: which parts and pairs to compute, which to skip, how to commit them.

A build is for one gripper and a set of *items*: one per part (its grasps for that
gripper) and one per pair (two parts at a relative pose, with that gripper). An item
whose stored rows have the same content hash (a part's key and its grasp set's build
key, a pair's assembly key) is skipped. A pair is computed from its parts' rows, so it
depends on the items of the parts built in the same run.

A part keeps one set of pieces and placements shared by the grasp sets of all its
grippers. A stored part with the same geometry and part parameters (``partrows.part_key``)
only gets this gripper's grasps, built on its stored pieces and placements (a
``GRASPS`` item; its other grippers' grasps are kept). A part whose mesh or part
parameters changed, or any part with ``force``, is rebuilt whole (a ``WHOLE`` item),
with the grasps of every gripper it held (their stored records).

Rebuilding a part whole replaces its rows, and the foreign-key cascade removes every
stored pair that refers to it; rebuilding a gripper's grasps of a part removes its
stored pairs for that gripper. Those pairs are not dropped silently: each becomes an item too
(*carried*, rebuilt with its stored relative pose and parameters), and is committed in
the **same transaction** as the part, so no reader and no interrupted build ever sees
the part without its pairs. Rebuilt parts joined by such pairs form one *commit group*
(usually one part and its pairs); every other item is a group of its own. A group is
written once all its items are computed and every part it needs from other groups is
written; a pair that needs a part that could not be written is not built.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from graspdb import tolerances as tol
from graspdb.build.pairside import PairSide, side_from_record, side_from_store
from graspdb.build.partrows import BuildParams, build_key, pieces_current
from graspdb.build.partsource import check_one_mesh_per_name
from graspdb.errors import BuildError, NotFoundError, choices
from graspdb.geometry.decompose import Decomposition
from graspdb.grippers.gripper import Gripper, panda_hand
from graspdb.pairs.pairparams import AssemblyParams, assembly_key
from graspdb.parts.part import Part
from graspdb.store import (
    AssemblyRecord,
    Database,
    GraspSetRecord,
    PartRecord,
    find_assembly,
    find_part,
    list_assemblies,
    part_by_geometry,
    part_names,
    read_gripper,
)
from graspdb.transforms import check_rigid


@dataclass(frozen=True, eq=False)
class PairRequest:
    """A pair to build: parts ``a`` and ``b`` by name, ``relative (4, 4)`` B's frame in A's.

    where : names the request in error messages (e.g. ``cat.toml: pairs[2]``).
    """

    a: str
    b: str
    relative: np.ndarray
    where: str = ""


class PartBuild(StrEnum):
    """What a part's item computes."""

    WHOLE = "whole"  # everything (``partrows.part_rows``), with the grasps of ``also`` too
    GRASPS = "grasps"  # this gripper's grasps on the stored pieces and placements


@dataclass(eq=False)
class PartItem:
    part: Part
    key: str  # build key of its grasps for the plan's gripper
    old: PartRecord | None  # the stored part of that name
    todo: bool
    pieces: Decomposition | None = None  # computed beforehand (task builds)
    kind: PartBuild = PartBuild.WHOLE
    old_set: GraspSetRecord | None = None  # its stored grasps for the plan's gripper's name
    also: list[Gripper] = field(default_factory=list)  # WHOLE: other grippers rebuilt
    base: PairSide | None = None  # GRASPS: the stored part's side (pieces, placements)

    @property
    def removes_pairs(self) -> bool:
        """Whether writing it removes stored pairs (all of the part's for WHOLE, the
        plan's gripper's for GRASPS)."""
        if not self.todo or self.old is None:
            return False
        return self.kind is PartBuild.WHOLE or self.old_set is not None

    def removes(self, asm: AssemblyRecord, gripper: Gripper) -> bool:
        """Whether writing it removes the stored pair ``asm`` (one of this part's)."""
        if not self.removes_pairs or self.name not in (asm.part_a, asm.part_b):
            return False
        return self.kind is PartBuild.WHOLE or asm.gripper_name == gripper.name

    @property
    def name(self) -> str:
        return self.part.name

    @property
    def label(self) -> str:
        return self.part.name


@dataclass(eq=False)
class PairItem:
    a: str
    b: str
    relative: np.ndarray
    params: AssemblyParams
    geometry: tuple[str, str]  # geometry sha256 of A and B
    key: str  # assembly key
    old: AssemblyRecord | None  # the stored pair (same parts, same relative pose)
    todo: bool
    carried: bool = False  # not asked for: a stored pair of a part being rebuilt
    # Parts not built in this run, read from the database (name -> side).
    sides: dict[str, PairSide] = field(default_factory=dict)
    gripper: Gripper | None = None  # whose grasps it uses (the plan's unless carried)

    @property
    def label(self) -> str:
        return f"{self.a}+{self.b}"


@dataclass(eq=False)
class Group:
    """Items committed in one transaction; ``needs``: parts (of other groups) written first."""

    parts: list[PartItem] = field(default_factory=list)
    pairs: list[PairItem] = field(default_factory=list)
    needs: set[str] = field(default_factory=set)

    @property
    def items(self) -> list:
        return [*self.parts, *self.pairs]


@dataclass(eq=False)
class BuildPlan:
    gripper: Gripper
    params: BuildParams
    parts: list[PartItem]
    pairs: list[PairItem]
    groups: list[Group]

    @property
    def items(self) -> list:
        return [*self.parts, *self.pairs]

    @property
    def todo(self) -> list:
        return [it for it in self.items if it.todo]


def stored_params(params: dict) -> AssemblyParams:
    """The AssemblyParams a stored pair was built with (fields this code no longer has are
    left out; new ones take their defaults)."""
    known = {f.name for f in dataclasses.fields(AssemblyParams)}
    return AssemblyParams(**{k: v for k, v in params.items() if k in known})


def _check_parts(parts: Sequence[Part]) -> None:
    check_one_mesh_per_name(parts, "give them other names")
    geoms: dict[str, Part] = {}
    for p in parts:
        q = geoms.get(p.geometry_sha256)
        if q is not None and q.name != p.name:
            raise BuildError(
                f"{p.source_name} and {q.source_name} are the same geometry under two names "
                f"({q.name!r} and {p.name!r}): a shape is stored once; keep one name (two "
                f"copies of it are a pair of the part with itself, a = b = {q.name!r})"
            )
        geoms[p.geometry_sha256] = p


def plan_build(
    db: Database,
    parts: Sequence[Part],
    pairs: Sequence[PairRequest] = (),
    params: BuildParams | None = None,
    *,
    gripper: Gripper | None = None,
    force: bool = False,
    pieces: dict[str, Decomposition] | None = None,
    assembly_params: AssemblyParams | None = None,
) -> BuildPlan:
    """What to compute and how to commit it. Reads the database, writes nothing.

    parts : validated parts (unique names and geometries; the same part may repeat).
    pairs : pairs of parts named in ``parts`` or already stored.
    pieces : decompositions by part name, computed beforehand (passed to ``partrows.part_rows``).
    A pair may be of one part with itself (``a == b``: two copies of one shape; the
    shape and its grasps are stored once, the pair row names the part twice).
    Raises BuildError (a geometry stored under another name, two copies that coincide),
    NotFoundError (a pair naming an unknown part) and PoseError (a bad relative pose).

    Long on purpose: one read-only pass over the store decides, per part and per pair,
    unchanged, new or rebuilt, and which items commit together; split, each half would
    open its own session and could see a different database.
    """
    params = params or BuildParams()
    gripper = gripper or panda_hand()
    aparams = assembly_params or AssemblyParams()
    _check_parts(parts)
    unique = list({p.name: p for p in parts}.values())
    with db.session() as s:
        part_items = []
        for p in unique:
            other = part_by_geometry(s, p.geometry_sha256)
            if other is not None and other.name != p.name:
                raise BuildError(
                    f"{p.source_name}: the same geometry is already stored as part "
                    f"{other.name!r}; use that name or remove it first"
                )
            part_items.append(_part_item(s, p, gripper, params, force, pieces))
        by_name = {it.name: it for it in part_items}
        rebuilt = {it.name for it in part_items if it.removes_pairs}
        stored: dict[str, PartRecord | None] = {}

        def geometry(name: str, where: str) -> str:
            if name in by_name:
                return by_name[name].part.geometry_sha256
            if name not in stored:
                stored[name] = find_part(s, name=name)
            if stored[name] is None:
                known = sorted(set(by_name) | set(part_names(s)))
                raise NotFoundError(
                    f"{where}no part {name!r} among the parts to build or in the database; "
                    f"known parts: {choices(known)}"
                )
            return stored[name].geometry_sha256

        def todo_pair(a, b, old, key) -> bool:
            return force or old is None or old.key != key or a in rebuilt or b in rebuilt

        pair_items: list[PairItem] = []
        keys: set[str] = set()
        for req in pairs:
            where = f"{req.where}: " if req.where else ""
            geo = (geometry(req.a, where), geometry(req.b, where))
            rel = check_rigid(req.relative, f"{where}the relative pose")
            if req.a == req.b and np.abs(rel - np.eye(4)).max() <= tol.COPIES_SAME_POSE_TOL:
                raise BuildError(
                    f"{where}two copies of {req.a!r} at the identity relative pose would "
                    "fill the same space: give B's pose in A's frame"
                )
            key = assembly_key(geo[0], geo[1], rel, aparams, gripper.digest())
            if key in keys:
                continue  # the same pair asked for twice (two tasks sharing a pair)
            keys.add(key)
            old = find_assembly(s, req.a, req.b, rel, gripper=gripper.name)
            todo = todo_pair(req.a, req.b, old, key)  # a new part has no stored pair: old is None
            pair_items.append(
                PairItem(req.a, req.b, rel, aparams, geo, key, old, todo, gripper=gripper)
            )
        asked = {q.old.id for q in pair_items if q.old is not None}
        grippers: dict[str, Gripper] = {}  # the stored grippers of carried pairs, by digest
        for asm in list_assemblies(s) if rebuilt else []:
            if asm.id in asked or not any(
                by_name[n].removes(asm, gripper) for n in (asm.part_a, asm.part_b) if n in by_name
            ):
                continue
            # The plan's gripper's grasps are rebuilt with this version of it; another
            # gripper's are rebuilt with its stored record (``partrows.part_rows``'s also).
            if asm.gripper_name == gripper.name:
                g = gripper
            else:
                if asm.gripper_digest not in grippers:
                    spec = read_gripper(s, asm.gripper_digest)
                    grippers[asm.gripper_digest] = Gripper.from_dict(spec)
                g = grippers[asm.gripper_digest]
            ap = stored_params(asm.params)
            geo = (geometry(asm.part_a, ""), geometry(asm.part_b, ""))
            key = assembly_key(geo[0], geo[1], asm.relative, ap, g.digest())
            pair_items.append(
                PairItem(
                    asm.part_a, asm.part_b, asm.relative, ap, geo, key, asm, True, True, gripper=g
                )
            )
        building = {it.name for it in part_items if it.todo}
        cache: dict[tuple[str, str], PairSide] = {}
        for q in pair_items:
            if not q.todo:
                continue
            for n in (q.a, q.b):
                if n not in building:
                    # its stored grasps for the pair's gripper (NotFoundError names the
                    # build that adds them, BuildError: for another version of it)
                    if (n, q.gripper.digest()) not in cache:
                        cache[n, q.gripper.digest()] = side_from_store(s, n, q.gripper)
                    q.sides[n] = cache[n, q.gripper.digest()]
    return BuildPlan(gripper, params, part_items, pair_items, _groups(part_items, pair_items))


def _part_item(s, p: Part, gripper: Gripper, params: BuildParams, force: bool, pieces) -> PartItem:
    """A part's item: unchanged, this gripper's grasps on the stored part, or whole."""
    old = find_part(s, name=p.name)
    key = build_key(p, gripper, params)
    same = pieces_current(old, p, params, force)
    old_set = old.grasp_set(gripper.name) if old is not None else None
    if same:  # (--force rebuilds the part whole)
        todo = old_set is None or old_set.build_key != key
        base = side_from_record(s, old, False) if todo else None
        return PartItem(p, key, old, todo, None, PartBuild.GRASPS, old_set, base=base)
    also = [
        Gripper.from_dict(read_gripper(s, g.gripper_digest))
        for g in (old.grasp_sets if old is not None else ())
        if g.gripper_name != gripper.name
    ]
    return PartItem(p, key, old, True, (pieces or {}).get(p.name), PartBuild.WHOLE, old_set, also)


def _groups(parts: list[PartItem], pairs: list[PairItem]) -> list[Group]:
    """Commit groups: rebuilt parts joined by the stored pairs their rebuild removes."""
    rebuilt = {it.name for it in parts if it.removes_pairs}
    building = {it.name for it in parts if it.todo}
    root = {n: n for n in rebuilt}

    def find(n: str) -> str:
        while root[n] != n:
            root[n] = root[root[n]]
            n = root[n]
        return n

    def removes(q: PairItem) -> list[str]:
        """The rebuilt parts whose write removes this stored pair (cascade)."""
        return [n for n in (q.a, q.b) if n in rebuilt] if q.old is not None else []

    for q in pairs:
        r = removes(q) if q.todo else []
        if len(r) == 2:
            root[find(r[0])] = find(r[1])
    groups: dict[object, Group] = {}
    for it in parts:
        if it.todo:
            key = find(it.name) if it.name in rebuilt else it.name
            groups.setdefault(key, Group()).parts.append(it)
    for i, q in enumerate(pairs):
        if q.todo:
            r = removes(q)
            groups.setdefault(find(r[0]) if r else ("pair", i), Group()).pairs.append(q)
    for g in groups.values():
        own = {p.name for p in g.parts}
        g.needs = {n for q in g.pairs for n in (q.a, q.b) if n in building and n not in own}
    return list(groups.values())
