"""Running a build plan: submit every item, write each commit group as its results arrive.

Only this (client) side writes to the database, one transaction per commit group (a
part, a pair, or a rebuilt part with the stored pairs its rebuild replaces; see
``buildplan``), in the order results arrive. So an interrupted build (the client killed,
a worker lost) leaves whole parts and pairs only, and rerunning the same command
computes only what is missing.

Failures are per item and reported, never silent:

- a part that cannot be built (an error in its task) is not written; its group is
  not written either (the stored rows stay as they were), nor any pair needing it;
- a pair that cannot be built is not written; when the rebuild of one of its parts
  replaces a stored version of it, that version is gone, and its report says so;
- a task that was lost (its workers died, the cluster went away) fails its whole group:
  nothing of it is written, so a rerun retries it.
"""

from __future__ import annotations

from collections.abc import Callable

from graspdb.build.buildplan import BuildPlan, Group, PairItem, PartItem
from graspdb.build.buildreport import BuildReport, BuildSummary, PairReport, Report, Status
from graspdb.build.fanout import ItemError, describe, transport_part
from graspdb.build.pairside import GraspSetBuild
from graspdb.errors import DatabaseLockedError, GraspdbError, ReadOnlyDatabaseError
from graspdb.store import (
    CandidateStatus,
    Database,
    delete_assembly,
    get_part,
    write_assembly,
    write_grasp_set,
    write_part,
)


def _gripper(it: PartItem | PairItem, plan: BuildPlan) -> str:
    return it.gripper.name if isinstance(it, PairItem) else plan.gripper.name


def _unchanged(it: PartItem | PairItem, plan: BuildPlan) -> Report:
    g = _gripper(it, plan)
    if isinstance(it, PartItem):
        n = it.old_set.n_grasps
        return BuildReport(it.name, Status.UNCHANGED, n, it.old.n_placements, 0.0, gripper=g)
    acc, n = it.old.n_accepted, it.old.n_candidates
    return PairReport(it.a, it.b, Status.UNCHANGED, acc, n - acc, 0.0, gripper=g)


def _failed(it: PartItem | PairItem, why: str, plan: BuildPlan) -> Report:
    g = _gripper(it, plan)
    if isinstance(it, PartItem):
        return BuildReport(it.name, Status.FAILED, 0, 0, 0.0, error=why, gripper=g)
    return PairReport(
        it.a, it.b, Status.FAILED, 0, 0, 0.0, error=why, carried=it.carried, gripper=g
    )


def _written(it: PartItem | PairItem, rows, plan: BuildPlan) -> Report:
    g = _gripper(it, plan)
    if isinstance(it, PartItem):
        if isinstance(rows, GraspSetBuild):  # this gripper's grasps on the stored part
            gs = rows.rows
            status = Status.BUILT if it.old_set is None else Status.REBUILT
            n_places = len(rows.base.placements)
            return BuildReport(it.name, status, len(gs), n_places, gs.build_seconds,
                               timings=gs.timings, gripper=g)  # fmt: skip
        return BuildReport(
            it.name,
            Status.BUILT if it.old is None else Status.REBUILT,
            len(rows.grasp_sets[0]),
            len(rows.placement_margin),
            rows.build_seconds,
            it.part.repaired,
            rows.timings,
            it.part.repair,
            gripper=g,
            also_rebuilt=tuple(o.name for o in it.also),
        )
    status = Status.BUILT if it.old is None else Status.REBUILT
    acc = sum(c.status is CandidateStatus.OK for c in rows.candidates)
    return PairReport(
        it.a, it.b, status, acc, len(rows.candidates) - acc, rows.build_seconds,
        carried=it.carried, gripper=g, contacts=tuple(rows.contacts),
    )  # fmt: skip


