"""A ``graspdb-task/2`` task resolved against the database: its parts (initial poses
checked), the assembled poses (checked as the builder does) and the stored disassembly
graph, indexed for the online search (``planner.assembly.sequence``).

The parts are in the graph's canonical order (geometry, then assembled pose): part i of
the graph is ``order[i]`` of the task, whatever the order of the task file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from graspdb.errors import NotFoundError
from graspdb.grippers.gripper import Gripper
from graspdb.parts.task import Task
from graspdb.sequences.assembled import canonical_order, check_assembly
from graspdb.sequences.disassembly import DisassemblyParams, disassembly_key
from graspdb.sequences.standing import fill
from graspdb.store import (
    CandidateStatus,
    Database,
    DisassemblyRecord,
    DisassemblyRows,
    find_disassembly,
    read_disassembly,
)
from planner.query.problem import PartData, _cached, _freeze, build_command, load_parts
from planner.robot.arm import RobotSpec

OK = CandidateStatus.OK


class SequenceGraph:
    """The stored graph, indexed for the online search.

    A node is *good* when it is reached from the whole assembly by accepted removals and
    removals lead from it to a base; only good nodes and the accepted removals between
    them are used.
    """

    def __init__(self, rows: DisassemblyRows):
        self.rows = rows
        n = len(rows.part_names)
        self.full = (1 << n) - 1
        self.nodes = {(x.stance, x.mask): x for x in rows.nodes}
        ok = [e for e in rows.edges if e.status is OK]
        down: dict[tuple[int, int], list] = {}
        for e in ok:
            down.setdefault((e.stance, e.parent), []).append(e)
        reached = set()
        todo = [(s.idx, self.full) for s in rows.stances if (s.idx, self.full) in self.nodes]
        while todo:
            key = todo.pop()
            if key in reached:
                continue
            reached.add(key)
            for e in down.get(key, []):
                todo.append((e.stance, e.parent & ~(1 << e.part)))
        self.good = {k for k in reached if self.nodes[k].complete}
        self.into: dict[tuple[int, int], list] = {}
        for e in ok:
            child = (e.stance, e.parent & ~(1 << e.part))
            if (e.stance, e.parent) in self.good and child in self.good:
                self.into.setdefault(child, []).append(e)
        # the best total score of removals from the whole assembly down to each good node
        self.g: dict[tuple[int, int], float] = {}
        for st in rows.stances:
            if (st.idx, self.full) in self.good:
                self.g[(st.idx, self.full)] = 0.0
        for e in sorted(ok, key=lambda e: (-bin(e.parent).count("1"), e.stance, e.parent)):
            parent, child = (e.stance, e.parent), (e.stance, e.parent & ~(1 << e.part))
            if parent in self.g and child in self.good:
                self.g[child] = max(self.g.get(child, -math.inf), self.g[parent] + e.score)
        # a part to add next: the one on the best whole sequence first
        for v in self.into.values():
            v.sort(key=lambda e: (-round(self.g[(e.stance, e.parent)] + e.score, 9), e.part))
        self.grasps: dict[tuple[int, int], np.ndarray] = {}  # (stance, part) -> goal grasps
        for e in ok:
            g = np.concatenate([r.grasps for r in e.removals])
            k = (e.stance, e.part)
            self.grasps[k] = np.union1d(self.grasps.get(k, np.zeros(0, np.int64)), g)

    def usable(self, stance) -> bool:
        return (stance.idx, self.full) in self.good

    def bases(self, stance) -> list[tuple[int, int]]:
        """(part, placement) of the stance's bases on a good path, the one that ends the
        best-scored whole sequence first."""
        out = [(j, k) for j, k in stance.bases if (stance.idx, 1 << j) in self.good]
        return sorted(out, key=lambda b: (-round(self.g.get((stance.idx, 1 << b[0]), 0.0), 9), b))

    def next_parts(self, stance: int, placed: int) -> list:
        """The accepted removals that end in ``placed``: the parts that can be added next,
        the one on the best-scored whole sequence (the sum of its removals' scores:
        log2 of their grasps plus how upward they leave) first."""
        return self.into.get((stance, placed), [])


@dataclass(eq=False)
class SequenceProblem:
    """A format-2 task resolved against the database. ``parts`` and ``order`` are in the
    graph's canonical order (order[i]: the task's name of canonical part i)."""

    task: Task
    spec: RobotSpec
    parts: dict[str, PartData]
    order: list[str]
    poses: list[np.ndarray]  # canonical part i's assembled pose
    graph: SequenceGraph
    record: DisassemblyRecord
    gripper: Gripper

    @property
    def names(self) -> list[str]:
        return list(self.order)

    def label(self, template: str) -> str:
        return fill(template, self.order)


def load_sequence_problem(db: Database, task: Task) -> SequenceProblem:
    """Resolve a format-2 task: its parts (initial poses checked), the assembled poses
    (checked as the builder does) and the stored disassembly graph."""
    spec, by_task, gripper = load_parts(db, task)
    names = [tp.name for tp in task.parts]
    geometry = [by_task[n].record.geometry_sha256 for n in names]
    poses = [task.assembled[n] for n in names]
    order = [names[i] for i in canonical_order(geometry, poses)]
    parts = {n: by_task[n] for n in order}
    check_assembly(
        order,
        [parts[n].pieces for n in order],
        [task.assembled[n] for n in order],
        [float(parts[n].record.pieces_excess or 0.0) for n in order],
        meshes=[(parts[n].record.vertices, parts[n].record.faces) for n in order],
        screws=[task.screws.get(n) for n in order],
    )
    # the graph of the robot's gripper's grasps (their build keys, as the builder's)
    key = disassembly_key(
        geometry,
        [by_task[n].grasp_set.build_key for n in names],
        poses,
        by_task[names[0]].grasp_set.gripper_digest,
        DisassemblyParams(),
        [task.screws.get(n) for n in names] if task.screws else None,
    )
    with db.session() as s:
        rec = find_disassembly(s, key)
    if rec is None:
        stored = "+".join(sorted(p.record.name for p in parts.values()))
        raise NotFoundError(
            f"the disassembly graph of this assembly ({stored}) is not in the database",
            command=build_command(task),
        )

    def read():
        with db.session() as s:
            return SequenceGraph(_freeze(read_disassembly(s, rec)))

    graph = _cached(("disassembly", db.url, rec.id, rec.key), read)
    return SequenceProblem(
        task, spec, parts, order, [task.assembled[n] for n in order], graph, rec, gripper
    )