class _Run:
    def __init__(self, db: Database, plan: BuildPlan, executor, on_report):
        self.db, self.plan, self.ex = db, plan, executor
        self.on_report = on_report
        self.reports: dict[int, Report] = {}  # id(item) -> its report
        self.result: dict[int, object] = {}  # id(item) -> rows | ItemError | exception
        self.handle: dict[int, object] = {}  # id(item) -> executor handle
        self.written: set[str] = set()  # parts committed in this run
        self.lost: set[str] = set()  # parts that will not be written in this run
        self.pending: list[Group] = list(plan.groups)

    def report(self, it, rep: Report) -> None:
        if id(it) not in self.reports:
            self.reports[id(it)] = rep
            if self.on_report is not None:
                self.on_report(rep)

    def submit(self) -> dict:
        spec = self.plan.gripper.to_dict()
        items = {}
        for it in self.plan.parts:
            if it.todo:
                # base: this gripper's grasps only, on the stored part's pieces and placements
                h = self.ex.part(
                    it.label,
                    transport_part(it.part),
                    spec,
                    self.plan.params,
                    it.pieces,
                    also=tuple(g.to_dict() for g in it.also),
                    base=it.base,
                )
                self.handle[id(it)], items[id(h)] = h, it
        by_name = {it.name: it for it in self.plan.parts if it.todo}
        for q in self.plan.pairs:
            if q.todo:
                a, b = (
                    q.sides[n] if n in q.sides else self.handle[id(by_name[n])] for n in (q.a, q.b)
                )
                h = self.ex.pair(q.label, a, b, q.relative, q.gripper.to_dict(), q.params)
                self.handle[id(q)], items[id(h)] = h, q
        return items

    def run(self) -> list[Report]:
        for it in self.plan.items:
            if not it.todo:
                self.report(it, _unchanged(it, self.plan))
        items = self.submit()
        for h, value, exc in self.ex.as_completed():
            it = items.get(id(h))
            if it is None or id(it) in self.reports:
                continue  # its group has failed already
            self.result[id(it)] = exc if exc is not None else value
            self.settle()
        for g in self.pending:  # results that never came (the cluster went away)
            self.fail(g, None, "lost: no result came back from the cluster")
        return [self.reports[id(it)] for it in self.plan.items]

    def settle(self) -> None:
        """Commit (or fail) every group that can be, until none can."""
        progress = True
        while progress:
            progress = False
            for g in list(self.pending):
                gone = sorted(g.needs & self.lost)
                if gone:
                    self.fail(g, None, f"not built: part {gone[0]} was not written")
                elif all(id(it) in self.result for it in g.items) and g.needs <= self.written:
                    self.commit(g)
                else:
                    continue
                progress = True

    def fail(self, g: Group, culprit, why: str) -> None:
        """Write nothing of ``g``: ``culprit`` (or, if None, every item) fails with ``why``."""
        self.pending.remove(g)
        self.lost |= {p.name for p in g.parts}
        for it in g.items:
            own = self.result.get(id(it))
            if isinstance(own, ItemError):
                msg = own.message
            elif isinstance(own, BaseException):
                msg = describe(own)
            elif culprit is None or it is culprit:
                msg = why
            else:
                msg = f"not written: {culprit.label} failed"
            self.report(it, _failed(it, msg, self.plan))
            if id(it) not in self.result and id(it) in self.handle:
                self.ex.cancel(self.handle[id(it)])

    def commit(self, g: Group) -> None:
        res = {id(it): self.result[id(it)] for it in g.items}
        bad = [it for it in g.items if isinstance(res[id(it)], BaseException)]
        bad += [p for p in g.parts if isinstance(res[id(p)], ItemError)]
        if bad:
            own = res[id(bad[0])]
            why = own.message if isinstance(own, ItemError) else describe(own)
            self.fail(g, bad[0], why)
            return
        pairs = [q for q in g.pairs if not isinstance(res[id(q)], ItemError)]
        try:
            with self.db.transaction() as s:
                for p in g.parts:
                    rows = res[id(p)]
                    if isinstance(rows, GraspSetBuild):  # the stored part keeps the rest
                        write_grasp_set(s, get_part(s, p.name).id, rows.rows)
                        continue
                    rows.source_bytes = p.part.source_bytes  # kept here, not sent to the task
                    write_part(s, rows)
                # Every replaced pair first (gone already if a part was rebuilt): a new
                # row may take a deleted row's id, which a later delete must not hit.
                for q in pairs:
                    if q.old is not None:
                        delete_assembly(s, q.old.id)
                for q in pairs:
                    write_assembly(s, res[id(q)])
        except (DatabaseLockedError, ReadOnlyDatabaseError):
            raise  # the file, not this group: no later group could be written either
        except GraspdbError as exc:
            self.fail(g, g.items[0], str(exc))
            return
        self.pending.remove(g)
        self.written |= {p.name for p in g.parts}
        for it in g.items:
            own = res[id(it)]
            if isinstance(own, ItemError):
                why = own.message
                if it.old is not None and g.parts:
                    why += " (the stored pair was removed with its part's rebuild)"
                self.report(it, _failed(it, why, self.plan))
            else:
                self.report(it, _written(it, own, self.plan))
            # Let the rows go; a part's pairs hold on to its task by themselves.
            self.result.pop(id(it), None)
            self.handle.pop(id(it), None)


def run_plan(
    db: Database,
    plan: BuildPlan,
    executor,
    on_report: Callable[[Report], None] | None = None,
) -> BuildSummary:
    """Compute every item of ``plan`` with ``executor``, writing as results arrive.

    on_report is called once per item as it finishes (unchanged items first).
    Returns the reports in plan order (parts, then pairs).
    """
    return BuildSummary(_Run(db, plan, executor, on_report).run())
